"""Features at scale: a pool of CLIP actors turns image shards into feature shards, exactly once.

An image shard is an ``.npz`` with ``images`` [N, H, W, 3] uint8 (the pair shards of clip_data
qualify). Its feature shard, written through the run store under the same index, holds
``global`` [N, D] (L2-normalized) and, with ``patches``, ``patch`` [N, P, D] float32. A shard whose
feature shard is done is skipped, so a rerun or a retried task duplicates nothing. The pool keeps
at most ``max_in_flight`` tasks submitted (``ray.wait`` backpressure) and resubmits the shard of an
actor that died on a fresh actor.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field

import numpy as np
import ray
import torch

from ela.models.clip import ClipConfig, create_clip, encode_images
from ela.platform.store import RunStore


@dataclass
class FeatureConfig:
    clip: ClipConfig = field(default_factory=ClipConfig)  # the backbone; pretrained = a checkpoint path
    batch_size: int = 64  # images per forward pass
    patches: bool = True  # also write the patch tokens
    threads: int = 1  # torch intra-op threads per actor
    n_actors: int = 2  # actors in the pool
    max_in_flight: int = 4  # shard tasks submitted at once, over all actors (backpressure)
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
        parts = [
            encode_images(self.model, images[i : i + self.cfg.batch_size], patches=self.cfg.patches)
            for i in range(0, len(images), self.cfg.batch_size)
        ]
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}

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


FeatureActor = ray.remote(num_cpus=1)(FeatureExtractor)
MAX_RESTARTS_PER_ACTOR = 3  # a pool whose actors keep dying gives up instead of looping


def read_features(store: RunStore, stage: str, index: int) -> dict[str, np.ndarray]:
    """The arrays of finished feature shard ``index`` of ``stage``."""
    with np.load(io.BytesIO(store.read_shard(stage, index)), allow_pickle=False) as npz:
        return {key: npz[key] for key in npz}


class FeaturePool:
    """``n_actors`` FeatureActors fed shard indices round-robin, at most ``max_in_flight`` at once."""

    def __init__(self, cfg: FeatureConfig, actor_cpus: float = 1.0):
        if cfg.n_actors < 1 or cfg.max_in_flight < 1:
            raise ValueError(
                f"FeatureConfig: n_actors={cfg.n_actors} and max_in_flight={cfg.max_in_flight} must be >= 1"
            )
        self.cfg, self.actor_cpus = cfg, actor_cpus
        self.actors = [self._new_actor() for _ in range(cfg.n_actors)]
        self.restarts = 0

    def _new_actor(self):
        return FeatureActor.options(num_cpus=self.actor_cpus).remote(self.cfg)

    def run(
        self, store: RunStore, in_stage: str, out_stage: str, indices: list[int] | None = None
    ) -> list[str]:
        """Extract every shard of ``in_stage`` (or ``indices``) not yet done in ``out_stage``.

        Returns the feature shard paths in index order (done ones included).
        """
        indices = store.done_indices(in_stage) if indices is None else list(indices)
        todo = [i for i in indices if not store.is_done(out_stage, i)]
        pending: dict = {}  # ref -> (index, actor slot)
        for n, index in enumerate(todo):
            while len(pending) >= self.cfg.max_in_flight:
                self._collect(pending, store, in_stage, out_stage)
            self._submit(pending, n % len(self.actors), store, in_stage, out_stage, index)
        while pending:
            self._collect(pending, store, in_stage, out_stage)
        return [store.shard_path(out_stage, i, self.cfg.ext) for i in indices]

    def _submit(self, pending: dict, slot: int, store, in_stage: str, out_stage: str, index: int) -> None:
        ref = self.actors[slot].extract_shard.remote(store, in_stage, out_stage, index)
        pending[ref] = (index, slot)

    def _collect(self, pending: dict, store, in_stage: str, out_stage: str) -> None:
        ready, _ = ray.wait(list(pending), num_returns=1)
        index, slot = pending.pop(ready[0])
        try:
            ray.get(ready[0])
        except ray.exceptions.RayActorError as e:
            self.restarts += 1  # the actor died: replace it and give its shard to the new one
            if self.restarts > MAX_RESTARTS_PER_ACTOR * len(self.actors):
                raise RuntimeError(f"feature actors died {self.restarts} times; last on shard {index}") from e
            self.actors[slot] = self._new_actor()
            self._submit(pending, slot, store, in_stage, out_stage, index)

    def close(self) -> None:
        """Kill the pool's actors."""
        for actor in self.actors:
            ray.kill(actor)
        self.actors = []
