"""GST's roles as plain classes (§3.3): the questioner and teacher generators, the perplexity filter
and the VisDial evaluator (the dialog learner is workers/gst/learner.py). ``workers/gst/actors.py``
wraps them for Ray.

Dialogs are dicts ``{"image_id", "caption", "rounds": [{"question", "answer", "ppl"?, "kept"?}],
"silver"?}``; ``regions`` maps image id → a ``[R, D]`` float tensor of CLIP image tokens; ``dense``
maps image id → its dense relevance annotations, one ``{"round_id" (1-based), "relevance" [100]}`` or
a list of them (SimDial annotates every round, VisDial one per dialog).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ela.models.decoding import SamplingConfig, ngrams, sample
from ela.models.dialog import DialogModel, Memory
from ela.models.gst.data import (
    answer_context,
    history_ids,
    pad,
    target_ids,
)
from ela.models.metrics import gt_ranks, ndcg_per_round, sparse_metrics


def _stack(regions: dict[int, torch.Tensor], ids: Sequence[int]) -> torch.Tensor:
    return torch.stack([regions[i] for i in ids])


class Questioner:
    """``P_Q(q_t | v, d_<t)``: samples the next question of each dialog, never repeating a 4-gram of
    that dialog's earlier questions. With ``well_formed`` (a test of a question's form, e.g. SimDial's
    sim/gst/question_forms.py), a question that fails it is asked again, up to ``reask`` times;
    ``stats`` counts the questions asked, re-asked and still malformed."""

    def __init__(
        self,
        checkpoint: str,
        sampling: SamplingConfig | None = None,
        well_formed: Callable[[str], bool] | None = None,
        reask: int = 0,
    ):
        self.model, self.tok, _ = DialogModel.from_checkpoint(checkpoint)
        self.sampling = sampling or SamplingConfig()
        self.well_formed, self.reask = well_formed, reask
        self.stats = {"asked": 0, "reasked": 0, "malformed": 0}

    def ask(self, dialogs: Sequence[dict], regions: dict[int, torch.Tensor], generator=None) -> list[str]:
        context = pad([history_ids(self.tok, d["caption"], d["rounds"]) for d in dialogs], left=True)
        memory = self.model.encode(_stack(regions, [d["image_id"] for d in dialogs]), context)
        n = self.sampling.block_ngram
        banned = [
            set().union(*(ngrams(self.tok.encode(r["question"]), n) for r in d["rounds"])) for d in dialogs
        ]
        out = self._sample(memory, banned, generator)
        self.stats["asked"] += len(out)
        for _ in range(self.reask if self.well_formed is not None else 0):
            bad = [i for i, q in enumerate(out) if not self.well_formed(q)]
            if not bad:
                break
            self.stats["reasked"] += len(bad)
            rows = torch.tensor(bad)
            again = memory.select(rows)
            for i, q in zip(bad, self._sample(again, [banned[i] for i in bad], generator), strict=True):
                out[i] = q
        if self.well_formed is not None:
            self.stats["malformed"] += sum(not self.well_formed(q) for q in out)
        return out

    def _sample(self, memory: Memory, banned: list[set], generator) -> list[str]:
        out = sample(self.model, memory, self.tok.bos_id, self.tok.eos_id, self.sampling, banned, generator)
        return [self.tok.decode(ids) or "?" for ids in out]


class Teacher:
    """``P_T(a_t | v, d_<t, q_t)``: samples answers and tags each with its perplexity (eq. 3.2)."""

    def __init__(self, checkpoint: str, sampling: SamplingConfig | None = None):
        self.model, self.tok, _ = DialogModel.from_checkpoint(checkpoint)
        self.sampling = sampling or SamplingConfig(block_ngram=0)

    def _context(self, dialogs: Sequence[dict], questions: Sequence[str]) -> torch.Tensor:
        pairs = zip(dialogs, questions, strict=True)
        n = self.model.cfg.max_context
        contexts = [answer_context(self.tok, d["caption"], d["rounds"], q, max_len=n) for d, q in pairs]
        return pad(contexts, left=True)

    def answer(self, dialogs, questions, regions, generator=None) -> list[tuple[str, float]]:
        context = self._context(dialogs, questions)
        image = _stack(regions, [d["image_id"] for d in dialogs])
        memory = self.model.encode(image, context)
        out = sample(self.model, memory, self.tok.bos_id, self.tok.eos_id, self.sampling, None, generator)
        answers = [self.tok.decode(ids) for ids in out]
        targets = pad([[self.tok.bos_id, *ids, self.tok.eos_id] for ids in out])
        ppl = self.model.perplexity(image, context, targets)
        return list(zip(answers, ppl.tolist(), strict=True))


def generate_dialogs(
    questioner: Questioner,
    teacher: Teacher,
    images: Sequence[dict],
    regions: dict[int, torch.Tensor],
    rounds: int = 10,
    seed: int = 0,
) -> list[dict]:
    """Silver dialogs for ``images`` (``{"image_id", "caption"}``): questioner and teacher alternate
    for ``rounds`` rounds over the whole batch; each answer carries the teacher's perplexity."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    dialogs = [
        {"image_id": im["image_id"], "caption": im["caption"], "rounds": [], "silver": True} for im in images
    ]
    for _ in range(rounds):
        questions = questioner.ask(dialogs, regions, gen)
        answers = teacher.answer(dialogs, questions, regions, gen)
        for d, q, (a, ppl) in zip(dialogs, questions, answers, strict=True):
            d["rounds"].append({"question": q, "answer": a, "ppl": ppl})
    return dialogs


