"""Broad pretraining data: executed 7-D deltas converted to language, Common tasks only, in npz shards."""

from __future__ import annotations

import numpy as np
import pytest

from ela.platform.store import RunStore
from ela.sim.cliprt.actions import Vocabulary
from ela.sim.env import TabletopEnv
from ela.workers.cliprt.pretrain_data import (
    COMMON_TASKS,
    NOVEL_TASKS,
    PretrainDataConfig,
    PretrainDataWorker,
    check_pretrain_tasks,
    oxe_delta,
    read_sample_shards,
    task_samples,
    tcp_state,
)
from ela.workers.cliprt.samples import ImageLoader

SMALL = dict(scripted_episodes=1, exploratory_episodes=1, exploratory_steps=6, image_size=64)


def test_the_split_comes_from_the_task_registry():
    assert set(COMMON_TASKS) == {
        "point_to", "pick_up", "push_to", "place_on", "move_onto", "knock_over", "slide_to", "flip"
    }  # fmt: skip
    assert set(NOVEL_TASKS) == {
        "open_drawer", "close_laptop", "open_trash_can", "stamp_next_to", "hide_under_cup", "pour_into_bowl"
    }  # fmt: skip


def test_novel_tasks_never_enter_pretraining():
    for name in NOVEL_TASKS:
        with pytest.raises(ValueError, match=f"{name!r} is a Novel task"):
            check_pretrain_tasks(["pick_up", name])
        with pytest.raises(ValueError, match="Novel"):
            task_samples(name, PretrainDataConfig(tasks=[name], **SMALL))
    with pytest.raises(ValueError, match="unknown task 'pick_upp'"):
        check_pretrain_tasks(["pick_upp"])
    assert PretrainDataConfig().tasks == list(COMMON_TASKS)


def test_executed_deltas_convert_to_the_commanded_supervision():
    """A 5 cm move left and a 45 deg clockwise yaw, measured on the arm, convert back to those texts."""
    vocab = Vocabulary.default()
    env = TabletopEnv(task="pick_up", image_size=64)
    env.reset(seed=3)
    for text in ("move arm to the left by 5cm", "yaw arm 45 degrees clockwise", "close gripper"):
        aid = vocab.by_text[text].id
        before = tcp_state(env)
        env.step(aid)
        delta = oxe_delta(before, tcp_state(env))
        assert vocab.nearest(delta, units="oxe", allow_none=True).id == aid, (text, delta)
    assert abs(delta[6] + 1.0) < 1e-9  # closing is a gripper change of -1
    env.close()


def test_samples_are_supervised_steps_of_common_tasks_and_seeded():
    cfg = PretrainDataConfig(tasks=["pick_up"], **SMALL)
    samples = task_samples("pick_up", cfg)
    vocab = Vocabulary.default()
    kinds = {s["kind"] for s in samples}
    assert kinds == {"scripted", "exploratory"}
    for s in samples:
        assert s["task"] in COMMON_TASKS and s["task"] not in NOVEL_TASKS
        assert s["supervision"] == vocab[s["action_id"]].text
        executed = vocab.nearest(s["delta"], units="oxe", allow_none=True)  # the executed step, converted
        assert s["action_id"] == executed.id
        assert s["image"].shape == (64, 64, 3) and s["image"].dtype == np.uint8
    seeds = {int(s["episode"].rsplit("/", 1)[1]) for s in samples}
    assert seeds == {1500, 1501}  # pick_up is Common task 1; clear of collection seeds 1000..1009
    n_explore = sum(s["kind"] == "exploratory" for s in samples)
    assert 0 < n_explore <= cfg.exploratory_steps  # steps without a supervision are dropped
    again = task_samples("pick_up", cfg)
    assert [s["action_id"] for s in again] == [s["action_id"] for s in samples]
    other = task_samples("pick_up", PretrainDataConfig(tasks=["pick_up"], **{**SMALL, "seed": 7}))
    explore = [s["commanded"] for s in samples if s["kind"] == "exploratory"]
    assert explore != [s["commanded"] for s in other if s["kind"] == "exploratory"]


def test_worker_writes_a_shard_once_and_samples_load(ela_home):
    store = RunStore("pretrain-test")
    cfg = PretrainDataConfig(tasks=["point_to"], **SMALL)
    worker = PretrainDataWorker(store, cfg)
    first = worker.shard(0)
    assert first["task"] == "point_to" and first["samples"] > 0
    assert worker.shard(0)["samples"] == -1  # done: skipped, not written twice
    samples = read_sample_shards(store, "pretrain_data")
    assert len(samples) == first["samples"]
    load = ImageLoader()
    assert load(samples[0]["image"]).shape == (64, 64, 3)
    with pytest.raises(FileNotFoundError, match="shards not written"):
        read_sample_shards(store, "pretrain_data", [0, 3])
    with pytest.raises(ValueError, match="Novel"):
        PretrainDataWorker(store, PretrainDataConfig(tasks=["open_drawer"]))
