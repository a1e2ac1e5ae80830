"""A-int that reads the answer's meaning: a discriminative answer interpreter (PROGrasp §4.3.2, eq. 4.4).

The paper's A-int is the likelihood P_A(a | I, r, q) of the answer's whole text, where whether the
answer fits region r rests on one or two tokens ("yes", "no") among many that do not depend on r.
Trained on IM-Dial(-sim)'s few hundred dialogs it learns the answers' wording and hardly r.
:class:`AnswerScorer` learns the part that matters instead: for every proposal r of the image, how
much the question refers to r and how much the answer names r, combined through the answer's
reading, a polarity (confirms: the question's referent; rejects: anything else; asks back: nothing)
and a weight for what the answer itself names ("no, the red can please")::

    s(r) = pol(a) · refer(r, q) + hint(a) · refer(r, a)
    P(r | I, q, a) = softmax_r s(r) over the image's proposals

with pol(a) = P(confirms) − P(rejects) of a three-way reading (an answer that asks back reads as
neither, pol ≈ 0) and hint(a) in 0..1, so that an answer with nothing to say about r leaves s flat
and line 7 follows VG instead of the scorer's noise. It is trained with cross-entropy on answers of the
simulated user who wants r, for every proposal r (:func:`answer_loss`). Under a uniform prior over the
proposals P(r | I, q, a) ∝ P_A(a | I, r, q), so its log is line 7's log P_A up to a constant in r, and
Algorithm 1 reads it unchanged.

``refer(r, u)`` reads the proposal (CLIP crop feature, geometry, colour descriptor, its place among
the image's proposals: :func:`rank_features`) and the utterance (CLIP text embedding, a learned bag
of words, and how much better than the image's average proposal its crop fits the utterance's text:
:func:`relative_match`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ela.models.checkpoint import VocabCheckpoint
from ela.models.prograsp.modules import COLOUR, GEOMETRY, masked_log_softmax

RANK = 6  # features of a proposal's place among its image's proposals (rank_features)


def rank_features(geometry: np.ndarray) -> np.ndarray:
    """``[N, RANK]`` float32 from the proposals' ``[N, 8]`` box geometry (box_geometry): the rank of the
    centre's x and of its y among the image's proposals (0..1, 0.5 for a lone proposal), and whether it
    is the leftmost, the rightmost, the lowest in the image (nearest the camera) and the highest."""
    g = np.asarray(geometry, dtype=np.float32).reshape(-1, GEOMETRY)
    n = g.shape[0]
    out = np.zeros((n, RANK), dtype=np.float32)
    for col, axis in enumerate((4, 5)):  # the centre's x, then its y
        ranks = np.argsort(np.argsort(g[:, axis], kind="stable"), kind="stable")
        out[:, col] = ranks / (n - 1) if n > 1 else 0.5
    if n > 1:
        out[np.argmin(g[:, 4]), 2] = 1.0
        out[np.argmax(g[:, 4]), 3] = 1.0
        out[np.argmax(g[:, 5]), 4] = 1.0
        out[np.argmin(g[:, 5]), 5] = 1.0
    return out


@dataclass
class AnswerScorerConfig:
    feature_dim: int  # width of a CLIP crop feature and of the CLIP text embedding
    vocab_size: int  # words of the bag-of-words encoders (specials included)
    hidden: int = 128  # width of the scorer
    dropout: float = 0.1  # dropout before the refer logit
    # refer also reads the CLIP's zero-shot belief that a proposal is what the utterance names (a second
    # channel of ``match``, workers/prograsp/interpret.py's CategoryBelief; ModuleTrainConfig.aint_belief);
    # False in older checkpoints
    truth: bool = False


class AnswerScorer(nn.Module, VocabCheckpoint, kind="answer", config=AnswerScorerConfig):
    """A-int as s(r) = pol(a) · refer(r, q) + hint(a) · refer(r, a) over an image's proposals."""

    def __init__(self, cfg: AnswerScorerConfig):
        super().__init__()
        self.cfg = cfg
        h, d = cfg.hidden, cfg.feature_dim
        self.words = nn.Embedding(cfg.vocab_size, h, padding_idx=0)  # utterance words for refer
        self.answer_words = nn.Embedding(cfg.vocab_size, h, padding_idx=0)  # answer words for its reading
        self.text = nn.Sequential(nn.Linear(d + h, h), nn.GELU(), nn.Linear(h, h))
        self.region = nn.Sequential(nn.Linear(d + GEOMETRY + COLOUR + RANK, h), nn.GELU(), nn.Linear(h, h))
        self.refer_head = nn.Sequential(
            nn.Linear(3 * h + 1 + int(cfg.truth), h), nn.GELU(), nn.Dropout(cfg.dropout), nn.Linear(h, 1)
        )
        # the answer's reading: confirms / rejects / asks back (a softmax), and the gate of what it names
        self.reading = nn.Sequential(nn.Linear(h, h), nn.GELU(), nn.Linear(h, 4))

    @staticmethod
    def _bag(embedding: nn.Embedding, ids: torch.Tensor) -> torch.Tensor:
        keep = (ids != 0)[..., None]
        return (embedding(ids) * keep).sum(1) / keep.sum(1).clamp(min=1)

    def refer(self, regions: torch.Tensor, clip_text: torch.Tensor, ids: torch.Tensor,
              match: torch.Tensor) -> torch.Tensor:  # fmt: skip
        """How much an utterance refers to each proposal: ``regions`` [B, N, hidden] (encoded),
        ``clip_text`` [B, D], word ``ids`` [B, L] (0 = pad), ``match`` [B, N] (with ``cfg.truth``
        [B, N, 2]: the relative match and the category belief) → ``[B, N]`` logits."""
        t = self.text(torch.cat([clip_text, self._bag(self.words, ids)], dim=-1))[:, None]
        t = t.expand(-1, regions.shape[1], -1)
        match = match if match.dim() == 3 else match[..., None]
        return self.refer_head(torch.cat([regions, t, regions * t, match], dim=-1)).squeeze(-1)

    def encode_regions(self, crops: torch.Tensor, geometry: torch.Tensor, colour: torch.Tensor,
                       rank: torch.Tensor) -> torch.Tensor:  # fmt: skip
        """Proposals ``crops`` [B, N, D], ``geometry`` [B, N, 8], ``colour`` [B, N, 30], ``rank``
        [B, N, RANK] → ``[B, N, hidden]``."""
        return self.region(torch.cat([crops, geometry, colour, rank], dim=-1))

    def read(self, regions: torch.Tensor, q_text: torch.Tensor, q_ids: torch.Tensor, q_match: torch.Tensor,
             a_text: torch.Tensor, a_ids: torch.Tensor, a_match: torch.Tensor) -> torch.Tensor:  # fmt: skip
        """s(r) of one round over encoded ``regions`` [B, N, hidden]: the question's and the answer's CLIP
        ``*_text`` [B, D], word ``*_ids`` [B, L] and ``*_match`` [B, N] (relative_match) → ``[B, N]``."""
        pol, hint = self.polarity(a_ids)
        to_question = self.refer(regions, q_text, q_ids, q_match)
        to_answer = self.refer(regions, a_text, a_ids, a_match)
        return pol[:, None] * to_question + hint[:, None] * to_answer

    def polarity(self, a_ids: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(pol, hint), ``[B]`` each, of answers ``a_ids`` [B, L]: pol = P(confirms) − P(rejects) in −1..1
        (0 for an answer that asks back, so that it leaves every proposal as likely as the others:
        line 7 then follows VG), hint in 0..1 the weight of what the answer itself names."""
        out = self.reading(self._bag(self.answer_words, a_ids))
        p = out[:, :3].softmax(-1)
        return p[:, 0] - p[:, 1], torch.sigmoid(out[:, 3])

    def forward(self, crops: torch.Tensor, geometry: torch.Tensor, colour: torch.Tensor,
                rank: torch.Tensor, q_text: torch.Tensor, q_ids: torch.Tensor, q_match: torch.Tensor,
                a_text: torch.Tensor, a_ids: torch.Tensor, a_match: torch.Tensor,
                ) -> torch.Tensor:  # fmt: skip
        """s(r), ``[B, N]``, from the proposals (:meth:`encode_regions`) and one round (:meth:`read`);
        mask padded proposals outside."""
        regions = self.encode_regions(crops, geometry, colour, rank)
        return self.read(regions, q_text, q_ids, q_match, a_text, a_ids, a_match)


class RoundGrounding(AnswerScorer, kind="grounding-rounds"):
    """VG, P_V(r | I, D), as the instruction's reference plus every round's reading (the discriminative
    A-int's two parts, trained for VG's own labels)::

        P_V(r | I, D) = softmax_r [ refer(r, ℓ) + Σ_t s_t(r) ]

    The bag-of-words GroundingScorer of models/prograsp/modules.py blurs "yes" and "no" of different
    rounds into one mean; summing each round's s_t keeps which answer went with which question."""

    def forward_dialog(self, regions: tuple, instruction: tuple, rounds: tuple,
                       round_mask: torch.Tensor) -> torch.Tensor:  # fmt: skip
        """``regions`` (crops, geometry, colour, rank) as :meth:`encode_regions` takes them;
        ``instruction`` (text [B, D], ids [B, L], match [B, N]); ``rounds`` the six inputs of
        :meth:`read` with a round axis ([B, U, D], [B, U, L], [B, U, N] each for q and a) and
        ``round_mask`` [B, U] (True for a real round) → logits ``[B, N]``."""
        enc = self.encode_regions(*regions)
        out = self.refer(enc, *instruction)
        b, u = round_mask.shape
        if u:
            flat = [x.reshape(b * u, *x.shape[2:]) for x in rounds]
            per_round = self.read(enc.repeat_interleave(u, dim=0), *flat).view(b, u, -1)
            out = out + (per_round * round_mask[..., None]).sum(1)
        return out


def answer_loss(logits: torch.Tensor, mask: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of softmax_r s(r) over the proposals where ``mask`` [B, N] is True against the
    proposal ``target`` [B] (long) the answering user wanted."""
    logp = masked_log_softmax(logits, mask)
    return -logp.gather(1, target[:, None]).mean()
