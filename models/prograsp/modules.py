"""PROGrasp's learned modules (§4.3): visual grounding (VG), question generation (Q-gen) and answer
interpretation (A-int), small enough to train on two cores.

The sim has no object detector. Region proposals are the class-agnostic 2-D boxes of every object in
the image (from the segmentation, like the fixed detector boxes of the paper's OFA setup); what is
learned is how to score them. Each proposal is described by CLIP features of its crop (the image cut
to the box and encoded by the backbone) and by its box geometry.

- VG, ``P_V(R | I, D)`` (eq. 4.2): a :class:`GroundingScorer` maps the crop features, the
  geometry, a colour descriptor, the CLIP text embedding of the dialog so far and a learned bag of
  words of the dialog to one logit per proposal; a softmax over the image's proposals is the
  distribution. Trained on the region labels R_0..R_N with the target mass spread uniformly over
  R_n (cross-entropy to that distribution, :func:`grounding_loss`).
- Q-gen, ``P_Q(q | I, D, r)`` (eq. 4.3) and A-int, ``P_A(a | I, r, q)`` (eq. 4.4): the GST
  :class:`~ela.models.dialog.DialogModel`, whose "regions" are :func:`region_tokens` (the global
  image token, the crop's global token, a geometry and a colour token, the crop's pooled patches) and
  whose text context is the dialog (Q-gen) or the question alone (A-int: history-independent).
  A-int also reads a match token (:func:`match_features`): how well the question's CLIP text
  embedding fits this proposal's crop against the image's other proposals. Whether the question is
  about r decides the answer, and learning that from word ids alone takes far more dialogs than
  IM-Dial(-sim) has; the pretrained CLIP's image-text alignment carries it.
  A-int's log-likelihood of an answer is its summed token log-likelihood in nats (no length
  normalization: every candidate scores the same answer, so the length cancels in the argmax).

Nothing here knows the sim: records arrive as arrays and strings.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ela.models.checkpoint import VocabCheckpoint
from ela.models.dialog import DialogModel
from ela.models.text import WordTokenizer

GEOMETRY = 8  # x1, y1, x2, y2, cx, cy, w, h as fractions of the image side
COLOUR_BINS = 3  # bins per RGB channel of a proposal's colour histogram
COLOUR = 3 + COLOUR_BINS**3  # mean RGB and the histogram of a proposal's central pixels
MATCH = 4  # features of A-int's question-to-proposal match token (see match_features)
MATCH_SCALE = 20.0  # inverse temperature of the match token's softmax over an image's proposals


def crop_boxes(image: np.ndarray, boxes: Sequence[Sequence[float]], margin: float = 0.1) -> list[np.ndarray]:
    """The ``[h, w, 3]`` uint8 crops of ``image`` [H, W, 3] by each box (pixels), grown by ``margin``
    of the box side on each side and clipped to the image; a crop is at least 2 x 2 pixels."""
    h, w = image.shape[:2]
    crops = []
    for x1, y1, x2, y2 in boxes:
        mx, my = margin * (x2 - x1), margin * (y2 - y1)
        a, b = int(np.clip(np.floor(x1 - mx), 0, w - 2)), int(np.clip(np.floor(y1 - my), 0, h - 2))
        c, d = int(np.clip(np.ceil(x2 + mx), a + 2, w)), int(np.clip(np.ceil(y2 + my), b + 2, h))
        crops.append(np.ascontiguousarray(image[b:d, a:c]))
    return crops


def box_geometry(boxes: Sequence[Sequence[float]], image_size: float) -> np.ndarray:
    """``[N, 8]`` float32 geometry of boxes (pixels) as fractions of the image side ``image_size`` (px)."""
    b = np.asarray(boxes, dtype=np.float32).reshape(-1, 4) / float(image_size)
    centre = (b[:, :2] + b[:, 2:]) / 2
    size = b[:, 2:] - b[:, :2]
    return np.concatenate([b, centre, size], axis=1).astype(np.float32)


def colour_descriptor(image: np.ndarray, box: Sequence[float], shrink: float = 0.25) -> np.ndarray:
    """``[COLOUR]`` float32: the mean RGB (0..1) and the 3 x 3 x 3 colour histogram (fractions) of the
    pixels in ``box`` (pixels) shrunk by ``shrink`` of its side on each side (less table, more object).

    A random-init CLIP says little about colour; this small descriptor is what lets the embedded
    default ground colour words. With a pretrained CLIP it is redundant but harmless."""
    h, w = image.shape[:2]
    x1, y1, x2, y2 = box
    sx, sy = shrink * (x2 - x1), shrink * (y2 - y1)
    a, b = int(np.clip(round(x1 + sx), 0, w - 1)), int(np.clip(round(y1 + sy), 0, h - 1))
    c, d = max(int(round(x2 - sx)), a + 1), max(int(round(y2 - sy)), b + 1)
    pixels = image[b:d, a:c].reshape(-1, 3).astype(np.float32) / 255.0
    idx = np.minimum((pixels * COLOUR_BINS).astype(np.int64), COLOUR_BINS - 1)
    flat = (idx[:, 0] * COLOUR_BINS + idx[:, 1]) * COLOUR_BINS + idx[:, 2]
    hist = np.bincount(flat, minlength=COLOUR_BINS**3) / max(1, len(flat))
    return np.concatenate([pixels.mean(axis=0), hist]).astype(np.float32)


def pool_patches(patches: np.ndarray, side: int) -> np.ndarray:
    """``[N, P, D]`` patch tokens on a sqrt(P) grid → ``[N, side², D]`` by average pooling."""
    n, p, d = patches.shape
    g = int(round(p**0.5))
    if g * g != p or g % side:
        raise ValueError(f"patches: expected a square grid divisible by {side}, got P = {p}")
    grid = torch.from_numpy(patches).view(n, g, g, d).permute(0, 3, 1, 2)
    return F.adaptive_avg_pool2d(grid, side).permute(0, 2, 3, 1).reshape(n, side * side, d).numpy()


def match_features(crops: np.ndarray, text: np.ndarray, scale: float = MATCH_SCALE) -> np.ndarray:
    """``[N, MATCH]`` float32: how well one question fits each of an image's proposals, from their
    L2-normalized CLIP crop embeddings ``crops`` [N, D] and the question's text embedding ``text`` [D]:
    the cosine, its margin over the best other proposal (0 for a lone proposal), its softmax share
    over the proposals at inverse temperature ``scale``, and 1 for the best-fitting proposal."""
    crops, text = np.asarray(crops, dtype=np.float32), np.asarray(text, dtype=np.float32)
    if crops.ndim != 2 or text.shape != crops.shape[1:]:
        raise ValueError(
            f"match_features: expected crops [N, D] and text [D], got {crops.shape} and {text.shape}"
        )
    cos = crops @ text
    n = cos.shape[0]
    if n > 1:
        others = np.where(np.eye(n, dtype=bool), -np.inf, cos[None, :]).max(axis=1)
        margin = cos - others
    else:
        margin = np.zeros_like(cos)
    share = np.exp(scale * (cos - cos.max()))
    best = (np.arange(n) == np.argmax(cos)).astype(np.float32)
    return np.stack([cos, margin, share / share.sum(), best], axis=1).astype(np.float32)


def region_tokens(image_global: np.ndarray, crop_global: np.ndarray, geometry: np.ndarray,
                  colour: np.ndarray, crop_patches: np.ndarray,
                  match: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """The DialogModel "regions" of one proposal: ``[4 + P, D]`` float32 = the global image token
    [D], the crop's global token [D], the geometry [8] and the colour descriptor [30], each
    zero-padded to D, and the crop's patch tokens [P, D]; with ``match`` [4] (A-int's row of
    :func:`match_features`) one more zero-padded token after the colour, ``[5 + P, D]``."""
    d = image_global.shape[-1]
    if d < COLOUR:
        raise ValueError(f"region_tokens: the feature width {d} must be at least {COLOUR} to hold the colour")
    extra = np.zeros((2 if match is None else 3, d), dtype=np.float32)
    extra[0, :GEOMETRY], extra[1, :COLOUR] = geometry, colour
    if match is not None:
        extra[2, :MATCH] = match
    return np.concatenate([image_global[None], crop_global[None], extra, crop_patches]).astype(np.float32)


def dialog_ids(tokenizer: WordTokenizer, utterances: Sequence[str], max_len: int = 256) -> list[int]:
    """Word ids of a dialog's utterances joined by ``[SEP]``, the most recent ``max_len`` kept."""
    ids: list[int] = []
    for k, text in enumerate(utterances):
        if k:
            ids.append(tokenizer.sep_id)
        ids += tokenizer.encode(text)
    return ids[-max_len:] or [tokenizer.unk_id]


