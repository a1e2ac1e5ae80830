"""Image-caption pairs for CLIP pretraining, rendered from the sim's scenes in parallel Ray tasks.

Each scene gives one full image with several captions of its scene graph (varied phrasing) and up
to ``crops_per_scene`` crops of single objects with their names. The arm is posed beside a visible
object first (``arm_pose="random"``, sim/world/arm_pose.py), so captions can say where the gripper is
and whether it is open: what CLIP-RT's language actions need the backbone to see. Shards are
``.npz`` files in a run store keyed by the data config's hash
(``<ELA_HOME>/runs/clip-pairs-<hash>/{train,eval}/``), so the same config renders once and every
later pretraining reuses them.
"""

from __future__ import annotations

import io
import json
import random
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image

from ela.models.clip.model import config_hash
from ela.platform.checks import at_least, probability
from ela.platform.store import RunStore
from ela.sim.world.captions import canonical_caption, object_caption, scene_captions, visible_objects

if TYPE_CHECKING:  # MuJoCo and Pinocchio load only where a scene is rendered
    from ela.sim.world.arm_pose import GripperPose
    from ela.sim.world.scene import Scene

SPLITS = ("train", "eval")
ARM_POSES = ("random", "home")  # PairDataConfig.arm_pose values
EVAL_SEED_OFFSET = 1_000_000  # held-out scenes draw seeds from a disjoint range


@dataclass
class PairDataConfig:
    # rendered training scenes (each: 1 image + up to crops_per_scene crops); 4,800 beat 1,200 at equal
    # training time on every recognition probe (docs/clip.md)
    n_train_scenes: int = at_least(1, default=4800)
    n_eval_scenes: int = at_least(1, default=100)  # held-out scenes: retrieval among this many candidates
    captions_per_scene: int = at_least(
        1, default=4
    )  # phrasings kept per scene image; training draws one per epoch
    crops_per_scene: int = at_least(
        0, default=4
    )  # single-object crops per scene (largest visible objects first)
    min_crop_px: int = at_least(1, default=8)  # smallest box side (pixels) worth a crop
    crop_margin: float = at_least(
        0, default=0.35
    )  # extra context around a box, as a fraction of its larger side
    image_size: int = at_least(16, default=128)  # rendered side and crop side, pixels
    # crops are cut from a second render this many times image_size a side (1: from the scene image),
    # so a small object's crop keeps the detail a camera nearer to it would see (docs/clip.md)
    crop_render_scale: int = at_least(1, default=2)
    min_objects: int = at_least(1, default=3)  # objects per scene, at least
    max_objects: int = at_least(1, default=6)  # objects per scene, at most
    with_arm: bool = True  # render the arm, as the pipelines see it
    arm_pose: str = "random"  # "random": gripper beside a visible object (graph["gripper"]); "home": at home
    gripper_closed_fraction: float = probability(default=0.5)  # share of random poses with the gripper closed
    scenes_per_shard: int = at_least(1, default=25)  # scenes rendered by one Ray task
    seed: int = at_least(0, default=0)  # scene seeds are seed * 100_000 + index (eval: + EVAL_SEED_OFFSET)

    def __post_init__(self):
        if self.arm_pose not in ARM_POSES:
            raise ValueError(f"PairDataConfig.arm_pose={self.arm_pose!r}: expected one of {ARM_POSES}")
        if self.min_objects > self.max_objects:
            raise ValueError(
                f"PairDataConfig.min_objects={self.min_objects} exceeds max_objects={self.max_objects}"
            )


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


