"""The probes of the CLIP pretraining report: colour, gripper and crop probes over a written pair store, and
the CLIP-RT step set rendered once into its run store and probed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from ela.models.clip.model import ClipConfig, create_clip
from ela.platform.config import ConfigError, load_config
from ela.platform.store import RunStore
from ela.sim.world.objects import COLORS
from ela.workers.clip import step_probe as sp
from ela.workers.clip.data import PairDataConfig, encode_pairs, pairs_run_id
from ela.workers.clip.learner import evaluate_clip, probe_clip
from ela.workers.clip.probes import colour_prompt, crop_labels, gripper_labels

DIRS = {"left": (220, 30, 30), "right": (30, 200, 40), "front": (30, 40, 220), "behind": (230, 220, 30)}


@pytest.fixture(scope="module")
def clip():
    torch.manual_seed(0)
    model, _, tokenizer = create_clip(ClipConfig())
    return model, tokenizer


def _image(rgb, rng) -> np.ndarray:
    noise = rng.integers(-20, 21, size=(128, 128, 3))
    return np.clip(np.array(rgb)[None, None] + noise, 0, 255).astype(np.uint8)


def _pairs(n_scenes: int, seed: int, with_labels: bool) -> list[dict]:
    """Scenes whose colour says where the nearest object lies from the gripper, each with one crop."""
    rng = np.random.default_rng(seed)
    pairs = []
    for s in range(n_scenes):
        direction = list(DIRS)[s % 4]
        scene = {"kind": "scene", "category": "", "canonical": f"scene {seed} {s}", "captions": ["x"]}
        noun = ["mug", "ball"][s % 2]  # the crop's category, and below its colour, is its image's colour
        crop = {"kind": "crop", "category": noun, "canonical": f"a {noun}", "captions": [f"a {noun}"]}
        if with_labels:
            # every 5th scene has no nearest object: no direction, but still open or closed
            scene["gripper"] = {"dir": None if s % 5 == 4 else direction, "open": s % 2 == 0}
            scene["color"], crop["color"], crop["gripper"] = "", ["red", "green"][s % 2], None
        pairs.append({**scene, "image": _image(DIRS[direction], rng), "scene": s})
        pairs.append(
            {**crop, "image": _image((200, 30, 30) if s % 2 == 0 else (30, 200, 30), rng), "scene": s}
        )
    return pairs


def _write_store(home, with_labels: bool) -> PairDataConfig:
    cfg = PairDataConfig(n_train_scenes=60, n_eval_scenes=20, scenes_per_shard=100, seed=int(with_labels))
    store = RunStore(pairs_run_id(cfg), str(home))
    store.write_shard("train", 0, encode_pairs(_pairs(60, 1, with_labels)), "npz")
    store.write_shard("eval", 0, encode_pairs(_pairs(20, 2, with_labels)), "npz")
    return cfg


def test_colour_gripper_and_crop_probes_join_the_report(ela_home, clip):
    model, tokenizer = clip
    cfg = _write_store(ela_home, with_labels=True)
    out = probe_clip(model, tokenizer, cfg, str(ela_home))
    assert out["n_candidates"] == 20 and out["n_crops"] == 20  # today's keys stay
    assert {"i2t_r1", "t2i_r5", "zero_shot_acc"} <= set(out)
    assert out["n_color"] == 20 and out["color_chance"] == 1 / len(COLORS)
    assert 0.0 <= out["color_acc"] <= 1.0
    # the direction is the scene's colour: a linear probe of random-init features reads it
    assert out["gripper_dir_n"] == 16  # 4 of the 20 eval scenes have no direction
    assert out["gripper_dir_probe"] > 0.9 and out["gripper_dir_chance"] == 0.25
    assert out["gripper_dir_majority"] == 0.25  # "behind" (first sorted of four tied) is 4 of 16
    assert out["gripper_open_n"] == 20 and out["gripper_open_majority"] == 0.5
    # the crops' category and colour follow their image's colour: linear probes of the same features read them
    assert out["crop_category_n"] == 20 and out["crop_category_probe"] > 0.9
    assert out["crop_category_majority"] == 0.5 and out["crop_category_chance"] == 0.5
    assert out["crop_color_n"] == 20 and out["crop_color_probe"] > 0.9
    assert all(isinstance(v, int | float) for v in out.values())  # all of it loggable to MLflow
    assert "gripper_dir_probe" not in evaluate_clip(model, tokenizer, cfg, str(ela_home))  # periodic: cheap


def test_pairs_without_the_new_labels_skip_those_probes(ela_home, clip):
    model, tokenizer = clip
    cfg = _write_store(ela_home, with_labels=False)
    out = probe_clip(model, tokenizer, cfg, str(ela_home))
    assert "zero_shot_acc" in out and "i2t_r1" in out
    assert not {k for k in out if k.startswith(("color_", "gripper_", "cliprt_", "crop_color_"))}
    assert out["crop_category_n"] == 20  # categories were always in the pairs


def test_prompts_and_labels_follow_the_captions():
    assert colour_prompt("red", "toy_car") == "a photo of a red toy car"
    assert colour_prompt("orange", "apple") == "a photo of an orange apple"
    meta = [
        {"kind": "scene", "gripper": {"dir": "left", "open": False}},
        {"kind": "scene", "gripper": None},
        {"kind": "scene", "gripper": {"dir": None, "open": True}},
        {"kind": "crop"},
    ]
    assert gripper_labels(meta, "dir") == ([0], ["left"])
    assert gripper_labels(meta, "open") == ([0, 2], [False, True])
    crops = [
        {"kind": "crop", "category": "mug", "color": "red"},
        {"kind": "scene", "category": "", "color": ""},
        {"kind": "crop", "category": "ball", "color": ""},
        {"kind": "crop", "category": "egg"},
    ]
    assert crop_labels(crops, "category") == ([0, 2, 3], ["mug", "ball", "egg"])
    assert crop_labels(crops, "color") == ([0], ["red"])


def test_step_set_renders_once_into_its_store_and_is_probed(ela_home, clip, monkeypatch):
    cfg = sp.StepProbeConfig(episodes=3, image_size=48, episodes_per_shard=2, heldout=0.34)
    assert sp.n_step_shards(cfg) == 2 and sp.steps_run_id(cfg) == sp.steps_run_id(
        sp.StepProbeConfig(episodes=3, image_size=48, episodes_per_shard=2, heldout=0.5)
    )  # heldout chooses among the same episodes: one cache entry
    n = sp.ensure_steps(cfg, str(ela_home), use_ray=False)
    images, actions, episodes, meta = sp.load_steps(cfg, str(ela_home))
    assert n == len(images) == len(actions) == sum(m["steps"] for m in meta) > 3
    assert images.shape[1:] == (48, 48, 3) and images.dtype == np.uint8
    assert [m["episode"] for m in meta] == [0, 1, 2] and sorted(set(episodes)) == [0, 1, 2]
    assert meta[0]["seed"] == sp.STEP_SEED_OFFSET + sp.TASK_STRIDE * 1  # pick_up is TASKS' second

    def no_render(*args):
        raise AssertionError("a done shard was rendered again")

    monkeypatch.setattr(sp, "render_step_shard", no_render)
    assert sp.ensure_steps(cfg, str(ela_home)) == n  # Ray is not initialized here: the plain path
    held_out = sp.heldout_episodes(cfg)
    assert len(held_out) == 1 and list(held_out) == list(sp.heldout_episodes(cfg))  # seeded
    out = sp.step_probe(clip[0], cfg, str(ela_home))
    held = int(np.isin(episodes, held_out).sum())
    assert out["cliprt_probe_n"] == held
    assert 0.0 <= out["cliprt_probe_acc"] <= 1.0 and 0.0 <= out["cliprt_probe_majority"] <= 1.0
    assert sp.step_probe(clip[0], sp.StepProbeConfig(episodes=0), str(ela_home)) == {}
    with pytest.raises(KeyError, match="unknown \\['pick_upp'\\]; known tasks: "):
        sp.ensure_steps(sp.StepProbeConfig(tasks=["pick_upp"], episodes=2), str(ela_home))
    with pytest.raises(ConfigError, match=r"heldout=1.0: expected a finite number in \(0, 1\)"):
        load_config(sp.StepProbeConfig, None, ["heldout=1.0"])


def test_step_set_is_rendered_from_the_study_camera(ela_home):
    wrist = sp.StepProbeConfig(episodes=2, image_size=48, episodes_per_shard=2)
    front = replace(wrist, camera="front")
    assert wrist.camera == "wrist" and sp.steps_run_id(wrist) != sp.steps_run_id(front)
    sp.ensure_steps(wrist, str(ela_home), use_ray=False)
    sp.ensure_steps(front, str(ela_home), use_ray=False)
    (w_images, w_actions, *_), (f_images, f_actions, *_) = (
        sp.load_steps(c, str(ela_home)) for c in (wrist, front)
    )
    np.testing.assert_array_equal(w_actions, f_actions)  # the same episodes, labels and steps
    assert np.abs(w_images.astype(float) - f_images).mean() > 20.0  # seen from another place
    with pytest.raises(ValueError, match="StepProbeConfig.camera='hand': expected one of front, "):
        sp.StepProbeConfig(camera="hand")


@pytest.mark.slow
def test_ray_tasks_render_the_same_step_shards_as_the_plain_path(ray_local, ela_home, tmp_path):
    cfg = sp.StepProbeConfig(episodes=4, image_size=48, episodes_per_shard=2)
    assert sp.ensure_steps(cfg, str(ela_home), max_in_flight=2) > 0  # Ray is initialized: Ray tasks
    plain = tmp_path / "plain"
    sp.ensure_steps(cfg, str(plain), use_ray=False)
    by_ray, by_process = sp.load_steps(cfg, str(ela_home)), sp.load_steps(cfg, str(plain))
    for a, b in zip(by_ray[:3], by_process[:3], strict=True):  # images, actions, episodes
        np.testing.assert_array_equal(a, b)
    assert by_ray[3] == by_process[3]


def test_a_learner_starts_and_trains_the_same_whatever_the_process_drew_before(ela_home):
    from ela.models.clip.train import TrainConfig
    from ela.workers.clip.learner import Learner

    cfg = _write_store(ela_home, with_labels=False)
    clip_cfg, train = ClipConfig(image_size=32), TrainConfig(batch_size=16, threads=1, epochs=1)
    states = []
    for draws in (0, 1000):
        torch.rand(draws)  # what a Ray worker may have run before the Learner lands in it
        learner = Learner(clip_cfg, train, cfg, str(ela_home))
        start = {k: v.clone() for k, v in learner.model.state_dict().items()}
        learner.fit_epoch(0)
        states.append((start, learner.model.state_dict()))
    (start_a, end_a), (start_b, end_b) = states
    assert all(torch.equal(start_a[k], start_b[k]) for k in start_a)
    assert all(torch.equal(end_a[k], end_b[k]) for k in end_a)
    assert not torch.equal(start_a["text_projection"], end_a["text_projection"])  # and it trained
