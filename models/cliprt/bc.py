"""The BC baseline of the CLIP-RT ablation (PAPER.md §5.5): the same encoders, a classifier head.

BC keeps CLIP-RT's context c = f(v) + g(ℓ') (eq. 5.3) and replaces the matching against language
actions with a linear head over the K actions of a vocabulary (the discretized 7-D actions, handed
over as ``{"id", "text", "delta"}`` data), trained with cross-entropy. So the only difference to
CLIP-RT is whether the action is predicted as a class or chosen by its language embedding.
Checkpoints (``models/checkpoint.py``, kind "cliprt-bc") hold the weights, the configs and the
actions in head order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ela.models.checkpoint import load_checkpoint
from ela.models.checkpoint import save_checkpoint as write_checkpoint
from ela.models.clip.model import model_config_of, weights_follow
from ela.models.cliprt.model import CLIPRT, CLIPRTConfig, check_actions, config_from_dict
from ela.platform.checks import above, at_least
from ela.platform.progress import report_epoch

KIND = "cliprt-bc"  # the checkpoint kind of a BC policy


@dataclass
class BCTrainConfig:
    """The plain training loop of BC; laptop defaults."""

    epochs: int = at_least(1, default=5)  # passes over the training samples
    batch_size: int = at_least(1, default=32)  # samples per optimizer step
    lr: float = above(0, default=1e-4)  # AdamW learning rate
    weight_decay: float = at_least(0, default=0.1)  # AdamW weight decay
    threads: int = at_least(1, default=1)  # torch CPU threads
    device: str = "cpu"  # torch device to train on ("cuda": give the driver's Ray task gpus=1)
    gpus: float = at_least(0, default=0.0)  # GPUs the training task reserves (read by the driver)
    seed: int = at_least(0, default=0)  # head init and shuffling


@dataclass
class BCConfig:
    """BC = CLIP-RT's encoders (``encoder``) + a linear head over the K actions of a vocabulary."""

    encoder: CLIPRTConfig = field(default_factory=CLIPRTConfig)  # image and instruction encoders


class BCModel(nn.Module):
    """Context encoder of CLIP-RT plus a linear classifier over ``actions`` (``{"id", "text",
    "delta"}`` each, see ``check_actions``): head row k scores ``actions[k]``."""

    def __init__(self, cfg: BCConfig, actions: Sequence[dict]):
        super().__init__()
        self.cfg = cfg
        self.actions = check_actions(actions, "BCModel actions")
        self.ids = [int(a["id"]) for a in self.actions]  # head row -> vocabulary id
        self._row = {aid: k for k, aid in enumerate(self.ids)}
        self.encoder = CLIPRT(cfg.encoder)
        dim = int(model_config_of(cfg.encoder.clip)["embed_dim"])
        self.head = nn.Linear(dim, len(self.ids)).to(self.encoder.device)
        self.eval()

    def rows(self, action_ids: Sequence[int]) -> torch.Tensor:
        """The head rows of vocabulary ids (a long tensor on the model's device); ValueError for an
        id the head does not have."""
        unknown = sorted({int(i) for i in action_ids} - set(self._row))
        if unknown:
            raise ValueError(f"action ids {unknown} are not in the BC head's vocabulary (ids {self.ids})")
        return torch.as_tensor([self._row[int(i)] for i in action_ids], dtype=torch.long, device=self.device)

    @property
    def device(self) -> torch.device:
        return self.encoder.device

    def logits(self, images: np.ndarray | torch.Tensor, instructions: list[str]) -> torch.Tensor:
        """``[N, K]`` class logits for N uint8 images and their N instructions."""
        return self.head(self.encoder.encode_context(images, instructions))

    def loss(self, batch: dict[str, Any]) -> torch.Tensor:
        """Cross-entropy of the true ``action_ids`` under :meth:`logits` (batch as CLIPRT.loss takes)."""
        rows = self.rows(batch["action_ids"])
        return F.cross_entropy(self.logits(batch["images"], batch["instructions"]), rows)


