"""The robot's speaker: which of Q-gen's sampled questions about a region it asks.

Algorithm 1 (line 4) samples one question q̃_t ~ P_Q(· | I, D, r) about the asked region r. The
embedded Q-gen names a category the tiny CLIP does not see in about half of its questions ("the
silver phone" for a grey remote), and the simulated user answers those with "which one do you
mean? I don't see it", a round that tells A-int nothing (docs/prograsp.md). With
``EvalConfig.question_samples`` = K > 1 the robot samples K questions and asks the one it expects
the user to understand as meaning r, scoring each sample q by

    log P_L(r | I, q) + w · Σ_c log P_CLIP(c | crop r)

- P_L(r | I, q): the listener, the discriminative A-int's refer(r, q) as a softmax over the image's
  proposals (how surely the question picks r out among them). The paper's generative A-int has none,
  and without a listener the robot asks Q-gen's single sample (the belief alone would only ever
  prefer a question that names nothing).
- P_CLIP(c | crop r): for each category c the question names, the backbone's zero-shot belief that
  crop r shows a c (a softmax over every category's prompt at the CLIP's logit scale): a question
  that names a category the robot is unsure of costs what that doubt is worth, so colour,
  position and relation win where the category is uncertain. w is ``EvalConfig.belief_weight``.

An empty sample is asked only when every sample is empty. K = 1 is the paper's single sample.
This is a departure from §4.3 (a pragmatic speaker in the spirit of the paper's pragmatic listener),
reported in docs/prograsp.md with its measurement.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from ela.models.prograsp.interpret import AnswerScorer
from ela.models.prograsp.modules import masked_log_softmax
from ela.workers.prograsp.interpret import AnswerReader, CategoryBelief


class Speaker:
    """Scores candidate questions about one proposal of an image (module docstring): ``aint`` and
    ``reader`` the discriminative A-int and its input reader, ``belief`` the CLIP's zero-shot category
    belief and ``belief_weight`` its weight; ``embed(texts)`` fills the modules' shared cache of CLIP
    text embeddings, which the reader reads."""

    def __init__(self, aint: AnswerScorer, reader: AnswerReader, belief: CategoryBelief, belief_weight: float,
                 embed: Callable[[list[str]], list[np.ndarray]]):  # fmt: skip
        self.aint, self.reader, self.belief = aint, reader, belief
        self.belief_weight, self.embed = float(belief_weight), embed

    @torch.no_grad()
    def listener(self, feat: dict, k: int, questions: Sequence[str]) -> np.ndarray:
        """``[K]`` log P_L(k | I, q) of each question over the image's proposals."""
        self.embed(list(questions))
        (crops, geometry, colour, rank), mask = self.reader.proposals([feat])
        regions = self.aint.encode_regions(crops, geometry, colour, rank).expand(len(questions), -1, -1)
        text, ids, match = self.reader.utterances([feat] * len(questions), list(questions), mask.shape[1])
        logits = self.aint.refer(regions, text, ids, match)
        return masked_log_softmax(logits, mask.expand(len(questions), -1))[:, k].numpy()

    def scores(self, feat: dict, k: int, questions: Sequence[str], category_logp: np.ndarray) -> np.ndarray:
        """``[K]`` the speaker's score of each question about proposal ``k`` (module docstring), with the
        image's ``category_logp`` [N, C] (:meth:`CategoryBelief.log_probs`)."""
        belief = np.array([self.belief.score(category_logp, q)[k] for q in questions], dtype=np.float64)
        return self.listener(feat, k, questions) + self.belief_weight * belief
