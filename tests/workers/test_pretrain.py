"""CLIP pretraining on the sim: captions from a scene graph, rendered pairs, a smoke pretraining run."""

from __future__ import annotations

import random
from dataclasses import replace

import numpy as np
import pytest

from ela.models.clip.model import ClipConfig, create_clip, load_clip, save_checkpoint
from ela.models.clip.train import TrainConfig
from ela.orchestration.commands.pretrain_clip import (
    PretrainConfig,
    checkpoint_path,
    ensure_pretrained_clip,
    resolve_clip,
)
from ela.platform.tracking import Tracker
from ela.sim.world.arm_pose import DIRECTIONS, gripper_facts, sample_gripper_pose
from ela.sim.world.captions import (
    SCENE_TEMPLATES,
    canonical_caption,
    category_prompt,
    object_caption,
    scene_caption,
    visible_objects,
)
from ela.sim.world.perception import intrinsics, view_axes
from ela.sim.world.scene_spec import CAMERAS
from ela.workers.clip.data import (
    PairDataConfig,
    crop_square,
    decode_pairs,
    encode_pairs,
    load_split,
    render_scene,
    render_scene_views,
    render_shard_pairs,
    scene_pairs,
    scene_seed,
)


def _obj(i, category, color, box, visible=1.0):
    return {"id": i, "name": f"{color} {category}", "category": category, "color": color, "size": "small",
            "position": [0.5, 0.0, 0.02], "quat": [1, 0, 0, 0], "box": box, "visible": visible}  # fmt: skip


GRAPH = {
    "seed": 7,
    "table": {"color": "white", "texture": "wood"},
    "lighting": "day",
    "objects": [
        _obj(0, "mug", "red", [10, 50, 30, 70]),
        _obj(1, "apple", "green", [80, 50, 100, 70]),
        _obj(2, "toy_car", "blue", [50, 50, 60, 70]),
        _obj(3, "box", "yellow", None, visible=0.0),
    ],
    "fixtures": [],
    "relations": [{"subject": 0, "relation": "left of", "object": 1}],
}
# the red mug lies left of the gripper (so the gripper is right of it), the gripper closed
GRIPPER = {"position": [0.5, -0.1, 0.15], "open": False, "pixel": None, "nearest": 0, "dir": "left"}
GRIPPER_GRAPH = {**GRAPH, "gripper": GRIPPER}


def test_captions_name_objects_colours_counts_and_relations():
    assert [o["id"] for o in visible_objects(GRAPH)] == [0, 2, 1]  # left to right; the hidden box dropped
    assert canonical_caption(GRAPH) == "from left to right: a red mug, a blue toy car and a green apple"
    rng = random.Random(0)
    by_template = {t: scene_caption(GRAPH, rng, t) for t in SCENE_TEMPLATES}
    assert by_template["gripper"] == canonical_caption(GRAPH)  # no gripper entry: nothing to say of it
    assert by_template["count"] == "three objects on the table: one apple, one mug and one toy car"
    assert by_template["relation"].startswith("a red mug left of a green apple")
    assert by_template["colours"].startswith("blue, green and red things")
    assert by_template["where"] == "a red mug on the left and a green apple on the right"
    assert "white wood table" in by_template["list"]
    assert all("yellow" not in c for c in by_template.values())
    phrasings = {scene_caption(GRAPH, rng) for _ in range(40)}
    assert len(phrasings) >= 6  # varied
    assert not any("gripper" in c for c in phrasings)  # a graph without a gripper entry skips it
    crops = {object_caption(GRAPH["objects"][1], rng) for _ in range(40)}
    assert "a photo of an apple" in crops or "a photo of a green apple" in crops
    assert all("apple" in c for c in crops)
    assert category_prompt("toy_car") == "a photo of a toy car"


def test_relation_captions_say_behind_and_in_front_too():
    graph = {
        **GRAPH,
        "relations": [
            {"subject": 0, "relation": "left of", "object": 1},
            {"subject": 1, "relation": "right of", "object": 0},
            {"subject": 2, "relation": "behind", "object": 0},
            {"subject": 0, "relation": "in front of", "object": 2},
        ],
    }
    rng = random.Random(0)
    captions = [scene_caption(graph, rng, "relation") for _ in range(200)]
    depth = sum(" behind " in c or " in front of " in c for c in captions)
    assert 70 <= depth <= 130  # side and depth relations drawn about equally
    assert "a blue toy car behind a red mug, with a green apple" in captions
    assert all(c.count("mug") == 1 for c in captions)  # each object named once