class BCPolicy:
    """The closed-loop policy of BC: ``reset(instruction)``, ``act(image) -> action id``."""

    def __init__(self, model: BCModel):
        self.model = model.eval()
        self._instruction: torch.Tensor | None = None

    @torch.no_grad()
    def reset(self, instruction: str) -> None:
        """Start an episode: encodes the prompted instruction once."""
        self._instruction = self.model.encoder.encode_instructions([instruction])

    @torch.no_grad()
    def act(self, image: np.ndarray) -> int:
        """The vocabulary id of the most likely action for one uint8 [H, W, 3] frame."""
        if self._instruction is None:
            raise RuntimeError("BCPolicy.act before reset(instruction)")
        context = self.model.encoder.fuse(
            self.model.encoder.encode_image(np.asarray(image)[None]), self._instruction
        )
        return self.model.ids[int(self.model.head(context)[0].argmax())]


def train_bc(
    samples: list[dict], model_cfg: BCConfig, cfg: BCTrainConfig, load: Any, *, actions: Sequence[dict]
) -> tuple[BCModel, list[dict]]:
    """Train BC on samples ({image, instruction, action_id}); ``load`` resolves a sample's image;
    ``actions``: the vocabulary the head classifies over (every sample's id must be one of them).

    Returns (the model, one {"epoch", "loss", "train_accuracy"} per epoch)."""
    if len(samples) < cfg.batch_size:
        raise ValueError(f"BC: {len(samples)} samples, fewer than BCTrainConfig.batch_size={cfg.batch_size}")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(max(1, cfg.threads))
    enc = model_cfg.encoder
    model = BCModel(
        replace(model_cfg, encoder=replace(enc, clip=replace(enc.clip, device=cfg.device))), actions
    )
    model.rows([s["action_id"] for s in samples])  # every label is a head row, before the first step
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    history = []
    for epoch in range(cfg.epochs):
        model.train()
        order = np.random.default_rng(cfg.seed + epoch).permutation(len(samples))
        losses, correct = [], 0
        for start in range(0, len(order) - cfg.batch_size + 1, cfg.batch_size):
            chunk = [samples[i] for i in order[start : start + cfg.batch_size]]
            batch = {
                "images": np.stack([load(s["image"]) for s in chunk]),
                "instructions": [s["instruction"] for s in chunk],
                "action_ids": [int(s["action_id"]) for s in chunk],
            }
            logits = model.logits(batch["images"], batch["instructions"])
            ids = model.rows(batch["action_ids"])
            loss = F.cross_entropy(logits, ids)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            correct += int((logits.argmax(1) == ids).sum())
        seen = len(order) - len(order) % cfg.batch_size
        history.append({"epoch": epoch + 1, "loss": float(np.mean(losses)), "train_accuracy": correct / seen})
        report_epoch(history[-1], cfg.epochs)  # the job log and the bus, where the task set a sink
    model.eval()
    return model, history


def save_bc(model: BCModel, path: str | Path, meta: dict | None = None) -> Path:
    """Write a BC policy checkpoint to ``path`` atomically: weights, configs and the head's actions."""
    enc = model.cfg.encoder
    cfg = replace(model.cfg, encoder=replace(enc, clip=replace(enc.clip, pretrained="", device="cpu")))
    configs = {"bc": cfg, "open_clip": model_config_of(cfg.encoder.clip)}
    return write_checkpoint(path, KIND, model.state_dict(), configs, model.actions, meta)


def load_bc(path: str | Path, device: str = "cpu") -> BCModel:
    """Rebuild a BCModel from its checkpoint alone; a wrong file raises naming it."""
    ckpt = load_checkpoint(path, KIND)
    enc = config_from_dict(ckpt.config("bc")["encoder"])
    enc = replace(enc, clip=replace(enc.clip, pretrained="", device=device))
    actions = check_actions(ckpt.vocabulary or [], f"BC checkpoint {str(path)!r}: its action vocabulary")
    with weights_follow():
        model = BCModel(BCConfig(encoder=enc), actions)
    return ckpt.load_into(model).eval()


def train_and_save_bc(
    samples: list[dict],
    model_cfg: BCConfig,
    cfg: BCTrainConfig,
    out_path: str,
    load: Any,
    *,
    actions: Sequence[dict],
) -> list[dict]:
    """`train_bc`, then save to ``out_path``; returns the per-epoch history (one Ray task's work)."""
    model, history = train_bc(samples, model_cfg, cfg, load, actions=actions)
    save_bc(model, out_path, meta={"epochs": cfg.epochs})
    return history
