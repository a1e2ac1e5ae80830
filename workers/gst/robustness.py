"""GST's robustness analysis (§3.6) on the densely annotated rounds, scored by NDCG:

- FGSM on the image regions with the relevance-weighted gradient of eq. 3.4, for several ε;
- the random token attack: mask a share of the dialog history's tokens and let a masked language
  model trained on the dialog corpus recover them, over several seeds;
- the coreference attack: replace the history's words (and pronouns) that refer to the question's
  objects with their closest synonym from a table.
"""

from __future__ import annotations

import importlib.resources
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
import yaml

from ela.models.dialog import DialogModel
from ela.models.gst.data import answer_context, history_ids, pad, target_ids
from ela.models.gst.mlm import DialogMLM, random_token_attack
from ela.models.metrics import ndcg_per_round
from ela.workers.gst.roles import dense_rounds

# the synonym table ships with GST's sim data
SYNONYMS = Path(str(importlib.resources.files("ela.sim.gst") / "data" / "synonyms.yaml"))


def load_synonyms(path: str | Path = SYNONYMS) -> dict[str, list[str]]:
    table = yaml.safe_load(Path(path).read_text())
    if not isinstance(table, dict) or not all(isinstance(v, list) and v for v in table.values()):
        raise ValueError(f"{path}: expected a mapping of word -> non-empty list of synonyms")
    return {str(k): [str(s) for s in v] for k, v in table.items()}


def coreference_attack(caption: str, rounds: Sequence[dict], question: str, synonyms: dict[str, list[str]]):
    """(caption, rounds) with every history mention of the question's objects, and the pronouns that
    refer to them, replaced by the closest synonym."""
    q = question.lower()
    targets = [
        w for w in synonyms if w not in ("it", "they", "them") and re.search(rf"\b{re.escape(w)}s?\b", q)
    ]
    words = targets + ["it", "they", "them"]

    def swap(text: str) -> str:
        for w in words:
            text = re.sub(rf"\b{re.escape(w)}\b", synonyms[w][0], text, flags=re.IGNORECASE)
        return text

    return swap(caption), [
        {**r, "question": swap(r["question"]), "answer": swap(r["answer"])} for r in rounds
    ]


