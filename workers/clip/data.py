"""Image-caption pairs for CLIP pretraining, rendered from the sim's scenes in parallel Ray tasks.

Each scene gives one full image with several captions of its scene graph (varied phrasing) and up
to ``crops_per_scene`` crops of single objects with their names. Shards are ``.npz`` files in a run
store keyed by the data config's hash (``<ELA_HOME>/runs/clip-pairs-<hash>/{train,eval}/``), so the
same config renders once and every later pretraining reuses them.
"""

from __future__ import annotations

import io
import json
import random
from dataclasses import asdict, dataclass

import numpy as np
from PIL import Image

from ela.models.clip.model import config_hash
from ela.platform.store import RunStore
from ela.sim.world.captions import canonical_caption, object_caption, scene_captions, visible_objects

SPLITS = ("train", "eval")
EVAL_SEED_OFFSET = 1_000_000  # held-out scenes draw seeds from a disjoint range


@dataclass
class PairDataConfig:
    n_train_scenes: int = 1200  # rendered training scenes (each: 1 image + up to crops_per_scene crops)
    n_eval_scenes: int = 100  # held-out scenes: retrieval among this many candidates
    captions_per_scene: int = 4  # phrasings kept per scene image; training draws one per epoch
    crops_per_scene: int = 4  # single-object crops per scene (largest visible objects first)
    min_crop_px: int = 8  # smallest box side (pixels) worth a crop
    crop_margin: float = 0.35  # extra context around a box, as a fraction of its larger side
    image_size: int = 128  # rendered side and crop side, pixels
    min_objects: int = 3  # objects per scene, at least
    max_objects: int = 6  # objects per scene, at most
    with_arm: bool = True  # render the arm, as the pipelines see it
    scenes_per_shard: int = 25  # scenes rendered by one Ray task
    seed: int = 0  # scene seeds are seed * 100_000 + index (eval: + EVAL_SEED_OFFSET)


def pairs_run_id(cfg: PairDataConfig) -> str:
    """The run-store id that caches the shards of ``cfg``."""
    return f"clip-pairs-{config_hash(cfg)}"


