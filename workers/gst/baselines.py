"""GST's reference baselines (DESIGN.md principle 8): rankings of VisDial's answer options that a
learned model has to beat before its numbers mean anything.

- ``AnswerPrior``, the text-only answer prior: it ranks a round's options by how often each answer
  followed questions of the same template in the gold training dialogs, seeing neither the image nor
  the history. A question's template is its leading words: the prior interpolates (Witten-Bell) from
  the longest leading-word prefix seen in training ("what color is the mug") down through shorter
  ones ("what color is") to the answer's overall frequency, so a new object name still finds the
  question's type. It works on real VisDial as it is on SimDial.
- ``RandomRanking``: seeded random scores, the chance level of every metric.

Both score options like ``VisDialEvaluator`` and go through the same ``visdial_protocol``, so their
per-round ``units`` pair with a model's on the same (image_id, round).
"""

from __future__ import annotations

import math
import re
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ela.workers.gst.roles import visdial_protocol

_WORD = re.compile(r"[a-z0-9']+")


def words(text: str) -> tuple[str, ...]:
    """``text`` lowercased as a tuple of words, punctuation dropped ("What colour?" → ("what", "colour"))."""
    return tuple(_WORD.findall(text.lower()))


def _rounds(dialogs: Sequence[dict]) -> tuple[list[tuple[dict, int]], np.ndarray, list[tuple[int, int]]]:
    """Every round of ``dialogs`` as (dialog, index), its ground-truth option, and (image_id, index)."""
    items = [(d, t) for d in dialogs for t in range(len(d["rounds"]))]
    gt = np.array([d["rounds"][t]["gt_index"] for d, t in items], dtype=np.int64)
    return items, gt, [(d["image_id"], t) for d, t in items]


class AnswerPrior:
    """P(answer | the question's leading words), counted on gold training dialogs (module docstring)."""

    def __init__(self, train_dialogs: Sequence[dict]):
        """``train_dialogs``: gold dialogs whose rounds have ``question`` and ``answer``."""
        self.after: dict[tuple[str, ...], Counter] = defaultdict(Counter)  # prefix → answer counts
        answers: Counter = Counter()
        for d in train_dialogs:
            for r in d["rounds"]:
                q, a = words(r["question"]), words(r["answer"])
                answers[a] += 1
                for k in range(1, len(q) + 1):
                    self.after[q[:k]][a] += 1
        if not answers:
            raise ValueError("AnswerPrior: the training dialogs have no rounds to count answers in")
        self.answers, self.total = answers, sum(answers.values())
        self.unseen = len(answers) + 1  # add-one over the answers seen, plus one for all unseen ones

    def probability(self, question: str, answer: str) -> float:
        """P(answer | question) in 0..1, interpolated from the overall answer frequency up through
        every leading-word prefix of the question seen in training."""
        a = words(answer)
        p = (self.answers[a] + 1) / (self.total + self.unseen)
        q = words(question)
        for k in range(1, len(q) + 1):
            counts = self.after.get(q[:k])
            if counts is None:  # a longer prefix is unseen too
                break
            n, types = sum(counts.values()), len(counts)
            p = (counts[a] + types * p) / (n + types)
        return p

    def option_scores(self, dialogs: Sequence[dict]) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
        """→ scores ``[N, 100]`` (log prior of each option), gt_index ``[N]``, (image_id, round index)."""
        items, gt, where = _rounds(dialogs)
        rows = [(d["rounds"][t]["question"], d["rounds"][t]["options"]) for d, t in items]
        scores = np.array([[math.log(self.probability(q, o)) for o in options] for q, options in rows])
        return scores, gt, where

    def evaluate(self, dialogs: Sequence[dict], dense: Mapping[int, Any] | None = None) -> dict:
        """The VisDial protocol on the prior's ranking: metrics and per-round ``units`` (roles.py)."""
        return visdial_protocol(*self.option_scores(dialogs), dense)


class RandomRanking:
    """Options in a seeded random order: the chance level of R@k, MRR, mean rank and NDCG."""

    def __init__(self, seed: int = 0):
        self.seed = seed

    def option_scores(self, dialogs: Sequence[dict]) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
        items, gt, where = _rounds(dialogs)
        width = max(len(d["rounds"][t]["options"]) for d, t in items)
        return np.random.default_rng(self.seed).random((len(items), width)), gt, where

    def evaluate(self, dialogs: Sequence[dict], dense: Mapping[int, Any] | None = None) -> dict:
        """The VisDial protocol on the random ranking: metrics and per-round ``units`` (roles.py)."""
        return visdial_protocol(*self.option_scores(dialogs), dense)