class RobustnessEvaluator:
    """NDCG of one checkpoint on the dense rounds of ``dialogs`` under each attack; ``dense`` maps image
    id → one ``{"round_id" (1-based), "relevance" [100]}`` or a list of them (workers/gst/roles.py)."""

    def __init__(self, checkpoint: str, dialogs: Sequence[dict], dense: dict, regions: dict,
                 batch: int = 8):  # fmt: skip
        self.model, self.tok, _ = DialogModel.from_checkpoint(checkpoint)
        relevance = dense_rounds(dense)
        self.items = [(d, t) for d in dialogs for t in range(len(d["rounds"]))
                      if (d["image_id"], t + 1) in relevance]  # fmt: skip
        if not self.items:
            raise ValueError("no dialog has a dense annotation: robustness needs NDCG rounds")
        self.relevance = torch.tensor([relevance[d["image_id"], t + 1] for d, t in self.items])
        self.regions, self.batch = regions, batch

    @property
    def units(self) -> dict[str, list[int]]:
        """``{"image_id", "round" (1-based)}`` of the rounds ``ndcg_rounds`` scores, in its order."""
        return {"image_id": [d["image_id"] for d, _ in self.items], "round": [t + 1 for _, t in self.items]}

    def _context(self, d: dict, t: int, history: Callable | None) -> list[int]:
        caption, rounds = d["caption"], d["rounds"][:t]
        ids = history(d, t) if history is not None else None
        return answer_context(
            self.tok, caption, rounds, d["rounds"][t]["question"], ids, self.model.cfg.max_context
        )

    def ndcg(self, history: Callable | None = None, eps: float = 0.0) -> float:
        """The mean of ``ndcg_rounds``: NDCG over the dense rounds, in 0..1."""
        return float(self.ndcg_rounds(history, eps).mean())

    def ndcg_rounds(self, history: Callable | None = None, eps: float = 0.0) -> np.ndarray:
        """``[N]`` NDCG of each dense round (``units`` order); ``history(dialog, t) -> ids`` perturbs
        the dialog history; ``eps`` > 0 applies FGSM (eq. 3.4)."""
        scores = []
        for start in range(0, len(self.items), self.batch):
            chunk = self.items[start : start + self.batch]
            image = torch.stack([self.regions[d["image_id"]] for d, _ in chunk])
            context = pad([self._context(d, t, history) for d, t in chunk], left=True)
            options = pad([target_ids(self.tok, o, self.model.cfg.max_target) for d, t in chunk
                           for o in d["rounds"][t]["options"]])  # fmt: skip
            options = options.view(len(chunk), -1, options.shape[-1])
            if eps > 0:
                image = self.fgsm(image, context, options, self.relevance[start : start + len(chunk)], eps)
            scores.append(self.model.score_options(image, context, options))
        return ndcg_per_round(torch.cat(scores), self.relevance)

    def fgsm(self, image, context, options, relevance, eps: float) -> torch.Tensor:
        """v + ε · sign(Σ_c r(a_c) ∇_v L(c_t, a_c)), L the option's negative log-likelihood (eq. 3.4)."""
        image = image.clone().requires_grad_(True)
        b, k, s = options.shape
        memory = self.model.encode(image, context).repeat(k)
        nll = -self.model.token_logprobs(memory, options.reshape(b * k, s)).sum(-1).view(b, k)
        (grad,) = torch.autograd.grad((relevance * nll).sum(), image)
        return (image + eps * grad.sign()).detach()

    def random_tokens(self, rate: float, mlm: DialogMLM, seed: int) -> float:
        gen = torch.Generator().manual_seed(seed)

        def history(d, t):
            ids = history_ids(self.tok, d["caption"], d["rounds"][:t])
            return random_token_attack(ids, rate, mlm, self.tok, gen)

        return self.ndcg(history)

    def coreference(self, synonyms: dict[str, list[str]]) -> float:
        def history(d, t):
            caption, rounds = coreference_attack(
                d["caption"], d["rounds"][:t], d["rounds"][t]["question"], synonyms
            )
            return history_ids(self.tok, caption, rounds)

        return self.ndcg(history)


def robustness_report(evaluator: RobustnessEvaluator, mlm: Callable[[], DialogMLM],
                      synonyms: dict, epsilons: Sequence[float], rates: Sequence[float],
                      seeds: int) -> dict:  # fmt: skip
    """Every attack's NDCG for one checkpoint: ``clean``, ``fgsm_<ε>``, ``coreference`` and ``tokens_<rate>``
    (mean and std over ``seeds``); and ``units``: the per-round NDCG, clean and under each FGSM ε
    (``{"image_id", "round", "clean", "fgsm_<ε>"...}``), for pairing two models' drops round by round.
    ``mlm()`` returns the MLM; it is called after the attacks that need none, so the MLM can still be
    training meanwhile (workers/gst/actors.py)."""
    clean = evaluator.ndcg_rounds()
    out: dict = {"clean": float(clean.mean())}
    units = {**evaluator.units, "clean": clean.tolist()}
    for eps in epsilons:
        attacked = evaluator.ndcg_rounds(eps=eps)
        out[f"fgsm_{eps:g}"], units[f"fgsm_{eps:g}"] = float(attacked.mean()), attacked.tolist()
    out["coreference"] = evaluator.coreference(synonyms)
    if rates:
        model = mlm()
        for rate in rates:
            runs = torch.tensor([evaluator.random_tokens(rate, model, seed) for seed in range(seeds)])
            out[f"tokens_{rate:g}"] = float(runs.mean())
            out[f"tokens_{rate:g}_std"] = float(runs.std()) if seeds > 1 else 0.0
    return {**out, "units": units}
