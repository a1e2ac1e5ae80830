"""``ela bench clip-train``: seconds per CLIP pretraining step of each candidate architecture.

The baseline is ``ela-tiny`` measured in the same run. Each architecture trains ``--steps`` steps of
``ClipTrainer`` (after two warm-up steps) on random images at its own input size and random captions,
at the default batch size and thread count; the last column is how many epochs over the default pair
set fit in ``--minutes``, which is how the candidates are compared at equal pretraining time. Every
row trains its token embedding over the captions' vocabulary, as pretraining does; a second table
times ``ela-tiny`` with the dense 49,408-row table against it and checks both end on the same weights.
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
    parser.add_argument("--pairs", type=int, default=19271, help="pairs per epoch (the default set's)")
    parser.add_argument("--minutes", type=float, default=12.0, help="the pretraining budget to fit")


def seconds_per_step(
    name: str, side: int, steps: int, batch: int, seed: int = 0, vocabulary: bool = True
) -> tuple[float, torch.nn.Module]:
    """Mean wall seconds of one optimizer step of ``name`` at ``side`` px (two warm-up steps first),
    and the trained model; ``vocabulary`` trains the token rows of the captions only, as pretraining."""
    torch.manual_seed(seed)
    model, _, tokenizer = create_clip(ClipConfig(name=name, image_size=side))
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 256, (batch, image_size_of(model), image_size_of(model), 3), dtype=np.uint8)
    tokens = tokenizer([f"a photo of {i} red mugs left of a blue box" for i in range(batch)])
    ids = np.arange(batch)
    trainer = ClipTrainer(
        model, TrainConfig(batch_size=batch), total_steps=steps + 2, vocabulary=tokens if vocabulary else None
    )
    for _ in range(2):
        trainer.train_step(images, tokens, ids)
    t0 = time.perf_counter()
    for _ in range(steps):
        trainer.train_step(images, tokens, ids)
    return (time.perf_counter() - t0) / steps, model


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(args.threads)
    rows, first = [], None
    for item in args.archs.split(","):
        name, _, side = item.partition(":")
        sec, model = seconds_per_step(name, int(side or 0), args.steps, args.batch_size)
        rows.append((name, int(side or 0), sec))
        first = model if first is None else first
    base = rows[0][2]
    steps_per_epoch = max(1, args.pairs // args.batch_size)
    print(f"{'architecture':<14} {'side':>5} {'s/step':>8} {'vs ' + rows[0][0]:>14} {'epochs in budget':>17}")
    for name, side, sec in rows:
        epochs = args.minutes * 60.0 / (sec * steps_per_epoch)
        print(f"{name:<14} {side:>5} {sec:>8.3f} {sec / base:>13.2f}x {epochs:>17.1f}")
    budget = f"{args.pairs} pairs an epoch, {args.minutes:g} min"
    print(f"(batch {args.batch_size}, {args.threads} threads, {budget})")
    name, side, subset_sec = rows[0]
    dense_sec, dense = seconds_per_step(name, side, args.steps, args.batch_size, vocabulary=False)
    a, b = dense.state_dict(), first.state_dict()
    same = list(a) == list(b) and all(torch.equal(a[k], b[k]) for k in a)
    print(f"\n{name} token embedding      s/step")
    print(f"{'dense table (baseline)':<26} {dense_sec:>6.3f}")
    print(f"{'caption vocabulary':<26} {subset_sec:>6.3f}  {dense_sec / subset_sec:.2f}x")
    print(f"same weights after {args.steps + 2} steps: {'yes' if same else 'NO'}")
    return 0 if same else 1
