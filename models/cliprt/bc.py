"""The BC baseline of the CLIP-RT ablation (PAPER.md §5.5): the same encoders, a classifier head.

BC keeps CLIP-RT's context c = f(v) + g(ℓ') (eq. 5.3) and replaces the matching against language
actions with a linear head over the K vocabulary ids (the discretized 7-D actions), trained with
cross-entropy. So the only difference to CLIP-RT is whether the action is predicted as a class or
chosen by its language embedding. Checkpoints hold the weights and the configs and load with
``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ela.models.clip.model import model_config_of
from ela.models.cliprt.model import CLIPRT, CLIPRTConfig, config_from_dict

BC_FORMAT = "ela-cliprt-bc/1"


@dataclass
class BCTrainConfig:
    """The plain training loop of BC; laptop defaults."""

    epochs: int = 5  # passes over the training samples
    batch_size: int = 32  # samples per optimizer step
    lr: float = 1e-4  # AdamW learning rate
    weight_decay: float = 0.1  # AdamW weight decay
    threads: int = 1  # torch CPU threads
    device: str = "cpu"  # torch device to train on ("cuda": give the driver's Ray task gpus=1)
    gpus: float = 0.0  # GPUs the training task reserves (read by the driver)
    seed: int = 0  # head init and shuffling


@dataclass
class BCConfig:
    """BC = CLIP-RT's encoders (``encoder``) + a linear head over ``num_actions`` ids."""

    encoder: CLIPRTConfig = field(default_factory=CLIPRTConfig)  # image and instruction encoders
    num_actions: int = 50  # K, the vocabulary ids the head predicts (Fig. 5.3)


class BCModel(nn.Module):
    """Context encoder of CLIP-RT plus a linear classifier over the action ids."""

    def __init__(self, cfg: BCConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = CLIPRT(cfg.encoder)
        dim = int(model_config_of(cfg.encoder.clip)["embed_dim"])
        self.head = nn.Linear(dim, cfg.num_actions).to(self.encoder.device)
        self.eval()

    @property
    def device(self) -> torch.device:
        return self.encoder.device

    def logits(self, images: np.ndarray | torch.Tensor, instructions: list[str]) -> torch.Tensor:
        """``[N, K]`` class logits for N uint8 images and their N instructions."""
        return self.head(self.encoder.encode_context(images, instructions))

    def loss(self, batch: dict[str, Any]) -> torch.Tensor:
        """Cross-entropy of the true ``action_ids`` under :meth:`logits` (batch as CLIPRT.loss takes)."""
        ids = torch.as_tensor(np.asarray(batch["action_ids"], dtype=np.int64), device=self.device)
        return F.cross_entropy(self.logits(batch["images"], batch["instructions"]), ids)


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
        """The most likely action id for one uint8 [H, W, 3] frame."""
        if self._instruction is None:
            raise RuntimeError("BCPolicy.act before reset(instruction)")
        context = self.model.encoder.encode_image(np.asarray(image)[None]) + self._instruction
        return int(self.model.head(context)[0].argmax())


def train_bc(
    samples: list[dict], model_cfg: BCConfig, cfg: BCTrainConfig, load: Any
) -> tuple[BCModel, list[dict]]:
    """Train BC on samples ({image, instruction, action_id}); ``load`` resolves a sample's image.

    Returns (the model, one {"epoch", "loss", "train_accuracy"} per epoch)."""
    if len(samples) < cfg.batch_size:
        raise ValueError(f"BC: {len(samples)} samples, fewer than BCTrainConfig.batch_size={cfg.batch_size}")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(max(1, cfg.threads))
    enc = model_cfg.encoder
    model = BCModel(replace(model_cfg, encoder=replace(enc, clip=replace(enc.clip, device=cfg.device))))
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
            ids = torch.as_tensor(batch["action_ids"], device=model.device)
            loss = F.cross_entropy(logits, ids)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            correct += int((logits.argmax(1) == ids).sum())
        seen = len(order) - len(order) % cfg.batch_size
        history.append({"epoch": epoch + 1, "loss": float(np.mean(losses)), "train_accuracy": correct / seen})
    model.eval()
    return model, history


def save_bc(model: BCModel, path: str | Path, meta: dict | None = None) -> Path:
    """Write weights + config to ``path`` (temporary name, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    enc = model.cfg.encoder
    enc = replace(enc, clip=replace(enc.clip, pretrained="", device="cpu"))
    payload = {
        "format": BC_FORMAT,
        "encoder_config": asdict(enc),
        "num_actions": model.cfg.num_actions,
        "meta": meta or {},
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def load_bc(path: str | Path, device: str = "cpu") -> BCModel:
    """Rebuild a BCModel from its checkpoint alone; a wrong file raises naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"BC checkpoint {str(path)!r} does not exist")
    payload = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != BC_FORMAT:
        raise ValueError(f"BC checkpoint {str(path)!r}: expected format {BC_FORMAT!r}")
    enc = config_from_dict(payload["encoder_config"])
    enc = replace(enc, clip=replace(enc.clip, pretrained="", device=device))
    model = BCModel(BCConfig(encoder=enc, num_actions=int(payload["num_actions"])))
    model.load_state_dict(payload["state_dict"], strict=True)
    return model.eval()


def train_and_save_bc(
    samples: list[dict], model_cfg: BCConfig, cfg: BCTrainConfig, out_path: str, load: Any
) -> list[dict]:
    """`train_bc`, then save to ``out_path``; returns the per-epoch history (one Ray task's work)."""
    model, history = train_bc(samples, model_cfg, cfg, load)
    save_bc(model, out_path, meta={"epochs": cfg.epochs})
    return history