@dataclass
class PerplexityFilter:
    """Keeps silver answers whose teacher perplexity is below ``tau`` (PPL, §3.3; τ = 50 in §3.4.4)."""

    tau: float = 50.0
    enabled: bool = True  # False: the "without PPL" ablation keeps every answer
    stats: dict = field(default_factory=dict)

    def apply(self, dialogs: Sequence[dict]) -> list[dict]:
        kept = total = 0
        out = []
        for d in dialogs:
            rounds = [{**r, "kept": (not self.enabled) or r["ppl"] < self.tau} for r in d["rounds"]]
            kept += sum(r["kept"] for r in rounds)
            total += len(rounds)
            out.append({**d, "rounds": rounds})
        self.stats = {"kept": kept, "total": total, "kept_fraction": kept / total if total else 0.0}
        return out


class VisDialEvaluator:
    """Scores every answer option by its summed token log-likelihood and applies the VisDial protocol:
    R@1/5/10, MRR and mean rank over all rounds, NDCG on the densely annotated rounds."""

    def __init__(self, checkpoint: str, batch_rounds: int = 16):
        self.model, self.tok, self.ckpt = DialogModel.from_checkpoint(checkpoint)
        self.batch_rounds = batch_rounds

    def option_scores(self, dialogs, regions) -> tuple[torch.Tensor, torch.Tensor, list[tuple[int, int]]]:
        """→ scores [N, 100], gt_index [N], and (image_id, round index) of each of the N rounds."""
        items = [(d, t) for d in dialogs for t in range(len(d["rounds"]))]
        scores, where = [], []
        for start in range(0, len(items), self.batch_rounds):
            chunk = items[start : start + self.batch_rounds]
            n = self.model.cfg.max_context
            context = pad([answer_context(self.tok, d["caption"], d["rounds"][:t], d["rounds"][t]["question"],
                                          max_len=n) for d, t in chunk], left=True)  # fmt: skip
            image = _stack(regions, [d["image_id"] for d, _ in chunk])
            options = [target_ids(self.tok, o, self.model.cfg.max_target) for d, t in chunk
                       for o in d["rounds"][t]["options"]]  # fmt: skip
            options = pad(options)
            opts = options.view(len(chunk), -1, options.shape[-1])
            scores.append(self.model.score_options(image, context, opts))
            where += [(d["image_id"], t) for d, t in chunk]
        gt = torch.tensor([d["rounds"][t]["gt_index"] for d, t in items])
        return torch.cat(scores), gt, where

    def evaluate(self, dialogs: Sequence[dict], regions, dense: Mapping[int, Any] | None = None) -> dict:
        """The VisDial protocol on every round of ``dialogs`` (``visdial_protocol``): the metrics and
        their per-round ``units``; ``dense`` as in the module docstring."""
        scores, gt, where = self.option_scores(dialogs, regions)
        return visdial_protocol(scores, gt, where, dense)


def dense_rounds(dense: Mapping[int, Any] | None) -> dict[tuple[int, int], list[float]]:
    """``dense`` (module docstring) as ``{(image_id, round_id): relevance [100]}``, round_id 1-based."""
    out = {}
    for image_id, given in (dense or {}).items():
        for a in [given] if isinstance(given, Mapping) else given:
            out[int(image_id), int(a["round_id"])] = a["relevance"]
    return out


def visdial_protocol(scores: Any, gt_index: Any, where: Sequence[tuple[int, int]], dense=None) -> dict:
    """The VisDial metrics of option scores, with the per-round values two models are paired on.

    Args:
        scores: ``[N, 100]`` option scores of N rounds, higher = better (a model's log-likelihoods,
            or a baseline's).
        gt_index: ``[N]`` the ground-truth option of each round.
        where: ``(image_id, round index)`` of each round, the index 0-based.
        dense: the dense relevance annotations (module docstring), or None.

    Returns:
        ``{"r@1", "r@5", "r@10", "mrr", "mean"}`` over all rounds, ``"ndcg"`` over the annotated ones
        (when there are any), and ``"units"``: ``{"image_id", "round" (1-based), "rank" (of the ground
        truth, 1..100), "ndcg" (None where the round has no annotation)}``, lists of N.
    """
    metrics: dict[str, Any] = sparse_metrics(scores, gt_index)
    relevance = dense_rounds(dense)
    per_round: list[float | None] = [None] * len(where)
    rows = [i for i, (image_id, t) in enumerate(where) if (image_id, t + 1) in relevance]
    if rows:
        values = ndcg_per_round(scores[rows], [relevance[where[i][0], where[i][1] + 1] for i in rows])
        metrics["ndcg"] = float(values.mean())
        for i, v in zip(rows, values.tolist(), strict=True):
            per_round[i] = v
    metrics["units"] = {"image_id": [int(i) for i, _ in where], "round": [int(t) + 1 for _, t in where],
                        "rank": gt_ranks(scores, gt_index).tolist(), "ndcg": per_round}  # fmt: skip
    return metrics