def n_shards(cfg: PairDataConfig, split: str) -> int:
    """How many shards ``split`` of ``cfg`` has."""
    n = cfg.n_train_scenes if split == "train" else cfg.n_eval_scenes
    return max(1, -(-n // cfg.scenes_per_shard))


def scene_seed(cfg: PairDataConfig, split: str, index: int) -> int:
    """The scene seed of scene ``index`` of ``split``."""
    return cfg.seed * 100_000 + index + (EVAL_SEED_OFFSET if split == "eval" else 0)


def crop_square(rgb: np.ndarray, box: list[int], margin: float, size: int) -> np.ndarray:
    """A square crop around ``box`` [x1, y1, x2, y2] px (grown by ``margin``), resized to ``size``."""
    h, w = rgb.shape[:2]
    cx, cy = (box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0
    half = max(box[2] - box[0], box[3] - box[1]) * (1.0 + margin) / 2.0 + 1.0
    x1, y1 = int(max(0, cx - half)), int(max(0, cy - half))
    x2, y2 = int(min(w, cx + half)), int(min(h, cy + half))
    crop = Image.fromarray(rgb[y1:y2, x1:x2]).resize((size, size), Image.BICUBIC)
    return np.asarray(crop, dtype=np.uint8)


def scene_pairs(graph: dict, rgb: np.ndarray, cfg: PairDataConfig, seed: int) -> list[dict]:
    """The pairs of one rendered scene: the full image, then its object crops.

    Each pair is ``{"image": [S, S, 3] uint8, "captions": [str], "kind": "scene" | "crop",
    "category": str ("" for scenes), "canonical": str}``.
    """
    rng = random.Random(seed)
    pairs = [
        {
            "image": rgb,
            "captions": scene_captions(graph, cfg.captions_per_scene, seed),
            "kind": "scene",
            "category": "",
            "canonical": canonical_caption(graph),
        }
    ]
    objects = [o for o in visible_objects(graph) if o.get("box")]
    objects = [
        o for o in objects if min(o["box"][2] - o["box"][0], o["box"][3] - o["box"][1]) >= cfg.min_crop_px
    ]
    objects.sort(key=lambda o: -(o["box"][2] - o["box"][0]) * (o["box"][3] - o["box"][1]))
    for obj in objects[: cfg.crops_per_scene]:
        captions = [object_caption(obj, rng) for _ in range(cfg.captions_per_scene)]
        pairs.append(
            {
                "image": crop_square(rgb, obj["box"], cfg.crop_margin, cfg.image_size),
                "captions": captions,
                "kind": "crop",
                "category": obj["category"],
                "canonical": captions[0],
            }
        )
    return pairs


def render_shard_pairs(cfg: PairDataConfig, split: str, shard: int) -> list[dict]:
    """Render the scenes of shard ``shard`` of ``split`` and return their pairs (see scene_pairs)."""
    from ela.sim.world.scene import build_scene, random_scene_spec

    n = cfg.n_train_scenes if split == "train" else cfg.n_eval_scenes
    pairs: list[dict] = []
    for index in range(shard * cfg.scenes_per_shard, min(n, (shard + 1) * cfg.scenes_per_shard)):
        seed = scene_seed(cfg, split, index)
        scene = build_scene(
            random_scene_spec(seed, (cfg.min_objects, cfg.max_objects)), cfg.with_arm, cfg.image_size
        )
        try:
            rgb, _ = scene.render("front")
            graph = scene.graph("front")
        finally:
            scene.close()
        for pair in scene_pairs(graph, rgb, cfg, seed):
            pairs.append({**pair, "scene": seed})
    return pairs


def encode_pairs(pairs: list[dict]) -> bytes:
    """Pairs -> ``.npz`` bytes: ``images`` [N, S, S, 3] uint8 and ``meta`` (JSON of the rest)."""
    images = np.stack([p["image"] for p in pairs]).astype(np.uint8)
    meta = [{k: v for k, v in p.items() if k != "image"} for p in pairs]
    buf = io.BytesIO()
    np.savez(buf, images=images, meta=np.array(json.dumps(meta)))
    return buf.getvalue()


def decode_pairs(data: bytes) -> tuple[np.ndarray, list[dict]]:
    """``.npz`` bytes -> (images [N, S, S, 3] uint8, meta list); no pickle."""
    with np.load(io.BytesIO(data), allow_pickle=False) as npz:
        return npz["images"], json.loads(str(npz["meta"]))


def render_shard(cfg: PairDataConfig, split: str, shard: int, home: str | None = None) -> str:
    """Render shard ``shard`` of ``split`` into the pair store once; returns its path."""
    store = RunStore(pairs_run_id(cfg), home)
    if store.is_done(split, shard):
        return store.shard_path(split, shard, "npz")
    return store.write_shard(split, shard, encode_pairs(render_shard_pairs(cfg, split, shard)), "npz")


def load_split(cfg: PairDataConfig, split: str, home: str | None = None) -> tuple[np.ndarray, list[dict]]:
    """All rendered pairs of ``split``, concatenated in shard order."""
    store = RunStore(pairs_run_id(cfg), home)
    parts = [decode_pairs(store.read_shard(split, i)) for i in range(n_shards(cfg, split))]
    return np.concatenate([p[0] for p in parts]), [m for p in parts for m in p[1]]


def ensure_pairs(cfg: PairDataConfig, home: str | None = None, max_in_flight: int = 4) -> dict[str, int]:
    """Render every missing shard of ``cfg`` as Ray tasks (at most ``max_in_flight`` at once).

    Ray must be initialized. Returns ``{split: pairs}``; shards already in the store are skipped.
    """
    import ray

    from ela.platform.home import ela_home

    home = home or ela_home()
    store = RunStore(pairs_run_id(cfg), home)
    store.write_json("config.json", asdict(cfg))
    task = ray.remote(num_cpus=1, max_retries=2)(render_shard)
    todo = [(s, i) for s in SPLITS for i in range(n_shards(cfg, s)) if not store.is_done(s, i)]
    in_flight: list = []
    for split, index in todo:
        if len(in_flight) >= max_in_flight:
            ready, in_flight = ray.wait(in_flight, num_returns=1)
            ray.get(ready)  # a failed task raises here, naming its error
        in_flight.append(task.remote(cfg, split, index, home))
    ray.get(in_flight)
    return {
        s: sum(len(decode_pairs(store.read_shard(s, i))[1]) for i in range(n_shards(cfg, s))) for s in SPLITS
    }