def scene_pairs(
    graph: dict, rgb: np.ndarray, cfg: PairDataConfig, seed: int, crop_rgb: np.ndarray | None = None
) -> list[dict]:
    """The pairs of one rendered scene: the full image, then its object crops, cut from ``crop_rgb``
    (the same view rendered ``cfg.crop_render_scale`` times larger; None: from ``rgb``).

    Each pair is ``{"image": [S, S, 3] uint8, "captions": [str], "kind": "scene" | "crop",
    "category": str ("" for scenes), "color": str ("" for scenes), "gripper": graph["gripper"] for
    scenes (see arm_pose.gripper_facts; None without one, and for crops), "canonical": str}``.
    """
    rng = random.Random(seed)
    pairs = [
        {
            "image": rgb,
            "captions": scene_captions(graph, cfg.captions_per_scene, seed),
            "kind": "scene",
            "category": "",
            "color": "",
            "gripper": graph.get("gripper"),
            "canonical": canonical_caption(graph),
        }
    ]
    objects = [o for o in visible_objects(graph) if o.get("box")]
    objects = [
        o for o in objects if min(o["box"][2] - o["box"][0], o["box"][3] - o["box"][1]) >= cfg.min_crop_px
    ]
    objects.sort(key=lambda o: -(o["box"][2] - o["box"][0]) * (o["box"][3] - o["box"][1]))
    source, scale = (rgb, 1) if crop_rgb is None else (crop_rgb, crop_rgb.shape[0] / rgb.shape[0])
    for obj in objects[: cfg.crops_per_scene]:
        box = [round(v * scale) for v in obj["box"]]
        captions = [object_caption(obj, rng) for _ in range(cfg.captions_per_scene)]
        pairs.append(
            {
                "image": crop_square(source, box, cfg.crop_margin, cfg.image_size),
                "captions": captions,
                "kind": "crop",
                "category": obj["category"],
                "color": obj["color"] if isinstance(obj.get("color"), str) else "",
                "gripper": None,
                "canonical": captions[0],
            }
        )
    return pairs


def pose_arm(scene: Scene, cfg: PairDataConfig, seed: int, camera: str = "front") -> GripperPose | None:
    """Pose the scene's arm kinematically as ``cfg.arm_pose`` says (no physics steps) and return the
    ``arm_pose.GripperPose`` drawn from ``seed``, or None where the arm stays at home (``"home"``, no
    arm, or no reachable draw). The reference objects are those whose centre projects into the image."""
    from ela.sim.tasks.base import object_top
    from ela.sim.world.arm import Arm
    from ela.sim.world.arm_pose import sample_gripper_pose
    from ela.sim.world.perception import project

    if not cfg.with_arm or cfg.arm_pose == "home":
        return None
    cam_pose = scene.camera_pose(camera)
    positions = np.array([scene.object_pose(o.id)[0] for o in scene.objects]).reshape(-1, 3)
    uv, z = project(positions, scene.intrinsics(camera), cam_pose)
    size = scene.image_size
    in_view = (z > 0) & np.all((uv >= 0) & (uv < size), axis=1)
    objects = [
        {"id": o.id, "position": positions[o.id], "top": object_top(scene, o.id)}
        for o in scene.objects
        if in_view[o.id]
    ]
    arm = Arm(scene.model, scene.data)
    mount_pos, mount_rot = arm.mount_pose()
    pose = sample_gripper_pose(objects, cam_pose, mount_pos, mount_rot, seed, cfg.gripper_closed_fraction)
    if pose is not None:
        arm.set_joints(np.array(pose.q), 1.0 if pose.open else 0.0)
    return pose


def render_scene(
    cfg: PairDataConfig, seed: int, camera: str = "front"
) -> tuple[np.ndarray, dict, GripperPose | None]:
    """Build scene ``seed``, pose its arm (``pose_arm``) and render it from ``camera``: (rgb [S, S, 3]
    uint8, graph, GripperPose or None). Unless ``cfg.arm_pose`` is ``"home"`` the graph gets
    ``"gripper"``: ``arm_pose.gripper_facts`` of the measured TCP and fingers (at home, closed, when
    no draw was reachable)."""
    rgb, _, graph, pose = render_scene_views(cfg, seed, camera)
    return rgb, graph, pose