def test_gripper_captions_state_its_direction_and_state():
    rng = random.Random(0)
    captions = {scene_caption(GRIPPER_GRAPH, rng, "gripper") for _ in range(100)}
    assert {
        "the gripper is closed, to the right of the red mug",
        "the red mug is left of the gripper",
        "the closed gripper is to the right of the red mug",
        "a red mug left of a closed gripper",
    } <= captions
    assert any(c.endswith("and a closed gripper") and "green apple" in c for c in captions)
    assert all("red mug" in c and "gripper" in c and "open" not in c for c in captions)
    assert not any(
        w in c for c in captions for w in ("behind", "in front", "left of the red", "right of the g")
    )
    behind = {**GRIPPER_GRAPH, "gripper": {**GRIPPER, "open": True, "dir": "behind", "nearest": 1}}
    assert {scene_caption(behind, rng, "gripper") for _ in range(100)} >= {
        "the open gripper is in front of the green apple",
        "the green apple is behind the gripper",
    }
    drawn = [scene_caption(GRIPPER_GRAPH, rng) for _ in range(140)]
    assert 10 <= sum("gripper" in c for c in drawn) <= 35  # one template of seven
    hidden = {**GRIPPER_GRAPH, "gripper": {**GRIPPER, "nearest": 3}}  # the yellow box is out of view
    assert not any("gripper" in scene_caption(hidden, rng) for _ in range(60))


def test_scene_pairs_are_the_image_plus_crops_of_its_objects():
    rgb = np.zeros((128, 128, 3), np.uint8)
    rgb[50:70, 10:30] = (255, 0, 0)
    cfg = PairDataConfig(crops_per_scene=2, captions_per_scene=3)
    pairs = scene_pairs(GRAPH, rgb, cfg, seed=1)
    assert [p["kind"] for p in pairs] == ["scene", "crop", "crop"]
    assert len(pairs[0]["captions"]) == 3 and pairs[0]["canonical"] == canonical_caption(GRAPH)
    assert {p["category"] for p in pairs[1:]} == {"mug", "apple"}  # the two largest boxes
    mug = next(p for p in pairs if p["category"] == "mug")
    assert mug["image"].shape == (128, 128, 3) and mug["image"][64, 64, 0] > 200  # the red mug fills it
    assert crop_square(rgb, [10, 50, 30, 70], 0.0, 32).shape == (32, 32, 3)
    assert mug["color"] == "red" and mug["gripper"] is None and pairs[0]["gripper"] is None
    with_gripper = scene_pairs(GRIPPER_GRAPH, rgb, cfg, seed=1)
    assert with_gripper[0]["gripper"] == GRIPPER and with_gripper[0]["color"] == ""
    _, meta = decode_pairs(encode_pairs(with_gripper))  # the probes' keys survive the shard format
    assert meta[0]["gripper"]["dir"] == "left" and meta[0]["gripper"]["open"] is False
    assert [m["color"] for m in meta[1:]] == ["red", "green"]


def _front_camera() -> np.ndarray:
    """The undisturbed front camera's 4x4 world-from-camera pose (OpenCV axes)."""
    pos, target, _ = CAMERAS["front"]
    forward = np.subtract(target, pos) / np.linalg.norm(np.subtract(target, pos))
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([right, np.cross(forward, right), forward], axis=1)
    pose[:3, 3] = pos
    return pose


def _paper_dir(d) -> str:
    """Where displacement ``d`` points in the paper's frame: left = +y, behind = +x."""
    if abs(d[1]) >= abs(d[0]):
        return "left" if d[1] > 0 else "right"
    return "behind" if d[0] > 0 else "front"


