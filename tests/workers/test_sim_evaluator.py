"""Sim evaluator: closed-loop trials with fixed seeds, success per task, telemetry, MCAP, Ray actors."""

from __future__ import annotations

import socket
import time

import pytest
import torch

from ela.models.cliprt.bc import BCConfig, BCModel, save_bc
from ela.models.cliprt.model import CLIPRT, CLIPRTConfig, save_cliprt
from ela.platform.bus import Bus, BusConfig
from ela.platform.recorder import read_messages
from ela.sim.cliprt.actions import DEFAULT_YAML, Vocabulary
from ela.sim.env import TabletopEnv, teleop_episode
from ela.sim.tasks import TASKS
from ela.workers.cliprt.evaluator import EvalConfig, SimEvaluator, evaluate, summarize
from ela.workers.cliprt.policy import RandomPolicy


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> str:
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "cliprt.pt"
    save_cliprt(CLIPRT(CLIPRTConfig()), path, Vocabulary.default().records())
    return str(path)


class Teleoperator:
    """A policy that says what the scripted teleoperator would: the loop must then succeed."""

    def __init__(self, evaluator: SimEvaluator, task: str):
        self.env = evaluator._env(task)

    def reset(self, instruction: str) -> None:
        self.instruction = instruction

    def act(self, image) -> int:
        return self.env.teleop_action().id


def _cfg(**kw) -> EvalConfig:
    return EvalConfig(**{"tasks": ["point_to"], "trials": 2, "image_size": 64, "telemetry": False, **kw})


def test_the_loop_follows_the_policy_until_success(checkpoint):
    ev = SimEvaluator(checkpoint, cfg=_cfg())
    ev.policy = Teleoperator(ev, "point_to")
    result = ev.trial("point_to", 1)
    reference, success = teleop_episode(TabletopEnv(task="point_to", image_size=64), 100_001)
    assert success and result["success"] is True
    assert result["steps"] == len(reference) and result["seed"] == 100_001
    assert result["family"] == "common" and result["control_hz"] > 0
    ev.close()


def test_a_trial_is_fixed_by_its_seed_and_ends_at_the_step_limit(checkpoint):
    ev = SimEvaluator(checkpoint, cfg=_cfg(max_steps=4))
    a, b = ev.trial("point_to", 0), ev.trial("point_to", 0)
    assert (a["success"], a["steps"]) == (b["success"], b["steps"])
    assert a["steps"] == 4 or a["success"]  # a random model: the limit (or a lucky success) ends it
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        ev.trial("nope", 0)
    ev.close()


def test_every_trial_can_be_recorded_to_mcap(checkpoint, tmp_path):
    ev = SimEvaluator(checkpoint, cfg=_cfg(max_steps=3, record=True), record_dir=str(tmp_path))
    result = ev.trial("point_to", 0)
    ev.close()
    messages = list(read_messages(result["mcap"]))
    actions = [m for m in messages if m.topic.endswith("/action")]
    frames = [m for m in messages if m.topic.endswith("/frame")]
    assert len(actions) == result["steps"] and len(frames) == result["steps"] + 1
    assert all(m.topic.startswith("ela/local/eval/eval0/") for m in messages)


def test_trial_results_are_published_on_the_bus(checkpoint):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        hub = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    got = []
    with Bus(BusConfig(listen=[hub])) as bus:
        sub = bus.subscribe("ela/run7/eval/*/trial", lambda m: got.append(m.json()))
        ev = SimEvaluator(checkpoint, cfg=_cfg(max_steps=2, telemetry=True, frame_every=0),
                          bus=BusConfig.join(hub), run_id="run7")  # fmt: skip
        deadline = time.monotonic() + 20
        while not got and time.monotonic() < deadline:
            ev.trial("point_to", 0)
            time.sleep(0.2)
        ev.close()
        sub.close()
    assert got and got[0]["task"] == "point_to" and got[0]["steps"] == 2


