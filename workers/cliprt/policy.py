"""Closed-loop action selection with CLIP-RT (PAPER.md §5.3.2, "Closed-Loop Robot Control").

At each time step CLIP-RT scores the context ``c = f(v_t) + g(ℓ')`` against the K language actions
``z_k = g(u_k)`` and takes the most likely one; the vocabulary (sim/cliprt/actions.py) turns its id
into an end-effector delta. A policy picks from the vocabulary its checkpoint stores
(:meth:`Policy.from_checkpoint`). Only ``f(v_t)`` changes from step to step, so :class:`Policy`
encodes the K action texts once per model and the instruction once per episode (``reset``);
:class:`NaivePolicy` is the paper's description taken literally, encoding all K actions and the
instruction at every step. Both make the same choices; ``ela bench policy`` measures the difference
in steps per second. :class:`RandomPolicy` is the reference baseline of the closed-loop trials: a
seeded uniform draw among the vocabulary's actions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ela.models.cliprt.model import CLIPRT, read_cliprt, rebuild_cliprt
from ela.sim.cliprt.actions import Vocabulary


class Policy:
    """CLIP-RT's closed-loop policy with cached text embeddings.

    ``model``: a CLIPRT. ``vocabulary``: the K language actions it picks from; ``act`` returns the id
    of one of them.
    """

    def __init__(self, model: CLIPRT, vocabulary: Vocabulary):
        if not isinstance(vocabulary, Vocabulary) or not len(vocabulary):
            raise ValueError(
                f"vocabulary: expected a Vocabulary of at least one action, got {vocabulary!r:.80}"
            )
        self.model = model.eval()
        self.vocabulary = vocabulary
        self.texts, self.ids = vocabulary.texts, vocabulary.ids
        self.instruction: str | None = None
        self.last_scores: np.ndarray | None = None  # [K] logits of the last step, in ``ids`` order
        self._actions = self._encode_actions()  # z = g(u_k), once per model
        self._instruction: torch.Tensor | None = None

    @classmethod
    def from_checkpoint(cls, path: str, device: str = "cpu") -> Policy:
        """The policy of the CLIP-RT checkpoint at ``path``: its model on ``device`` and the action
        vocabulary it was trained with (both in the file; errors name it)."""
        ckpt = read_cliprt(path)
        return cls(rebuild_cliprt(ckpt, device), vocabulary_of(ckpt.vocabulary, path))

    @torch.no_grad()
    def _encode_actions(self) -> torch.Tensor:
        return self.model.encode_actions(self.texts, self.ids)

    @torch.no_grad()
    def reset(self, instruction: str) -> None:
        """Start an episode for ``instruction`` (ℓ): encodes the prompted instruction g(ℓ') once."""
        self.instruction = instruction
        self._instruction = self.model.encode_instructions([instruction])

    def _instruction_embedding(self) -> torch.Tensor:
        if self._instruction is None:
            raise RuntimeError("Policy.act before Policy.reset(instruction): no instruction for this episode")
        return self._instruction

    def _action_embeddings(self) -> torch.Tensor:
        return self._actions

    @torch.no_grad()
    def scores(self, image: np.ndarray) -> np.ndarray:
        """``[K]`` logits of each action for one uint8 ``[H, W, 3]`` image (sigmoid = probability)."""
        image = np.asarray(image)
        if image.ndim != 3:
            raise ValueError(f"image: expected one uint8 [H, W, 3] frame, got shape {image.shape}")
        context = self.model.fuse(self.model.encode_image(image[None]), self._instruction_embedding())
        logits = self.model.similarity(context, self._action_embeddings())[0]
        return logits.float().cpu().numpy()

    def act(self, image: np.ndarray) -> int:
        """The id of the action with the highest similarity for this frame."""
        self.last_scores = self.scores(image)
        return self.ids[int(np.argmax(self.last_scores))]


class NaivePolicy(Policy):
    """The same policy without caches: every step encodes the instruction and all K action texts."""

    def _encode_actions(self) -> None:
        return None  # encoded at every step instead

    def reset(self, instruction: str) -> None:
        """Start an episode for ``instruction``; nothing is encoded until a step needs it."""
        self.instruction = instruction

    def _instruction_embedding(self) -> torch.Tensor:
        if self.instruction is None:
            raise RuntimeError("NaivePolicy.act before reset(instruction): no instruction for this episode")
        return self.model.encode_instructions([self.instruction])

    def _action_embeddings(self) -> torch.Tensor:
        return self.model.encode_actions(self.texts, self.ids)


class RandomPolicy:
    """The random-policy reference baseline: at every step an action drawn uniformly from the
    vocabulary's K actions. ``seed_trial(scene_seed)`` (the evaluator calls it before each trial)
    restarts the draws from ``[seed, scene_seed]``, so a trial's actions do not depend on which actor
    runs it or on the trials before it."""

    def __init__(self, vocabulary: Vocabulary, seed: int = 0):
        if not isinstance(vocabulary, Vocabulary) or not len(vocabulary):
            raise ValueError(
                f"vocabulary: expected a Vocabulary of at least one action, got {vocabulary!r:.80}"
            )
        if int(seed) < 0:
            raise ValueError(f"RandomPolicy seed: expected an int >= 0, got {seed!r}")
        self.vocabulary, self.ids, self.seed = vocabulary, vocabulary.ids, int(seed)
        self.instruction: str | None = None
        self.rng = np.random.default_rng(self.seed)

    def seed_trial(self, scene_seed: int) -> None:
        """Restart the draws for the trial of scene seed ``scene_seed`` (an int >= 0)."""
        self.rng = np.random.default_rng([self.seed, int(scene_seed)])

    def reset(self, instruction: str) -> None:
        """Start an episode; the instruction is ignored (the baseline sees nothing)."""
        self.instruction = instruction

    def act(self, image: np.ndarray) -> int:
        """A vocabulary id drawn uniformly; the frame is ignored."""
        if self.instruction is None:
            raise RuntimeError("RandomPolicy.act before reset(instruction): no episode started")
        return self.ids[int(self.rng.integers(len(self.ids)))]


def vocabulary_of(records: Sequence[dict], path: str) -> Vocabulary:
    """The Vocabulary of the action records a policy checkpoint at ``path`` stores."""
    return Vocabulary.from_records(records, source=f"{path} (its action vocabulary)")