def render_scene_views(
    cfg: PairDataConfig, seed: int, camera: str = "front"
) -> tuple[np.ndarray, np.ndarray | None, dict, GripperPose | None]:
    """render_scene's (rgb, graph, pose) with, second, the crops' render: the same view at
    ``cfg.crop_render_scale`` times the side (None at scale 1)."""
    from ela.sim.world.arm import Arm
    from ela.sim.world.arm_pose import gripper_facts
    from ela.sim.world.render import Renderer
    from ela.sim.world.scene import build_scene, random_scene_spec

    spec = random_scene_spec(seed, (cfg.min_objects, cfg.max_objects))
    scene = build_scene(spec, cfg.with_arm, cfg.image_size)
    try:
        pose = pose_arm(scene, cfg, seed, camera)
        rgb, _ = scene.render(camera)
        graph = scene.graph(camera)
        if cfg.with_arm and cfg.arm_pose != "home":
            arm = Arm(scene.model, scene.data)
            tcp, is_open = arm.ee_pose()[0], arm.gripper_opening() > 0.5  # measured, also at home
            K, size = scene.intrinsics(camera), (scene.image_size, scene.image_size)
            objects = visible_objects(graph)
            graph["gripper"] = gripper_facts(tcp, is_open, objects, scene.camera_pose(camera), K, size)
        crop_rgb = None
        if cfg.crop_render_scale > 1:  # last: the scene's own renderer has drawn all it needs
            side = cfg.image_size * cfg.crop_render_scale
            large = Renderer(scene.model, side, side, scene.renderer.config)
            try:
                crop_rgb = large.render(scene.data, camera)[0].copy()
            finally:
                large.close()
    finally:
        scene.close()
    return rgb, crop_rgb, graph, pose


def render_shard_pairs(cfg: PairDataConfig, split: str, shard: int) -> list[dict]:
    """Render the scenes of shard ``shard`` of ``split`` and return their pairs (see scene_pairs)."""
    n = cfg.n_train_scenes if split == "train" else cfg.n_eval_scenes
    pairs: list[dict] = []
    for index in range(shard * cfg.scenes_per_shard, min(n, (shard + 1) * cfg.scenes_per_shard)):
        seed = scene_seed(cfg, split, index)
        rgb, crop_rgb, graph, _ = render_scene_views(cfg, seed)
        for pair in scene_pairs(graph, rgb, cfg, seed, crop_rgb):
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


def ensure_pairs(
    cfg: PairDataConfig,
    home: str | None = None,
    max_in_flight: int = 4,
    on_progress: Callable[[int, int], None] | None = None,
) -> dict[str, int]:
    """Render every missing shard of ``cfg`` as Ray tasks (at most ``max_in_flight`` at once).

    Ray must be initialized. Returns ``{split: pairs}``; shards already in the store are skipped.
    ``on_progress(done, total)`` hears of each rendered shard (default: a progress bar on stderr).
    """
    import ray

    from ela.platform.home import ela_home
    from ela.platform.progress import progress_callback

    home = home or ela_home()
    store = RunStore(pairs_run_id(cfg), home)
    store.write_json("config.json", asdict(cfg))
    task = ray.remote(num_cpus=1, max_retries=2)(render_shard)
    todo = [(s, i) for s in SPLITS for i in range(n_shards(cfg, s)) if not store.is_done(s, i)]
    on_progress = on_progress or progress_callback("render CLIP pairs", "shards")
    in_flight: list = []
    for n, (split, index) in enumerate(todo):
        if len(in_flight) >= max_in_flight:
            ready, in_flight = ray.wait(in_flight, num_returns=1)
            ray.get(ready)  # a failed task raises here, naming its error
            on_progress(n - len(in_flight), len(todo))
        in_flight.append(task.remote(cfg, split, index, home))
    while in_flight:
        ready, in_flight = ray.wait(in_flight, num_returns=1)
        ray.get(ready)
        on_progress(len(todo) - len(in_flight), len(todo))
    return {
        s: sum(len(decode_pairs(store.read_shard(s, i))[1]) for i in range(n_shards(cfg, s))) for s in SPLITS
    }