def target_ids(tokenizer: WordTokenizer, text: str, max_target: int = 25) -> list[int]:
    """``[BOS] w_1 … w_S [EOS]`` for a decoder target, cut to ``max_target`` words."""
    return [tokenizer.bos_id, *tokenizer.encode(text)[:max_target], tokenizer.eos_id]


def pad(rows: Sequence[Sequence[int]]) -> torch.Tensor:
    """A ``[B, L]`` long tensor of 0-padded id rows."""
    out = torch.zeros(len(rows), max(len(r) for r in rows), dtype=torch.long)
    for i, r in enumerate(rows):
        out[i, : len(r)] = torch.tensor(r, dtype=torch.long)
    return out


# ------------------------------------------------------------------------------------------ VG


@dataclass
class GroundingConfig:
    feature_dim: int  # width of a CLIP crop feature and of the CLIP text embedding
    vocab_size: int  # words of the bag-of-words dialog encoder (specials included)
    hidden: int = 128  # width of the scorer
    max_turns: int = 8  # utterances the bag of words tells apart (ℓ, q1, a1, ...); later ones share
    dropout: float = 0.1  # dropout in the scorer
    utterance_match: bool = False  # each proposal also reads its utterance_match row [max_turns]


class GroundingScorer(nn.Module, VocabCheckpoint, kind="grounding", config=GroundingConfig):
    """VG's scorer: one logit per proposal from its crop feature and geometry, and the dialog."""

    def __init__(self, cfg: GroundingConfig):
        super().__init__()
        self.cfg = cfg
        h = cfg.hidden
        self.words = nn.EmbeddingBag(cfg.vocab_size, h, mode="sum", padding_idx=0)
        self.turn = nn.Embedding(cfg.max_turns, h)  # which utterance a word came from
        self.text = nn.Sequential(nn.Linear(cfg.feature_dim + h, h), nn.GELU(), nn.Linear(h, h))
        extra = cfg.max_turns if cfg.utterance_match else 0
        self.region = nn.Sequential(
            nn.Linear(cfg.feature_dim + GEOMETRY + COLOUR + extra, h), nn.GELU(), nn.Linear(h, h)
        )
        self.score = nn.Sequential(nn.Linear(3 * h, h), nn.GELU(), nn.Dropout(cfg.dropout), nn.Linear(h, 1))

    def encode_dialog(
        self, clip_text: torch.Tensor, words: torch.Tensor, turns: torch.Tensor
    ) -> torch.Tensor:
        """``clip_text`` [B, D], ``words``/``turns`` [B, L] ids (0 = pad) → ``[B, hidden]``."""
        n = (words != 0).sum(-1, keepdim=True).clamp(min=1)
        bag = self.words.weight[words] + self.turn(turns.clamp(max=self.cfg.max_turns - 1))
        bag = (bag * (words != 0)[..., None]).sum(1) / n
        return self.text(torch.cat([clip_text, bag], dim=-1))

    def forward(self, crops: torch.Tensor, geometry: torch.Tensor, colour: torch.Tensor,
                clip_text: torch.Tensor, words: torch.Tensor, turns: torch.Tensor,
                match: torch.Tensor | None = None):  # fmt: skip
        """``crops`` [B, N, D], ``geometry`` [B, N, 8], ``colour`` [B, N, 30], the dialog's
        ``clip_text`` [B, D] and bag of ``words``/``turns`` [B, L], and with ``utterance_match``
        the proposals' ``match`` [B, N, max_turns] → logits [B, N] (mask padded proposals outside)."""
        if self.cfg.utterance_match != (match is not None):
            want = "expects" if self.cfg.utterance_match else "was built without"
            raise ValueError(f"GroundingScorer: this scorer {want} the utterance match [B, N, max_turns]")
        t = self.encode_dialog(clip_text, words, turns)[:, None].expand(-1, crops.shape[1], -1)
        parts = [crops, geometry, colour] + ([match] if match is not None else [])
        r = self.region(torch.cat(parts, dim=-1))
        return self.score(torch.cat([r, t, r * t], dim=-1)).squeeze(-1)