def test_pose_sampler_draws_directions_and_gripper_states_evenly():
    cam = _front_camera()
    right, forward = view_axes(cam)
    assert right.tolist() == [0.0, -1.0, 0.0] and forward.tolist() == [1.0, 0.0, 0.0]
    K = intrinsics(CAMERAS["front"][2], 128, 128)
    dirs, opened = [], []
    for seed in range(200):
        rng = np.random.default_rng(seed)
        objects = [
            {"id": i, "position": [rng.uniform(0.35, 0.7), rng.uniform(-0.28, 0.28), 0.02],
             "top": rng.uniform(0.01, 0.12)}
            for i in range(int(rng.integers(3, 7)))
        ]  # fmt: skip
        pose = sample_gripper_pose(objects, cam, np.zeros(3), np.eye(3), seed)
        assert pose is not None and pose.ik_error < 0.01
        facts = gripper_facts(pose.tcp, pose.open, objects, cam, K, (128, 128))
        near = objects[facts["nearest"]]
        assert facts["dir"] == _paper_dir(np.subtract(near["position"], pose.tcp))
        assert pose.tcp[2] - objects[pose.reference]["top"] >= 0.06 - 1e-9
        dirs.append(facts["dir"])
        opened.append(facts["open"])
    assert sample_gripper_pose(objects, cam, np.zeros(3), np.eye(3), 199) == pose  # seeded
    shares = {d: dirs.count(d) / len(dirs) for d in DIRECTIONS}
    assert all(0.15 <= v <= 0.35 for v in shares.values()), shares
    assert 0.35 <= sum(opened) / len(opened) <= 0.65


def test_rendered_scene_has_its_gripper_where_the_ik_put_it():
    cfg = PairDataConfig(n_train_scenes=2, scenes_per_shard=2, captions_per_scene=2, crops_per_scene=1)
    pairs = render_shard_pairs(cfg, "train", 0)
    scenes = [p for p in pairs if p["kind"] == "scene"]
    assert len(scenes) == 2 and all(p["gripper"]["dir"] in DIRECTIONS for p in scenes)
    assert all(p["color"] for p in pairs if p["kind"] == "crop")
    for index, meta in enumerate(scenes):
        rgb, graph, pose = render_scene(cfg, scene_seed(cfg, "train", index))
        gripper = graph["gripper"]
        assert gripper == meta["gripper"] and (rgb == meta["image"]).all()  # deterministic in the seed
        tcp = np.array(gripper["position"])
        assert pose is not None and np.linalg.norm(tcp - np.array(pose.tcp)) < 0.01
        assert gripper["open"] is pose.open
        near = next(o for o in visible_objects(graph) if o["id"] == gripper["nearest"])
        assert gripper["dir"] == _paper_dir(np.subtract(near["position"], tcp))
        others = [np.linalg.norm(np.subtract(o["position"], tcp)[:2]) for o in visible_objects(graph)]
        assert np.linalg.norm(np.subtract(near["position"], tcp)[:2]) == pytest.approx(min(others), abs=1e-3)
        assert gripper["pixel"] is None or all(0 <= c < cfg.image_size for c in gripper["pixel"])
    home = render_scene(PairDataConfig(arm_pose="home"), scene_seed(cfg, "train", 0))
    assert "gripper" not in home[1] and home[2] is None
    with pytest.raises(ValueError, match="arm_pose='up'"):
        PairDataConfig(arm_pose="up")


def test_crops_from_a_finer_render_show_the_same_objects_in_more_detail():
    cfg = PairDataConfig(n_train_scenes=1, scenes_per_shard=1, crops_per_scene=3, crop_render_scale=2)
    seed = scene_seed(cfg, "train", 0)
    rgb, fine, graph, _ = render_scene_views(cfg, seed)
    coarse_rgb, coarse_graph, _ = render_scene(replace(cfg, crop_render_scale=1), seed)
    assert fine.shape == (256, 256, 3) and (rgb == coarse_rgb).all() and graph == coarse_graph
    # the fine render, halved, is the scene image up to the rasteriser's edges
    halved = fine.reshape(128, 2, 128, 2, 3).mean(axis=(1, 3))
    assert np.abs(halved - rgb.astype(float)).mean() < 8.0
    fine_pairs = scene_pairs(graph, rgb, cfg, seed, fine)
    coarse_pairs = scene_pairs(graph, rgb, cfg, seed)
    crops = [(a, b) for a, b in zip(fine_pairs, coarse_pairs, strict=True) if a["kind"] == "crop"]
    assert crops and all(a["category"] == b["category"] for a, b in crops)
    for a, b in crops:  # same object and framing; the fine crop has the sharper edges
        assert np.abs(a["image"].astype(float) - b["image"]).mean() < 40.0
        assert _edge_energy(a["image"]) > _edge_energy(b["image"])
    assert render_shard_pairs(cfg, "train", 0)[1]["image"].tolist() == fine_pairs[1]["image"].tolist()


