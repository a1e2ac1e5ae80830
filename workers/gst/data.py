"""GST's data on the platform: SimDial gold dialogs over rendered scenes, the unlabeled pool (rendered
in-domain scenes plus out-of-domain pictures), and their CLIP image regions, as run-store shards.

Stages (each shard written once, atomically, under the run directory):

- ``gst/scenes/<split>/shard-k.jsonl``: per image ``{image_id, caption, graph}`` (graph None for OOD)
- ``gst/images/<split>/shard-k.npz``: ``images`` uint8 [n, H, W, 3] and ``image_ids``
- ``gst/features/<split>/shard-k.pt``: ``image_ids`` and ``regions`` float16 [n, 1 + P, D] (the CLIP
  global token first, then the patch tokens)

Splits: ``train``, ``val``, ``test`` (gold, with dialogs), ``pool`` (in-domain, unlabeled), ``ood``.
"""

from __future__ import annotations

import io
import random
from dataclasses import dataclass

import numpy as np
import torch

from ela.platform.checks import at_least
from ela.platform.store import RunStore

SPLIT_BASE = {"train": 0, "val": 1_000_000, "test": 2_000_000, "pool": 3_000_000, "ood": 4_000_000}
GOLD_SPLITS = ("train", "val", "test")
OOD_CAPTIONS = [
    "a landscape with hills",
    "trees under a blue sky",
    "a field on a sunny day",
    "a quiet meadow",
]


@dataclass
class SimDialConfig:
    train: int = at_least(1, default=200)  # gold training images (one 10-round dialog each)
    val: int = at_least(1, default=40)  # validation images, one densely annotated round each
    test: int = at_least(1, default=40)  # test images
    pool: int = at_least(1, default=400)  # unlabeled in-domain scenes
    # unlabeled out-of-domain pictures (the issue asks for at least 30% of the pool)
    ood: int = at_least(0, default=200)
    image_size: int = at_least(1, default=128)  # rendered side in pixels
    shard_size: int = at_least(1, default=25)  # images per shard
    min_objects: int = at_least(1, default=3)  # objects per scene, fewest
    max_objects: int = at_least(1, default=6)  # objects per scene, most
    rounds: int = at_least(1, default=10)  # question/answer rounds per gold dialog (VisDial: 10)
    seed: int = at_least(0, default=0)  # scene seeds are seed * 10_000_000 + image id offset


def split_size(cfg: SimDialConfig, split: str) -> int:
    return int(getattr(cfg, split))


def shard_ids(cfg: SimDialConfig, split: str, index: int) -> list[int]:
    """The image ids of shard ``index`` of ``split``."""
    n = split_size(cfg, split)
    start = index * cfg.shard_size
    return [SPLIT_BASE[split] + i for i in range(start, min(n, start + cfg.shard_size))]


def n_shards(cfg: SimDialConfig, split: str) -> int:
    return (split_size(cfg, split) + cfg.shard_size - 1) // cfg.shard_size


def scene_seed(cfg: SimDialConfig, image_id: int) -> int:
    return cfg.seed * 10_000_000 + image_id


class SceneWorker:
    """Renders the scenes (or out-of-domain pictures) of one shard and writes its two shards."""

    def __init__(self, store: RunStore, cfg: SimDialConfig):
        self.store, self.cfg = store, cfg

    def render_shard(self, split: str, index: int) -> int:
        if self.store.is_done(f"gst/images/{split}", index):
            return 0
        from ela.sim.gst.ood import ood_image
        from ela.sim.world.captions import scene_caption
        from ela.sim.world.scene import build_scene, random_scene_spec

        records, images = [], []
        for image_id in shard_ids(self.cfg, split, index):
            seed = scene_seed(self.cfg, image_id)
            if split == "ood":
                images.append(ood_image(seed, self.cfg.image_size))
                caption = random.Random(seed).choice(OOD_CAPTIONS)
                records.append({"image_id": image_id, "caption": caption, "graph": None})
                continue
            spec = random_scene_spec(seed, (self.cfg.min_objects, self.cfg.max_objects))
            scene = build_scene(spec, with_arm=True, image_size=self.cfg.image_size)
            try:
                rgb, _ = scene.render()
                graph = scene.graph()
            finally:
                scene.close()
            images.append(rgb)
            caption = scene_caption(graph, random.Random(seed))
            records.append({"image_id": image_id, "caption": caption, "graph": graph})
        self.store.write_jsonl(f"gst/scenes/{split}", index, records)
        buf = io.BytesIO()
        np.savez(buf, images=np.stack(images), image_ids=np.array([r["image_id"] for r in records]))
        self.store.write_shard(f"gst/images/{split}", index, buf.getvalue(), ext="npz")
        return len(records)


def read_images(store: RunStore, split: str, index: int) -> tuple[np.ndarray, np.ndarray]:
    """(images [n, H, W, 3] uint8, image_ids [n]) of one image shard."""
    with np.load(io.BytesIO(store.read_shard(f"gst/images/{split}", index))) as z:
        return z["images"], z["image_ids"]


class RegionWorker:
    """Encodes image shards into CLIP regions (global token + patch tokens) with one CLIP model."""

    def __init__(self, store: RunStore, clip_checkpoint: str, threads: int = 1):
        from ela.models.clip.model import load_clip

        torch.set_num_threads(threads)
        self.store = store
        self.model = load_clip(clip_checkpoint)[0].eval()

    def encode_shard(self, split: str, index: int) -> int:
        if self.store.is_done(f"gst/features/{split}", index):
            return 0
        from ela.workers.features import clip_image_features

        images, ids = read_images(self.store, split, index)
        out = clip_image_features(self.model, images, batch_size=len(images), patches=True)  # a shard a pass
        regions = np.concatenate([out["global"][:, None, :], out["patch"]], axis=1)
        buf = io.BytesIO()
        torch.save({"image_ids": torch.from_numpy(ids), "regions": torch.from_numpy(regions).half()}, buf)
        self.store.write_shard(f"gst/features/{split}", index, buf.getvalue(), ext="pt")
        return len(ids)


def read_regions(store: RunStore, split: str) -> dict[int, torch.Tensor]:
    """image id → regions [1 + P, D] float32 for every finished feature shard of ``split``."""
    out = {}
    for index in store.done_indices(f"gst/features/{split}"):
        blob = torch.load(io.BytesIO(store.read_shard(f"gst/features/{split}", index)), weights_only=True)
        for image_id, r in zip(blob["image_ids"].tolist(), blob["regions"], strict=True):
            out[int(image_id)] = r.float()
    return out


def read_scenes(store: RunStore, split: str) -> list[dict]:
    return list(store.iter_jsonl(f"gst/scenes/{split}"))