def utterance_match(crops: np.ndarray, texts: np.ndarray, max_turns: int, scale: float = 10.0) -> np.ndarray:
    """VG's per-utterance grounding cue, ``[N, max_turns]`` float32: for each of an image's proposals,
    how much better than the image's average proposal its L2-normalized CLIP crop embedding (``crops``
    [N, D]) fits each utterance's text embedding (``texts`` [U, D], in dialog order): ``scale`` · (cos −
    mean over the proposals). Utterance k fills column min(k, max_turns − 1) (the most recent of the
    later ones wins); columns without an utterance are 0.

    The scorer could learn the image-text alignment from IM-Dial(-sim)'s few hundred dialogs only
    coarsely; the pretrained CLIP brings it, per utterance, so "no, the red can" and the question it
    answers stay apart instead of blurring into one mean embedding."""
    crops = np.asarray(crops, dtype=np.float32)
    texts = np.asarray(texts, dtype=np.float32).reshape(-1, crops.shape[1])
    out = np.zeros((crops.shape[0], max_turns), dtype=np.float32)
    for k, text in enumerate(texts):
        out[:, min(k, max_turns - 1)] = relative_match(crops, text, scale)
    return out


def relative_match(crops: np.ndarray, text: np.ndarray, scale: float = 10.0) -> np.ndarray:
    """``[N]`` float32: ``scale`` · (cos − mean over the image's proposals) of each L2-normalized CLIP
    crop embedding (``crops`` [N, D]) with one utterance's text embedding (``text`` [D])."""
    cos = np.asarray(crops, dtype=np.float32) @ np.asarray(text, dtype=np.float32)
    return (scale * (cos - cos.mean())).astype(np.float32)