def _edge_energy(image: np.ndarray) -> float:
    grey = image.astype(float).mean(axis=2)
    return float(np.abs(np.diff(grey, axis=0)).mean() + np.abs(np.diff(grey, axis=1)).mean())


# 400 scenes x 8 epochs (26 steps of 64 pairs each): a third of the 24 epochs this test once trained, and
# the pairs render in under half the time since renderers share their GL context. 100 held-out scenes,
# so that retrieval is measured over 200 queries.
SMOKE = PretrainConfig(
    clip=ClipConfig(),
    data=PairDataConfig(n_train_scenes=400, n_eval_scenes=100, scenes_per_shard=20, captions_per_scene=3),
    train=TrainConfig(epochs=8, batch_size=64, lr=1e-3, warmup_steps=30, threads=2),
    eval_every=0,
    experiment="pretrain-clip-smoke",
)


@pytest.mark.slow
@pytest.mark.timeout(1500)  # a few minutes alone on two cores; far longer when the cores are shared
def test_smoke_pretraining_learns_retrieval_and_is_cached(ray_local, ela_home):
    path = ensure_pretrained_clip(SMOKE, log=True)
    assert path == str(checkpoint_path(SMOKE))
    model, _, _, cfg = load_clip(path)
    assert cfg.name == "ela-tiny"
    import torch

    meta = torch.load(path, weights_only=True)["extra"]
    m = meta["metrics"]
    print({k: round(v, 3) if isinstance(v, float) else v for k, v in m.items()})
    assert m["n_candidates"] == 100
    # Three initializations of this config gave zero-shot crop -> category accuracy 0.11-0.14 over 58
    # prompts (6.5-7.9x chance, ~310 crops) and a mean rank of the true caption among the 100 scene
    # captions of 42-46 (chance 50.5; R@5 0.07-0.10, chance 0.05). On the current pairs two runs of the
    # same seed gave category 0.154 and 0.164 (9-10x chance) and colour 0.648 and 0.662 (chance 0.071),
    # but scene retrieval 40.4 and 48.4: at this size retrieval moves within a few standard errors
    # (about 3 ranks) of chance with the threads' summation order, so the test asserts what is learned
    # reliably, category and colour; retrieval is the default's and the long preset's figure.
    assert m["zero_shot_acc"] > 4 * m["zero_shot_chance"]
    assert m["color_acc"] > 4 * m["color_chance"]
    # the final report's probes (issue 16): the CLIP-RT step probe, colour and gripper from the pairs' labels
    assert m["cliprt_probe_n"] > 0 and m["cliprt_probe_majority"] < 0.5
    assert {"color_acc", "gripper_dir_probe", "gripper_dir_majority", "gripper_open_probe"} <= set(m)
    # the linear crop probes read the frozen tower: the category above the majority, beside the zero-shot
    assert m["crop_category_n"] == m["n_crops"] and m["crop_category_probe"] > 2 * m["crop_category_majority"]
    # the MLflow run holds the loss curve, and it went down
    tracker = Tracker(SMOKE.experiment, run_id=meta["mlflow_run"])
    train_run = tracker.find_stage("train")
    assert train_run.info.status == "FINISHED"
    loss = [h.value for h in tracker.client.get_metric_history(train_run.info.run_id, "loss")]
    assert len(loss) == SMOKE.train.epochs and loss[-1] < loss[0] - 0.5
    # the pairs are cached by config, and a second call reuses the checkpoint
    images, meta_pairs = load_split(SMOKE.data, "eval")
    assert len(images) == len(meta_pairs) and sum(p["kind"] == "scene" for p in meta_pairs) == 100
    assert ensure_pretrained_clip(SMOKE) == path


def test_embedded_default_resolves_to_the_cached_checkpoint(ela_home):
    assert resolve_clip(ClipConfig(pretrained="my.pt")).pretrained == "my.pt"  # explicit choices stay
    default = PretrainConfig()
    path = checkpoint_path(default)
    assert path.parent == ela_home / "checkpoints" / "clip" and path.name.startswith("ela-tiny-")
    model, _, _ = create_clip(ClipConfig())
    save_checkpoint(model, ClipConfig(), path)  # as if `ela pretrain-clip` had run
    resolved = resolve_clip(ClipConfig(pretrained="ela-sim"))
    assert resolved.pretrained == str(path)
    create_clip(resolved)
    other = PretrainConfig(train=TrainConfig(epochs=1))
    assert checkpoint_path(other) != path  # keyed by the whole config
