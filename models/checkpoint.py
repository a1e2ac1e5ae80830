"""Self-describing checkpoints for ela's small models: the weights, the config dataclass that built
them and the tokenizer's vocabulary, loaded with ``torch.load(weights_only=True)``."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import torch

from ela.models.text import WordTokenizer

REQUIRED = ("config", "vocab", "state_dict")


class VocabCheckpoint:
    """Mixin for an ``nn.Module`` built as ``cls(config_cls(**fields))`` that keeps ``self.cfg``."""

    config_cls: type

    def checkpoint(self, tokenizer: WordTokenizer, **extra: Any) -> dict:
        """Weights, the config that built them and the vocabulary, plus any ``extra`` entries."""
        return {
            "config": asdict(self.cfg),
            "vocab": tokenizer.vocab,
            "state_dict": self.state_dict(),
            **extra,
        }

    @classmethod
    def from_checkpoint(cls, path) -> tuple[Any, WordTokenizer, dict]:
        """→ (the model in eval mode, its tokenizer, the whole checkpoint dict)."""
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        missing = [k for k in REQUIRED if k not in ckpt] if isinstance(ckpt, dict) else list(REQUIRED)
        if missing:
            raise ValueError(
                f"{path}: not a {cls.__name__} checkpoint (missing {', '.join(map(repr, missing))})"
            )
        model = cls(cls.config_cls(**ckpt["config"]))
        model.load_state_dict(ckpt["state_dict"])
        return model.eval(), WordTokenizer(ckpt["vocab"]), ckpt
