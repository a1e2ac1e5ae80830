"""Closed-loop action selection with CLIP-RT (PAPER.md §5.3.2, "Closed-Loop Robot Control").

At each time step CLIP-RT scores the context ``c = f(v_t) + g(ℓ')`` against the K language actions
``z_k = g(u_k)`` and takes the most likely one; a lookup table (sim/cliprt/actions.py) turns its id into an
end-effector delta. Only ``f(v_t)`` changes from step to step, so :class:`Policy` encodes the K
action texts once per model and the instruction once per episode (``reset``); :class:`NaivePolicy`
is the paper's description taken literally, encoding all K actions and the instruction at every
step. Both make the same choices; ``ela bench policy`` measures the difference in steps per second.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ela.models.cliprt.model import CLIPRT, load_cliprt


class Policy:
    """CLIP-RT's closed-loop policy with cached text embeddings.

    ``model``: a CLIPRT. ``vocabulary_texts``: the K action texts (``Vocabulary.texts``).
    ``ids``: the low-level action id of each text (default ``0..K-1``); ``act`` returns one of them.
    """

    def __init__(self, model: CLIPRT, vocabulary_texts: Sequence[str], ids: Sequence[int] | None = None):
        if not vocabulary_texts:
            raise ValueError("vocabulary_texts: expected at least one action text, got none")
        self.model = model.eval()
        self.texts = list(vocabulary_texts)
        self.ids = list(range(len(self.texts))) if ids is None else [int(i) for i in ids]
        if len(self.ids) != len(self.texts):
            raise ValueError(
                f"ids: expected {len(self.texts)} action ids (one per text), got {len(self.ids)}"
            )
        self.instruction: str | None = None
        self.last_scores: np.ndarray | None = None  # [K] logits of the last step, in ``ids`` order
        self._actions = self._encode_actions()  # z = g(u_k), once per model
        self._instruction: torch.Tensor | None = None

    @classmethod
    def from_checkpoint(
        cls, path: str, vocabulary_texts: Sequence[str], ids: Sequence[int] | None = None, device: str = "cpu"
    ) -> Policy:
        """A policy over the CLIP-RT checkpoint at ``path`` (see ``models/cliprt_model.load_cliprt``)."""
        return cls(load_cliprt(path, device=device), vocabulary_texts, ids)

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
        context = self.model.encode_image(image[None]) + self._instruction_embedding()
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
