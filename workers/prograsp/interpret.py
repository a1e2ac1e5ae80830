"""Training the discriminative A-int (models/prograsp/interpret.py) and reading it at test time.

Every train round's question is answered again by the simulated user wanting each proposal of the
image in turn, distractors included (R at test time holds whatever VG proposed): one example per
(question, proposal), the proposal the label. A share of the train scenes is held out; the epoch with
the lowest held-out loss is kept, and its held-out top-1 accuracy is reported beside chance.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence

import numpy as np
import torch

from ela.models.clip.model import encode_texts, load_clip
from ela.models.prograsp.interpret import (
    RANK,
    AnswerScorer,
    AnswerScorerConfig,
    RoundGrounding,
    answer_loss,
    rank_features,
)
from ela.models.prograsp.modules import (
    COLOUR,
    GEOMETRY,
    grounding_loss,
    masked_log_softmax,
    pad,
    relative_match,
)
from ela.models.text import WordTokenizer
from ela.platform.progress import report_epoch
from ela.sim.prograsp.sim_user import SimUser, parse_mention
from ela.sim.world.captions import category_prompt
from ela.sim.world.objects import CATEGORIES
from ela.workers.prograsp.features import match_box


def answer_examples(records, feats: dict, scenes: dict, seed: int = 0) -> list[tuple[str, str, str, int]]:
    """(record id, q, a, k) for every distinct question q of each record's rounds and every proposal k
    of its image: a, the simulated user's answer to q had it wanted k."""
    out, seen = [], set()
    for r in records:
        graph, feat = scenes[r.id]["graph"], feats[r.id]
        for qa in r.rounds:
            if (r.id, qa.question) in seen:
                continue
            seen.add((r.id, qa.question))
            for k, obj in enumerate(int(i) for i in feat["object_ids"]):
                user = SimUser(obj, graph, random.Random(f"{seed}:{r.id}:{qa.question}:{obj}"))
                out.append((r.id, qa.question, user.answer(qa.question), k))
    return out


def embed_texts(clip_model, clip_tok, texts: Sequence[str], batch: int = 256) -> dict[str, np.ndarray]:
    """{text: its L2-normalized CLIP text embedding [D]} in batches of ``batch``."""
    texts = sorted(set(texts))
    out = {}
    for i in range(0, len(texts), batch):
        chunk = texts[i : i + batch]
        out.update(zip(chunk, encode_texts(clip_model, clip_tok, chunk), strict=True))
    return out


class CategoryBelief:
    """The backbone's zero-shot belief that a proposal is what an utterance names: for each category c
    the utterance names as its object (the object vocabulary of sim/prograsp/sim_user.parse_mention,
    the CLIP's own zero-shot classes; a landmark, "next to the bowl", is not the object), log P_CLIP(c |
    crop) as a softmax over every category's prompt at the CLIP's logit scale, summed; 0 for an
    utterance that names no category."""

    def __init__(self, embed: Callable[[list[str]], list[np.ndarray]], logit_scale: float):
        self.categories = list(CATEGORIES)
        self.index = {c: i for i, c in enumerate(self.categories)}
        self.class_emb = np.stack(embed([category_prompt(c) for c in self.categories]))
        self.scale = float(logit_scale)
        self._named: dict[str, list[int]] = {}

    @classmethod
    def of_clip(cls, clip_model, clip_tok) -> CategoryBelief:
        """The belief of a loaded CLIP model and its tokenizer."""
        return cls(
            lambda texts: encode_texts(clip_model, clip_tok, texts), clip_model.logit_scale.exp().item()
        )

    def log_probs(self, crops: np.ndarray) -> np.ndarray:
        """``[N, C]`` log P_CLIP(category | crop) of L2-normalized crop embeddings ``crops`` [N, D]."""
        logits = self.scale * np.asarray(crops, dtype=np.float32) @ self.class_emb.T
        return logits - np.logaddexp.reduce(logits, axis=1, keepdims=True)

    def named(self, text: str) -> list[int]:
        """The category indices ``text`` names (parsed once per text)."""
        if text not in self._named:
            self._named[text] = [self.index[c] for c in parse_mention(text).categories if c in self.index]
        return self._named[text]

    def score(self, log_probs: np.ndarray, text: str) -> np.ndarray:
        """``[N]`` float32: Σ log P_CLIP(c | crop) over the categories ``text`` names, from the image's
        ``log_probs`` [N, C] (:meth:`log_probs`); zeros for a text that names none."""
        return log_probs[:, self.named(text)].sum(axis=1).astype(np.float32)

    def truth(self, crops: np.ndarray, text: str) -> np.ndarray:
        """:meth:`score` of ``text`` for L2-normalized crop embeddings ``crops`` [N, D]."""
        if not self.named(text):
            return np.zeros(len(crops), dtype=np.float32)
        return self.score(self.log_probs(crops), text)