def turn_ids(tokenizer: WordTokenizer, utterances: Sequence[str]) -> tuple[list[int], list[int]]:
    """(word ids, utterance index of each word) of a dialog for the bag-of-words encoder."""
    words, turns = [], []
    for k, text in enumerate(utterances):
        ids = tokenizer.encode(text)
        words += ids
        turns += [k] * len(ids)
    return words or [tokenizer.unk_id], turns or [0]


def masked_log_softmax(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """log P over the proposals where ``mask`` is True, -inf elsewhere; ``[B, N]``."""
    return logits.masked_fill(~mask, float("-inf")).log_softmax(-1)


def grounding_loss(logits: torch.Tensor, mask: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Eq. 4.2 for multi-target labels: cross-entropy of P_V against the uniform distribution over R_n.

    ``targets`` [B, N] is 1 on the proposals in R_n (at least one per row) and 0 elsewhere.
    """
    logp = masked_log_softmax(logits, mask).masked_fill(~mask, 0.0)
    want = targets / targets.sum(-1, keepdim=True).clamp(min=1)
    return -(want * logp).sum(-1).mean()


# ------------------------------------------------------------------------- Q-gen and A-int


@torch.no_grad()
def answer_log_likelihood(model: DialogModel, regions: torch.Tensor, context: torch.Tensor,
                          answer: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """A-int: ``[R]`` log P_A(a | I, r, q) in nats, the summed token log-likelihood of one answer
    ``answer`` [S] (BOS … EOS) under each candidate's ``regions`` [R, M, D] and the question
    ``context`` [L]."""
    r = regions.shape[0]
    memory = model.encode(regions, context[None].expand(r, -1))
    return model.token_logprobs(memory, answer[None].expand(r, -1)).sum(-1)


def dialog_loss(model: DialogModel, regions: torch.Tensor, contexts: Sequence[Sequence[int]],
                targets: Sequence[Sequence[int]]) -> torch.Tensor:  # fmt: skip
    """Mean token NLL of ``targets`` given ``regions`` [B, M, D] and ``contexts`` (eqs. 4.3, 4.4)."""
    return model.loss(regions, pad(contexts), pad(targets))
