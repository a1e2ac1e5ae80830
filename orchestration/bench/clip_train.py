"""``ela bench clip-train``: seconds per CLIP pretraining step of each candidate architecture.

The baseline is ``ela-tiny`` measured in the same run. Each architecture trains ``--steps`` steps of
``ClipTrainer`` (after two warm-up steps) on random images at its own input size and random captions,
at the default batch size and thread count; the last column is how many epochs over the default pair
set fit in ``--minutes``, which is how the candidates are compared at equal pretraining time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from ela.models.clip.model import ClipConfig, create_clip, image_size_of
from ela.models.clip.train import ClipTrainer, TrainConfig

CANDIDATES = "ela-tiny:128,ela-tiny-p8:96,ela-conv:128"  # name:input side (px)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--archs", default=CANDIDATES, help="comma-separated name:side (first = baseline)")
    parser.add_argument("--steps", type=int, default=10, help="timed steps per architecture")
    parser.add_argument("--batch-size", type=int, default=TrainConfig.batch_size, help="pairs per step")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--pairs", type=int, default=5047, help="pairs per epoch (the default set's)")
    parser.add_argument("--minutes", type=float, default=12.0, help="the pretraining budget to fit")


def seconds_per_step(name: str, side: int, steps: int, batch: int, seed: int = 0) -> float:
    """Mean wall seconds of one optimizer step of ``name`` at ``side`` px (two warm-up steps first)."""
    torch.manual_seed(seed)
    model, _, tokenizer = create_clip(ClipConfig(name=name, image_size=side))
    trainer = ClipTrainer(model, TrainConfig(batch_size=batch), total_steps=steps + 2)
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 256, (batch, image_size_of(model), image_size_of(model), 3), dtype=np.uint8)
    tokens = tokenizer([f"a photo of {i} red mugs left of a blue box" for i in range(batch)])
    ids = np.arange(batch)
    for _ in range(2):
        trainer.train_step(images, tokens, ids)
    t0 = time.perf_counter()
    for _ in range(steps):
        trainer.train_step(images, tokens, ids)
    return (time.perf_counter() - t0) / steps


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(args.threads)
    rows = []
    for item in args.archs.split(","):
        name, _, side = item.partition(":")
        rows.append(
            (name, int(side or 0), seconds_per_step(name, int(side or 0), args.steps, args.batch_size))
        )
    base = rows[0][2]
    steps_per_epoch = max(1, args.pairs // args.batch_size)
    print(f"{'architecture':<14} {'side':>5} {'s/step':>8} {'vs ' + rows[0][0]:>14} {'epochs in budget':>17}")
    for name, side, sec in rows:
        epochs = args.minutes * 60.0 / (sec * steps_per_epoch)
        print(f"{name:<14} {side:>5} {sec:>8.3f} {sec / base:>13.2f}x {epochs:>17.1f}")
    budget = f"{args.pairs} pairs an epoch, {args.minutes:g} min"
    print(f"(batch {args.batch_size}, {args.threads} threads, {budget})")
    return 0
