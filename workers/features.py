"""CLIP image features: the one encoder GST, PROGrasp and the benchmarks use, and the pool that runs it.

:func:`clip_image_features` turns uint8 images into CLIP features in batches: the global embedding
and, where asked, the patch tokens. GST's region shards (workers/gst/data.py), PROGrasp's proposal
features (workers/prograsp/features.py) and ``ela bench clip`` all call it.

The pool (:func:`extract_features`) runs FeatureActors over image shards on the supervised fleet
(workers/fleet.py: ``ray.wait`` backpressure, a dead actor's shards resubmitted on a fresh one). An
image shard is an ``.npz`` with ``images`` [N, H, W, 3] uint8 (the pair shards of workers/clip/data qualify).
Its feature shard, written through the run store under the same index, holds ``global`` [N, D]
(L2-normalized) and, with ``patches``, ``patch`` [N, P, D] float32. A shard whose feature shard is
done is skipped, so a rerun or a retried task duplicates nothing.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import ray
import torch

from ela.models.clip.model import ClipConfig, create_clip, encode_images
from ela.platform.store import RunStore
from ela.workers.fleet import FleetReport, run_fleet


def clip_image_features(
    model: torch.nn.Module, images: np.ndarray, batch_size: int = 64, patches: bool = False
) -> dict[str, np.ndarray]:
    """CLIP features of uint8 ``images`` [N, H, W, 3] (resized to the model's side), ``batch_size``
    images per forward pass: ``{"global": [N, D]}`` L2-normalized float32 and, with ``patches``,
    ``"patch": [N, P, D]`` float32 (the patch tokens projected into the joint space, not normalized).
    """
    if batch_size < 1 or len(images) == 0:
        raise ValueError(
            f"clip_image_features: {len(images)} images, batch_size={batch_size}; want >= 1 of each"
        )
    parts = [
        encode_images(model, images[i : i + batch_size], patches=patches)
        for i in range(0, len(images), batch_size)
    ]
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


@dataclass
class FeatureConfig:
    """The feature pool: which CLIP, how it batches, and how many actors run it."""

    clip: ClipConfig = field(default_factory=ClipConfig)  # the backbone; pretrained = a checkpoint path
    batch_size: int = 64  # images per forward pass
    patches: bool = True  # also write the patch tokens
    threads: int = 1  # torch intra-op threads per actor (0: torch's default)
    n_actors: int = 2  # actors in the pool
    cpus: float = 1.0  # CPUs each actor asks Ray for
    max_in_flight_per_actor: int = 2  # shard tasks submitted and not yet collected, per actor (backpressure)
    max_restarts: int = 3  # dead actors replaced in all before the pool gives up
    ext: str = "npz"  # extension of both image and feature shards


class FeatureExtractor:
    """One CLIP image tower in eval mode; plain class, wrapped as ``FeatureActor``."""

    def __init__(self, cfg: FeatureConfig):
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self.cfg = cfg
        self.model, _, _ = create_clip(cfg.clip)

    def extract(self, images: np.ndarray) -> dict[str, np.ndarray]:
        """uint8 ``[N, H, W, 3]`` -> ``{"global": [N, D], "patch": [N, P, D]}`` float32, in batches."""
        return clip_image_features(self.model, images, self.cfg.batch_size, self.cfg.patches)

    def extract_shard(self, store: RunStore, in_stage: str, out_stage: str, index: int) -> str:
        """Read image shard ``index`` of ``in_stage``, write its features to ``out_stage`` (its path)."""
        if store.is_done(out_stage, index):
            return store.shard_path(out_stage, index, self.cfg.ext)
        with np.load(io.BytesIO(store.read_shard(in_stage, index)), allow_pickle=False) as npz:
            if "images" not in npz:
                where = store.shard_path(in_stage, index, self.cfg.ext)
                raise ValueError(f"image shard {where}: no 'images' array (has {list(npz.keys())})")
            images = npz["images"]
        buf = io.BytesIO()
        np.savez(buf, **self.extract(images))
        return store.write_shard(out_stage, index, buf.getvalue(), self.cfg.ext)


FeatureActor = ray.remote(num_cpus=1, max_restarts=0)(FeatureExtractor)


def extract_features(
    store: RunStore,
    in_stage: str,
    out_stage: str,
    cfg: FeatureConfig,
    indices: Sequence[int] | None = None,
    make_actor: Callable[[int], Any] | None = None,
    on_result: Callable[[int, Any, int, int], None] | None = None,
) -> FleetReport:
    """Extract every image shard of ``in_stage`` (or ``indices``) not yet done in ``out_stage`` over
    ``cfg.n_actors`` FeatureActors on the supervised fleet.

    Returns the fleet's report: ``results`` maps each shard written now to its feature shard path,
    ``skipped`` lists those done before. ``make_actor(slot)`` builds an actor (default: a
    FeatureActor with ``cfg.cpus`` CPUs); ``on_result`` is run_fleet's per-shard callback. A progress
    bar with ETA runs on stderr (platform/progress.py).
    """
    indices = store.done_indices(in_stage) if indices is None else list(indices)
    if make_actor is None:

        def make_actor(slot: int):
            return FeatureActor.options(num_cpus=cfg.cpus).remote(cfg)

    return run_fleet(
        make_actor,
        "extract_shard",
        indices,
        cfg.n_actors,
        is_done=lambda index: store.is_done(out_stage, index),
        args=lambda index: (store, in_stage, out_stage, index),
        max_in_flight_per_actor=cfg.max_in_flight_per_actor,
        max_restarts=cfg.max_restarts,
        on_result=on_result,
        progress="features",
    )


def read_features(store: RunStore, stage: str, index: int) -> dict[str, np.ndarray]:
    """The arrays of finished feature shard ``index`` of ``stage``."""
    with np.load(io.BytesIO(store.read_shard(stage, index)), allow_pickle=False) as npz:
        return {key: npz[key] for key in npz}
