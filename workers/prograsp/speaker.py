"""The robot's speaker: which of Q-gen's sampled questions about a region it asks.

Algorithm 1 (line 4) samples one question q̃_t ~ P_Q(· | I, D, r) about the asked region r. The
embedded Q-gen names a category the tiny CLIP does not see in about half of its questions ("the
silver phone" for a grey remote), and the simulated user answers those with "which one do you
mean? I don't see it", a round that tells A-int nothing (docs/prograsp.md). With
``EvalConfig.questions`` = K > 1 the robot samples K questions and asks the one it expects the user
to understand as meaning r, scoring each sample q by

    log P_L(r | I, q) + w · Σ_c log P_CLIP(c | crop r)

- P_L(r | I, q): the listener, A-int's refer(r, q) as a softmax over the image's proposals (how
  surely the question picks r out among them); absent (0) with the paper's generative A-int.
- P_CLIP(c | crop r): for each category c the question names, the backbone's zero-shot belief that
  crop r shows a c (a softmax over every category's prompt at the CLIP's logit scale): a question
  that names a category the robot is unsure of costs what that doubt is worth, so colour,
  position and relation win where the category is uncertain. w is ``EvalConfig.truth_weight``.

K = 1 is the paper's single sample. This is a departure from §4.3 (a pragmatic speaker in the
spirit of the paper's pragmatic listener), reported in docs/prograsp.md with its measurement.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from ela.models.prograsp.interpret import AnswerScorer
from ela.workers.prograsp.interpret import AnswerReader, CategoryBelief


class Speaker:
    """Scores candidate questions about one proposal of an image (module docstring).

    ``embed(texts)`` fills the modules' shared cache of CLIP text embeddings (the reader reads it);
    ``belief`` is the CLIP's zero-shot category belief; ``aint`` and ``reader`` are the discriminative
    A-int and its input reader, or None.
    """

    def __init__(self, embed: Callable[[list[str]], list[np.ndarray]], belief: CategoryBelief,
                 truth_weight: float, aint: AnswerScorer | None = None,
                 reader: AnswerReader | None = None):  # fmt: skip
        self.embed, self.belief, self.truth_weight = embed, belief, float(truth_weight)
        self.aint, self.reader = aint, reader

    def category_log_probs(self, feat: dict) -> np.ndarray:
        """``[N, C]`` log P_CLIP(category | crop) of every proposal of the image, zero-shot."""
        return self.belief.log_probs(feat["crops"].numpy())

    def truth(self, category_logp: np.ndarray, k: int, question: str) -> float:
        """Σ log P_CLIP(c | crop k) over the categories ``question`` names (0 when it names none)."""
        return float(category_logp[k, self.belief.named(question)].sum())

    @torch.no_grad()
    def listener(self, feat: dict, k: int, questions: Sequence[str]) -> np.ndarray:
        """``[K]`` log P_L(k | I, q) of each question over the image's proposals (0 without A-int)."""
        if self.aint is None or self.reader is None:
            return np.zeros(len(questions))
        self.embed(list(questions))  # the reader reads the embeddings from the shared cache
        (crops, geometry, colour, rank), mask = self.reader.proposals([feat])
        regions = self.aint.encode_regions(crops, geometry, colour, rank).expand(len(questions), -1, -1)
        text, ids, match = self.reader.utterances([feat] * len(questions), list(questions), mask.shape[1])
        logits = self.aint.refer(regions, text, ids, match)
        return torch.log_softmax(logits, dim=-1)[:, k].numpy()

    def scores(self, feat: dict, k: int, questions: Sequence[str], category_logp: np.ndarray) -> np.ndarray:
        """``[K]`` the speaker's score of each question about proposal ``k`` (module docstring)."""
        truth = np.array([self.truth(category_logp, k, q) for q in questions])
        return self.listener(feat, k, questions) + self.truth_weight * truth