def _draws(policy: RandomPolicy, scene_seed: int, n: int = 60) -> list[int]:
    policy.seed_trial(scene_seed)
    policy.reset("point at the cup")
    return [policy.act(None) for _ in range(n)]


def test_the_random_policy_draws_uniformly_seeded_by_its_seed_and_the_trial():
    vocab = Vocabulary.default()
    first = _draws(RandomPolicy(vocab, seed=3), 100_000)
    assert first == _draws(RandomPolicy(vocab, seed=3), 100_000)  # the same seeds: the same draws
    assert set(first) <= set(vocab.ids) and len(set(first)) > 25  # 60 draws among 50 actions
    assert first != _draws(RandomPolicy(vocab, seed=3), 100_001)  # another trial
    assert first != _draws(RandomPolicy(vocab, seed=4), 100_000)  # another training seed
    with pytest.raises(RuntimeError, match="before reset"):
        RandomPolicy(vocab).act(None)


def test_the_random_policy_runs_in_the_evaluator_on_the_trials_seeds():
    ev = SimEvaluator(str(DEFAULT_YAML), kind="random", cfg=_cfg(max_steps=3, policy_seed=3))
    chosen: list[int] = []
    act = ev.policy.act
    ev.policy.act = lambda image: chosen.append(act(image)) or chosen[-1]
    a = ev.trial("point_to", 0)
    first = chosen[:]
    ev.trial("point_to", 1)  # a trial between does not change what trial 0 draws
    del chosen[:]
    b = ev.trial("point_to", 0)
    ev.close()
    assert chosen == first and a["steps"] == b["steps"] == len(first) and 1 <= len(first) <= 3
    assert a["seed"] == 100_000
    assert first == _draws(RandomPolicy(Vocabulary.default(), 3), 100_000, len(first))  # as outside a trial


def test_summary_has_per_task_success_and_family_averages():
    rows = [
        {"task": "point_to", "success": True, "steps": 5, "control_hz": 10.0},
        {"task": "point_to", "success": False, "steps": 20, "control_hz": 12.0},
        {"task": "open_drawer", "success": True, "steps": 9, "control_hz": 8.0},
    ]
    m = summarize(rows, ["point_to", "open_drawer", "flip"])
    assert m["success/common/point_to"] == 0.5 and m["success/novel/open_drawer"] == 1.0
    assert m["success/common"] == 0.5 and m["success/novel"] == 1.0 and m["success/all"] == 0.75
    assert "success/common/flip" not in m and m["control_hz"] == 10.0 and m["trials"] == 3
    assert TASKS["open_drawer"].family == "novel"


@pytest.mark.slow  # closed-loop trials on two actors
def test_actors_run_trials_in_parallel_with_the_same_results(checkpoint, tmp_path, ray_local):
    bc = save_bc(BCModel(BCConfig(), Vocabulary.default().records()), tmp_path / "bc.pt")
    cfg = _cfg(tasks=["point_to", "open_drawer"], trials=2, max_steps=3)
    results, metrics = evaluate(checkpoint, "cliprt", cfg, label="cliprt")
    assert [(r["task"], r["trial"]) for r in results] == [
        ("point_to", 0), ("point_to", 1), ("open_drawer", 0), ("open_drawer", 1)
    ]  # fmt: skip
    plain = SimEvaluator(checkpoint, cfg=cfg)
    assert [r["steps"] for r in results[:2]] == [plain.trial("point_to", i)["steps"] for i in range(2)]
    plain.close()
    assert {"success/common/point_to", "success/novel/open_drawer", "success/common", "success/novel"} <= set(
        metrics
    )
    _, bc_metrics = evaluate(str(bc), "bc", _cfg(trials=1, max_steps=2), label="bc")
    assert bc_metrics["trials"] == 1 and bc_metrics["control_hz"] > 0
    random_trials, _ = evaluate("", "random", _cfg(trials=1, max_steps=2), label="random")  # shipped actions
    assert [(r["task"], r["seed"]) for r in random_trials] == [("point_to", 100_000)]
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        evaluate(str(tmp_path / "missing.pt"), "cliprt", cfg)