class AnswerReader:
    """The tensors :class:`AnswerScorer` reads for (image, question, answer) triples and
    :class:`RoundGrounding` for (image, dialog) pairs; ``text`` maps each utterance to its CLIP text
    embedding (the caller fills it). With a ``belief`` (a model trained with ``truth``), each
    utterance's match gains the :class:`CategoryBelief` channel."""

    def __init__(self, tokenizer: WordTokenizer, text: dict[str, np.ndarray],
                 belief: CategoryBelief | None = None):  # fmt: skip
        self.tok, self.text, self.belief = tokenizer, text, belief

    @staticmethod
    def proposals(feats: Sequence[dict]) -> tuple[tuple, torch.Tensor]:
        """((crops [B, N, D], geometry [B, N, 8], colour [B, N, 30], rank [B, N, RANK]), mask [B, N])
        of images with N or fewer proposals, zero-padded."""
        n, b, d = max(f["crops"].shape[0] for f in feats), len(feats), feats[0]["crops"].shape[1]
        crops, geo = torch.zeros(b, n, d), torch.zeros(b, n, GEOMETRY)
        colour, rank = torch.zeros(b, n, COLOUR), torch.zeros(b, n, RANK)
        mask = torch.zeros(b, n, dtype=torch.bool)
        for i, f in enumerate(feats):
            k = f["crops"].shape[0]
            crops[i, :k], geo[i, :k], colour[i, :k] = f["crops"], f["geometry"], f["colour"]
            rank[i, :k] = torch.from_numpy(rank_features(f["geometry"].numpy()))
            mask[i, :k] = True
        return (crops, geo, colour, rank), mask

    def utterances(self, feats: Sequence[dict], texts: Sequence[str], n: int) -> tuple:
        """(CLIP text [B, D], word ids [B, L], relative match [B, n]; with a belief [B, n, 2], the
        second channel :meth:`CategoryBelief.truth`) of one utterance per image."""
        match = torch.zeros(len(feats), n, 1 if self.belief is None else 2)
        for i, (f, t) in enumerate(zip(feats, texts, strict=True)):
            crops, k = f["crops"].numpy(), f["crops"].shape[0]
            match[i, :k, 0] = torch.from_numpy(relative_match(crops, self.text[t]))
            if self.belief is not None:
                match[i, :k, 1] = torch.from_numpy(self.belief.truth(crops, t))
        match = match[..., 0] if self.belief is None else match
        clip_text = torch.from_numpy(np.stack([self.text[t] for t in texts]))
        return clip_text, pad([self.tok.encode(t) or [self.tok.unk_id] for t in texts]), match

    def batch(self, items: Sequence[tuple[dict, str, str]]) -> tuple[tuple, torch.Tensor]:
        """The model's inputs for ``items`` (feat, question, answer) and the proposals' mask [B, N]."""
        feats = [f for f, _, _ in items]
        regions, mask = self.proposals(feats)
        n = mask.shape[1]
        question = self.utterances(feats, [q for _, q, _ in items], n)
        answer = self.utterances(feats, [a for _, _, a in items], n)
        return (*regions, *question, *answer), mask

    def dialog_batch(self, items: Sequence[tuple[dict, Sequence[str]]]) -> tuple[tuple, torch.Tensor]:
        """:meth:`RoundGrounding.forward_dialog`'s inputs for ``items`` (feat, dialog [ℓ, q_1, a_1, ...])
        and the proposals' mask [B, N]."""
        feats = [f for f, _ in items]
        regions, mask = self.proposals(feats)
        b, n = mask.shape
        u = max(1, max((len(d) - 1) // 2 for _, d in items))
        round_mask = torch.zeros(b, u, dtype=torch.bool)
        qs, ans = [], []
        for i, (_, dialog) in enumerate(items):
            rounds = [(dialog[1 + 2 * t], dialog[2 + 2 * t]) for t in range((len(dialog) - 1) // 2)]
            round_mask[i, : len(rounds)] = True
            rounds += [(dialog[0], dialog[0])] * (u - len(rounds))  # padding rounds, masked out
            qs += [q for q, _ in rounds]
            ans += [a for _, a in rounds]
        repeated = [f for f in feats for _ in range(u)]
        q, a = self.utterances(repeated, qs, n), self.utterances(repeated, ans, n)
        rounds = tuple(x.view(b, u, *x.shape[1:]) for x in (*q, *a))
        instruction = self.utterances(feats, [d[0] for _, d in items], n)
        return (regions, instruction, rounds, round_mask), mask

    @torch.no_grad()
    def log_probs(self, model: AnswerScorer, feat: dict, question: str, answer: str) -> np.ndarray:
        """``[N]`` log P(r | I, q, a) over every proposal of the image (line 7's log P_A up to a constant)."""
        inputs, mask = self.batch([(feat, question, answer)])
        return masked_log_softmax(model(*inputs), mask)[0].numpy()

    @torch.no_grad()
    def dialog_log_probs(self, model: RoundGrounding, feat: dict, dialog: Sequence[str]) -> np.ndarray:
        """``[N]`` log P_V(r | I, D) over every proposal of the image."""
        inputs, mask = self.dialog_batch([(feat, list(dialog))])
        return masked_log_softmax(model.forward_dialog(*inputs), mask)[0].numpy()


def train_answer_scorer(cfg, records, feats: dict, scenes: dict, clip_path: str) -> tuple[dict, dict]:
    """A-int on every (question, proposal) of ``records`` (see the module docstring) with the
    ``ModuleTrainConfig`` ``cfg``; returns (checkpoint, metrics: examples, held-out accuracy and chance,
    the kept epoch and a per-epoch ``history`` of loss and held-out loss)."""
    examples = answer_examples(records, feats, scenes, cfg.seed)
    if not examples:
        raise ValueError("train aint: the train split has no question/answer rounds to learn from")
    reader = _reader(clip_path, [t for _, q, a, _ in examples for t in (q, a)], cfg.aint_belief)
    model = AnswerScorer(
        AnswerScorerConfig(_width(reader), len(reader.tok), cfg.vg_hidden, truth=cfg.aint_belief)
    )

    def loss_and_hits(batch: list) -> tuple[torch.Tensor, list[int]]:
        inputs, mask = reader.batch([(feats[rid], q, a) for rid, q, a, _ in batch])
        logits, target = model(*inputs), torch.tensor([k for *_, k in batch])
        hits = (logits.masked_fill(~mask, float("-inf")).argmax(-1) == target).int().tolist()
        return answer_loss(logits, mask, target), hits

    metrics = fit_heldout(model, examples, loss_and_hits, cfg, cfg.aint_epochs, feats)
    return model.checkpoint(reader.tok, role="aint", objective="discriminative"), metrics


def grounding_examples(records, feats: dict) -> list[tuple[str, list[str], list[int]]]:
    """VG's (record id, dialog prefix D≤n = [ℓ, q_1, a_1, ..., q_n, a_n], proposal indices of R_n) for
    every region label R_n of ``records`` (eq. 4.2)."""
    out = []
    for r in records:
        dialog = [r.instruction]
        for n, boxes in enumerate(r.region_labels or [r.candidates]):
            if n:
                dialog = [*dialog, r.rounds[n - 1].question, r.rounds[n - 1].answer]
            out.append((r.id, dialog, sorted({match_box(feats[r.id], b) for b in boxes})))
    return out


def train_round_grounding(cfg, records, feats: dict, clip_path: str) -> tuple[dict, dict]:
    """VG as :class:`RoundGrounding` on every (record, D≤n, R_n) of ``records`` (eq. 4.2: the target
    mass spread over R_n) with the ``ModuleTrainConfig`` ``cfg``; returns (checkpoint, metrics as
    :func:`train_answer_scorer`'s, held-out accuracy: the top-1 proposal is in R_n)."""
    examples = grounding_examples(records, feats)
    reader = _reader(clip_path, [t for _, dialog, _ in examples for t in dialog])
    model = RoundGrounding(AnswerScorerConfig(_width(reader), len(reader.tok), cfg.vg_hidden))

    def loss_and_hits(batch: list) -> tuple[torch.Tensor, list[int]]:
        inputs, mask = reader.dialog_batch([(feats[rid], dialog) for rid, dialog, _ in batch])
        logits = model.forward_dialog(*inputs)
        targets = torch.zeros_like(logits)
        for i, (_, _, want) in enumerate(batch):
            targets[i, want] = 1.0
        top = logits.masked_fill(~mask, float("-inf")).argmax(-1)
        return grounding_loss(logits, mask, targets), [
            int(targets[i, k] > 0) for i, k in enumerate(top.tolist())
        ]

    metrics = fit_heldout(model, examples, loss_and_hits, cfg, cfg.vg_epochs, feats)
    return model.checkpoint(reader.tok, role="vg", objective="rounds"), metrics


def _reader(clip_path: str, texts: list[str], belief: bool = False) -> AnswerReader:
    clip_model, _, clip_tok, _ = load_clip(clip_path)
    belief = CategoryBelief.of_clip(clip_model, clip_tok) if belief else None
    return AnswerReader(WordTokenizer.build(texts), embed_texts(clip_model, clip_tok, texts), belief)


def _width(reader: AnswerReader) -> int:
    return int(next(iter(reader.text.values())).shape[0])


def fit_heldout(model: torch.nn.Module, examples: list, loss_and_hits, cfg, epochs: int, feats: dict) -> dict:
    """Train ``model`` on ``examples`` (tuples whose first item is the record id) for ``epochs`` with
    AdamW, ``cfg.aint_holdout`` of the records held out; ``loss_and_hits(batch)`` → (mean loss, 1/0 per
    example). The epoch with the lowest held-out loss is kept. Returns the metrics (examples, held-out
    examples, accuracy and chance (1 / proposals), kept epoch, final loss, per-epoch ``history``)."""
    ids = sorted({e[0] for e in examples})
    k = round(cfg.aint_holdout * len(ids)) if len(ids) > 1 else 0
    held = set(random.Random(cfg.seed).sample(ids, min(k, len(ids) - 1)))
    fit, test = [e for e in examples if e[0] not in held], [e for e in examples if e[0] in held]
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    rng, history, best = random.Random(cfg.seed), [], {"loss": float("inf"), "epoch": 0, "state": None}
    for epoch in range(epochs):
        model.train()
        order = list(range(len(fit)))
        rng.shuffle(order)
        losses = []
        for i in range(0, len(order), cfg.batch_size):
            loss, _ = loss_and_hits([fit[j] for j in order[i : i + cfg.batch_size]])
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        record = {"epoch": epoch + 1, "loss": float(np.mean(losses))}
        if test:
            record["val_loss"], record["val_acc"] = _evaluate(model, test, loss_and_hits, cfg.batch_size)
            if record["val_loss"] < best["loss"]:
                state = {k: v.detach().clone() for k, v in model.state_dict().items()}
                best = {"loss": record["val_loss"], "epoch": epoch + 1, "state": state}
        history.append(record)
        report_epoch(record, epochs)
    if best["state"] is not None:
        model.load_state_dict(best["state"])
    model.eval()
    kept = history[best["epoch"] - 1] if best["epoch"] else history[-1]
    chance = [1.0 / feats[e[0]]["crops"].shape[0] for e in test]
    return {
        "examples": len(fit),
        "heldout_examples": len(test),
        "best_epoch": best["epoch"] or len(history),
        "heldout_acc": kept.get("val_acc", float("nan")),
        "heldout_chance": float(np.mean(chance)) if chance else float("nan"),
        "final_loss": history[-1]["loss"],
        "history": history,
    }


@torch.no_grad()
def _evaluate(model: torch.nn.Module, examples: list, loss_and_hits, size: int) -> tuple[float, float]:
    """(mean loss, mean hit) of ``model`` on ``examples``."""
    model.eval()
    losses, hits = [], []
    for i in range(0, len(examples), size):
        batch = examples[i : i + size]
        loss, h = loss_and_hits(batch)
        losses.append(float(loss) * len(batch))
        hits += h
    model.train()
    return float(np.sum(losses) / len(examples)), float(np.mean(hits))