def merge_units(parts: Sequence[Mapping[str, list]]) -> dict:
    """The VisDial metrics of rounds scored in parts (e.g. a split's dialogs over several workers):
    ``visdial_protocol``'s output for the concatenated ``units`` of ``parts``."""
    units = {key: [v for part in parts for v in part[key]] for key in ("image_id", "round", "rank", "ndcg")}
    ranks = np.asarray(units["rank"], dtype=np.float64)
    metrics: dict[str, Any] = {"r@1": float(np.mean(ranks <= 1)), "r@5": float(np.mean(ranks <= 5)),
                               "r@10": float(np.mean(ranks <= 10)), "mrr": float(np.mean(1.0 / ranks)),
                               "mean": float(np.mean(ranks))}  # fmt: skip
    dense = [v for v in units["ndcg"] if v is not None]
    if dense:
        metrics["ndcg"] = float(np.mean(dense))
    return {**metrics, "units": units}


def judge_against_scenes(
    questioner: Questioner,
    first: Teacher,
    second: Teacher,
    images: Sequence[dict],
    regions: dict[int, torch.Tensor],
    rounds: int = 5,
    seed: int = 0,
) -> dict:
    """The human evaluation of §3.7, automated: SimDial knows the truth. The questioner asks, ``first``
    answers (its answers form the history), ``second`` answers the same questions with the same
    history; each answer that can be judged from the scene graph (``images[i]["graph"]``) is right or
    wrong. Returns win / lose / tie rates of ``second`` over ``first`` as in Table 3.5, the answers
    judged, and how many of them each got right (``first_right``, ``second_right``)."""
    from ela.sim.gst.simdial import judge, truth_of
    from ela.sim.world.objects import CATEGORIES

    categories = sorted(CATEGORIES)
    gen = torch.Generator().manual_seed(seed)
    dialogs = [{"image_id": im["image_id"], "caption": im["caption"], "rounds": []} for im in images]
    win = lose = tie = right_a = right_b = 0
    for _ in range(rounds):
        questions = questioner.ask(dialogs, regions, gen)
        answers_a = first.answer(dialogs, questions, regions, gen)
        answers_b = second.answer(dialogs, questions, regions, gen)
        for im, d, q, (a, _), (b, _) in zip(images, dialogs, questions, answers_a, answers_b, strict=True):
            d["rounds"].append({"question": q, "answer": a})
            truth = truth_of(q, im["graph"], categories)
            if truth is None:
                continue
            ok_a, ok_b = judge(truth, a), judge(truth, b)
            win, lose, tie = win + (ok_b and not ok_a), lose + (ok_a and not ok_b), tie + (ok_a == ok_b)
            right_a, right_b = right_a + ok_a, right_b + ok_b
    n = max(1, win + lose + tie)
    return {"judged": win + lose + tie, "win": win / n, "lose": lose / n, "tie": tie / n,
            "first_right": right_a, "second_right": right_b}  # fmt: skip


def silver_accuracy(dialogs: Sequence[dict], graphs: dict[int, dict]) -> dict:
    """Accuracy of the silver answers the perplexity filter kept and dropped, judged against the scene
    graphs of in-domain images (does low perplexity mean correct, as §3.3 hypothesizes?)."""
    from ela.sim.gst.simdial import judge, truth_of
    from ela.sim.world.objects import CATEGORIES

    categories = sorted(CATEGORIES)
    tally = {True: [0, 0], False: [0, 0]}  # kept -> [right, judged]
    for d in dialogs:
        graph = graphs.get(d["image_id"])
        if graph is None:
            continue
        for r in d["rounds"]:
            truth = truth_of(r["question"], graph, categories)
            if truth is not None:
                tally[bool(r["kept"])][0] += judge(truth, r["answer"])
                tally[bool(r["kept"])][1] += 1
    out = {}
    for kept, (right, judged) in tally.items():
        name = "kept" if kept else "dropped"
        out[f"{name}_judged"] = judged
        out[f"{name}_right"] = right
        out[f"{name}_accuracy"] = right / judged if judged else float("nan")
    return out
