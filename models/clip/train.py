"""A plain contrastive training loop for a CLIP model on in-memory image-caption pairs."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ela.models.clip.contrastive import clip_contrastive_loss
from ela.models.clip.model import image_mean_std, image_size_of, images_to_tensor
from ela.models.clip.vocabulary import train_caption_vocabulary
from ela.platform.checks import above, at_least


@dataclass
class TrainConfig:
    # passes over the training pairs: 6 over the default 4,800 scenes (19,271 pairs) are about the
    # 1,700 steps that chose the architecture (docs/clip.md)
    epochs: int = at_least(1, default=6)
    batch_size: int = at_least(2, default=64)  # pairs per step (the M of eq. 5.2)
    lr: float = above(0, default=1e-3)  # peak AdamW learning rate
    weight_decay: float = at_least(
        0, default=0.1
    )  # AdamW weight decay on matrices (not on norms, biases, embeddings)
    warmup_steps: int = at_least(
        0, default=100
    )  # linear warmup, then cosine decay to 0 over the remaining steps
    max_logit_scale: float = above(0, default=100.0)  # clamp on exp(logit_scale), as in CLIP
    shift_pixels: int = at_least(
        0, default=4
    )  # random translation augmentation, pixels at the input size (0 = off)
    seed: int = 0  # shuffling and augmentation
    threads: int = at_least(
        0, default=0
    )  # torch intra-op threads (0 = the CPUs the learner was given, else torch's default)
    device: str = ""  # torch device to train on ("cuda" for a GPU; "" = the ClipConfig's device)


def _param_groups(model: torch.nn.Module, weight_decay: float) -> list[dict]:
    decay, no_decay = [], []
    for name, param in model.named_parameters():
        if not param.requires_grad:
            continue
        no_wd = (
            param.ndim < 2 or "embedding" in name or "logit_scale" in name or name.endswith("class_embedding")
        )
        (no_decay if no_wd else decay).append(param)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]


def _shift(x: torch.Tensor, pixels: int, gen: torch.Generator) -> torch.Tensor:
    """Translate each image by up to ``pixels`` in x and y (edge-replicated); keeps left/right intact."""
    if pixels <= 0:
        return x
    padded = torch.nn.functional.pad(x, (pixels,) * 4, mode="replicate")
    size = x.shape[-1]
    offsets = torch.randint(0, 2 * pixels + 1, (x.shape[0], 2), generator=gen)
    return torch.stack(
        [padded[i, :, dy : dy + size, dx : dx + size] for i, (dy, dx) in enumerate(offsets.tolist())]
    )


class ClipTrainer:
    """Holds a model, its optimizer and schedule; ``fit_epoch`` runs one pass over given pairs.

    ``vocabulary`` (optional): the tokens of every caption it will train on; the token embedding
    then trains only their rows (``vocabulary.py``: the same weights, fewer updates). A token outside
    it reads its row as initialised and does not train, so pass the tokens of every training caption.
    """

    def __init__(
        self,
        model: torch.nn.Module,
        cfg: TrainConfig,
        total_steps: int,
        vocabulary: torch.Tensor | None = None,
    ):
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        # AdamW's second moments of rarely seen token embeddings decay into denormal floats, which the
        # CPU handles far slower; flushing them to zero costs nothing in accuracy (0.54 -> 0.44 s a step)
        torch.set_flush_denormal(True)
        torch.manual_seed(cfg.seed)
        self.model, self.cfg, self.total_steps = model, cfg, max(1, total_steps)
        self.trained_rows = 0 if vocabulary is None else train_caption_vocabulary(model, vocabulary)
        self.optimizer = torch.optim.AdamW(
            _param_groups(model, cfg.weight_decay), lr=cfg.lr, betas=(0.9, 0.98)
        )
        self.step = 0
        self.mean, self.std = image_mean_std(model)
        self.size = image_size_of(model)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.device = next(model.parameters()).device

    def lr_at(self, step: int) -> float:
        """Learning rate at optimizer step ``step`` (warmup then cosine)."""
        if step < self.cfg.warmup_steps:
            return self.cfg.lr * (step + 1) / self.cfg.warmup_steps
        progress = (step - self.cfg.warmup_steps) / max(1, self.total_steps - self.cfg.warmup_steps)
        return 0.5 * self.cfg.lr * (1.0 + math.cos(math.pi * min(1.0, progress)))

    def train_step(self, images: np.ndarray, tokens: torch.Tensor, text_ids: np.ndarray) -> float:
        """One optimizer step on uint8 ``[M, H, W, 3]`` images, ``[M, L]`` tokens; returns the loss.

        ``text_ids`` (``[M]`` int) names each caption; equal ids mark identical captions.
        """
        self.model.train()
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr_at(self.step)
        x = images_to_tensor(images, self.size, self.mean, self.std)
        x = _shift(x, self.cfg.shift_pixels, self.gen).to(self.device)
        ids = torch.from_numpy(text_ids)
        same = (ids[:, None] == ids[None, :]).to(self.device)
        image_features = self.model.encode_image(x)
        text_features = self.model.encode_text(tokens.to(self.device))
        loss = clip_contrastive_loss(image_features, text_features, self.model.logit_scale.exp(), same)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        with torch.no_grad():
            self.model.logit_scale.clamp_(0, math.log(self.cfg.max_logit_scale))
        self.step += 1
        return float(loss.item())

    def fit_epoch(self, images: np.ndarray, tokens: torch.Tensor, text_ids: np.ndarray, epoch: int) -> dict:
        """Shuffle the pairs with ``seed + epoch`` and take full batches; returns mean loss and lr."""
        rng = np.random.default_rng(self.cfg.seed + epoch)
        order = rng.permutation(len(images))
        batch = min(self.cfg.batch_size, len(images))
        losses = []
        for start in range(0, len(order) - batch + 1, batch):
            idx = np.sort(order[start : start + batch])
            losses.append(self.train_step(images[idx], tokens[idx], text_ids[idx]))
        return {
            "loss": float(np.mean(losses)),
            "lr": self.lr_at(self.step),
            "logit_scale": float(self.model.logit_scale.exp().item()),
            "step": self.step,
        }


def steps_per_epoch(n_pairs: int, batch_size: int) -> int:
    """Optimizer steps in one epoch over ``n_pairs`` (full batches only)."""
    return max(1, n_pairs // min(batch_size, max(1, n_pairs)))
