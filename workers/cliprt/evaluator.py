"""Closed-loop evaluation of CLIP-RT policies in the sim (PAPER.md §5.5): success per task.

A trial: the task's scene from a fixed seed, the policy reads the instruction once (``reset``), then
at every step picks the action from the current frame (``act`` — for CLIP-RT the language action with
the highest similarity), its 7-D delta comes from the action vocabulary stored in the policy's
checkpoint, and the env solves IK and steps MuJoCo, until the task succeeds or its step limit is
reached. Trial i of every task uses the scene seed ``EvalConfig.seed + i``, so every variant meets
the same scenes (a random policy, kind "random", draws its actions from the trial's seed too).
Control Hz = steps per second of the whole loop (policy + IK + physics + rendering).

`SimEvaluator` is the plain class (one process); `evaluate` spreads the trials over Ray actors with
workers/fleet.py. Each actor opens its own bus (telemetry: the env's streams plus a ``trial`` result
per trial) and, with ``record``, writes every trial to an MCAP file.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ela.platform.bus import BusConfig, open_bus, telemetry_key
from ela.platform.checks import at_least, non_empty
from ela.sim.cliprt.actions import Vocabulary
from ela.sim.tasks import TASKS

POLICY_KINDS = ("cliprt", "bc", "random")


@dataclass
class EvalConfig:
    """Which trials run and how; laptop defaults."""

    tasks: list[str] = non_empty(factory=lambda: list(TASKS))  # tasks evaluated (names in TASKS)
    trials: int = at_least(1, default=10)  # closed-loop trials per task (§5.5)
    # trial i starts from scene seed seed + i (far from the training seeds)
    seed: int = at_least(0, default=100_000)
    # px, the observation side (the policy resizes to its own input)
    image_size: int = at_least(1, default=128)
    camera: str = "front"  # the camera the policy sees (the one its training data came from)
    max_steps: int = at_least(0, default=0)  # step limit per trial; 0 = the task's own max_steps
    actors: int = at_least(1, default=2)  # evaluator actors running trials in parallel
    cpus_per_actor: float = at_least(0, default=1.0)  # CPUs each actor reserves
    threads: int = at_least(1, default=1)  # torch CPU threads per actor
    device: str = "cpu"  # torch device of the policy ("cuda" with gpus_per_actor > 0)
    gpus_per_actor: float = at_least(0, default=0.0)  # GPUs each actor reserves (fractions share one)
    record: bool = False  # write every trial to MCAP (eval/<variant>/<task>-<trial>.mcap)
    frame_every: int = at_least(0, default=1)  # publish / record every n-th frame (0 = none)
    telemetry: bool = True  # publish on the zenoh bus (never blocks the work)
    # seeds the random policy (kind "random"): scene seed s draws from [policy_seed, s]
    policy_seed: int = at_least(0, default=0)


def check_tasks(tasks: list[str], where: str = "EvalConfig.tasks") -> list[str]:
    """``tasks`` if every name is a registered task; else ValueError naming the unknown one."""
    if not tasks:
        raise ValueError(f"{where}: expected at least one task; known: {sorted(TASKS)}")
    for name in tasks:
        if name not in TASKS:
            raise ValueError(f"{where}: unknown task {name!r}; known tasks: {sorted(TASKS)}")
    return list(tasks)


def load_policy(checkpoint: str, kind: str, device: str = "cpu", seed: int = 0) -> tuple[Any, Vocabulary]:
    """(a policy with ``reset(instruction)`` and ``act(image) -> id``, the action vocabulary its ids
    name) from a checkpoint file, which holds both.

    kind: "cliprt" (workers/cliprt/policy.Policy), "bc" (models/cliprt/bc.BCPolicy) or "random"
    (workers/cliprt/policy.RandomPolicy, seeded with ``seed``; ``checkpoint`` is then an actions
    file in the layout of sim/cliprt/data/actions.yaml, "" for that shipped one)."""
    if kind == "cliprt":
        from ela.workers.cliprt.policy import Policy

        policy = Policy.from_checkpoint(checkpoint, device=device)
        return policy, policy.vocabulary
    if kind == "bc":
        from ela.models.cliprt.bc import BCPolicy, load_bc
        from ela.workers.cliprt.policy import vocabulary_of

        model = load_bc(checkpoint, device=device)
        return BCPolicy(model), vocabulary_of(model.actions, checkpoint)
    if kind == "random":
        from ela.sim.cliprt.actions import load_vocabulary
        from ela.workers.cliprt.policy import RandomPolicy

        vocabulary = load_vocabulary(checkpoint)
        return RandomPolicy(vocabulary, seed), vocabulary
    raise ValueError(f"policy kind {kind!r}: expected one of {list(POLICY_KINDS)}")


class SimEvaluator:
    """Runs closed-loop trials of one policy checkpoint (see the module docstring)."""

    def __init__(
        self,
        checkpoint: str,
        kind: str = "cliprt",
        cfg: EvalConfig | None = None,
        bus: BusConfig | None = None,
        run_id: str = "local",
        worker: str = "eval0",
        record_dir: str | None = None,
    ):
        """checkpoint: a CLIP-RT (or BC) checkpoint file, or for kind "random" an actions file ("" =
        the shipped one); kind: one of POLICY_KINDS; bus: where telemetry goes (opened here, inside
        the actor); record_dir: folder of the MCAP files."""
        import torch

        self.cfg = cfg or EvalConfig()
        torch.set_num_threads(max(1, self.cfg.threads))
        self.policy, self.vocab = load_policy(checkpoint, kind, self.cfg.device, self.cfg.policy_seed)
        self.run_id, self.worker, self.record_dir = run_id, worker, record_dir
        self.bus = open_bus(bus, enabled=self.cfg.telemetry and bus is not None)
        self._envs: dict[str, Any] = {}

    def _env(self, task: str):
        from ela.sim.env import EnvConfig, TabletopEnv

        if task not in self._envs:
            env_cfg = EnvConfig(
                task=task,
                image_size=self.cfg.image_size,
                camera=self.cfg.camera,
                max_steps=self.cfg.max_steps or None,
                role="eval",
                frame_every=self.cfg.frame_every,
            )
            self._envs[task] = TabletopEnv(
                config=env_cfg, bus=self.bus, run_id=self.run_id, worker=self.worker
            )
        return self._envs[task]

    def trial(self, task: str, trial: int) -> dict[str, Any]:
        """One closed-loop trial; returns {task, family, trial, seed, success, steps, seconds,
        control_hz (steps/s of the whole loop), policy_hz (steps/s of the policy alone), mcap}."""
        check_tasks([task])
        env = self._env(task)
        seed = self.cfg.seed + int(trial)
        recorder, mcap = None, ""
        if self.cfg.record and self.record_dir:
            from ela.platform.recorder import McapRecorder

            Path(self.record_dir).mkdir(parents=True, exist_ok=True)
            mcap = str(Path(self.record_dir) / f"{task}-{int(trial):03d}.mcap")
            recorder = McapRecorder(mcap)
        env.recorder = recorder
        try:
            result = self._loop(env, seed)
        finally:
            env.recorder = None
            if recorder is not None:
                recorder.close()
        result.update(task=task, family=TASKS[task].family, trial=int(trial), seed=seed, mcap=mcap)
        self.bus.publish_json(telemetry_key(self.run_id, "eval", self.worker, "trial"), result)
        return result

    def _loop(self, env, seed: int) -> dict[str, Any]:
        start = time.perf_counter()
        obs, info = env.reset(seed=seed)
        if hasattr(self.policy, "seed_trial"):  # a random policy: the same draws wherever the trial runs
            self.policy.seed_trial(seed)
        self.policy.reset(obs["instruction"])
        steps, success, policy_s = 0, bool(info["success"]), 0.0
        while not success and steps < env.max_steps:
            t = time.perf_counter()
            action = self.policy.act(obs["rgb"])
            policy_s += time.perf_counter() - t
            obs, _, terminated, truncated, info = env.step(self.vocab[int(action)])  # its delta, its text
            steps += 1
            success = bool(info["success"])
            if terminated or truncated:
                break
        seconds = time.perf_counter() - start
        return {
            "success": success,
            "steps": steps,
            "seconds": seconds,
            "control_hz": steps / seconds if seconds > 0 else 0.0,
            "policy_hz": steps / policy_s if policy_s > 0 else 0.0,
        }

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()
        self.bus.close()


def summarize(results: list[dict], tasks: list[str]) -> dict[str, float]:
    """Metrics of a set of trials: ``success/<family>/<task>`` (rate in [0, 1]), ``success/common``
    and ``success/novel`` (mean over the evaluated tasks of that family), ``success/all``,
    ``steps/<task>`` (mean steps), ``trials/<task>``, ``control_hz`` (mean over trials) and ``trials``."""
    metrics: dict[str, float] = {}
    per_family: dict[str, list[float]] = {}
    for task in tasks:
        mine = [r for r in results if r["task"] == task]
        if not mine:
            continue
        family = TASKS[task].family
        rate = float(np.mean([r["success"] for r in mine]))
        metrics[f"success/{family}/{task}"] = rate
        metrics[f"steps/{task}"] = float(np.mean([r["steps"] for r in mine]))
        metrics[f"trials/{task}"] = float(len(mine))
        per_family.setdefault(family, []).append(rate)
    for family, rates in per_family.items():
        metrics[f"success/{family}"] = float(np.mean(rates))
    if per_family:
        metrics["success/all"] = float(np.mean([r for rates in per_family.values() for r in rates]))
    hz = [r["control_hz"] for r in results if r["steps"]]
    metrics["control_hz"] = float(np.mean(hz)) if hz else 0.0
    metrics["trials"] = float(len(results))
    return metrics


def evaluate(
    checkpoint: str,
    kind: str,
    cfg: EvalConfig,
    bus: BusConfig | None = None,
    run_id: str = "local",
    record_dir: str | None = None,
    label: str = "eval",
) -> tuple[list[dict], dict[str, float]]:
    """All ``cfg.tasks`` x ``cfg.trials`` trials over ``cfg.actors`` Ray actors (Ray must be
    initialized); returns (the trial results in task, trial order, `summarize` of them)."""
    import ray

    from ela.workers.fleet import run_fleet

    tasks = check_tasks(cfg.tasks)
    if (checkpoint or kind != "random") and not Path(checkpoint).is_file():  # random: "" = shipped actions
        raise FileNotFoundError(f"{label}: policy checkpoint {checkpoint!r} does not exist")
    pairs = [(task, i) for task in tasks for i in range(cfg.trials)]
    actor_cls = ray.remote(SimEvaluator).options(num_cpus=cfg.cpus_per_actor, num_gpus=cfg.gpus_per_actor)

    def make(slot: int):
        worker = f"{label}{slot}".replace("/", "-")
        return actor_cls.remote(checkpoint, kind, cfg, bus, run_id, worker, record_dir)

    report = run_fleet(make, "trial", range(len(pairs)), cfg.actors, args=lambda i: pairs[i])
    results = [report.results[i] for i in range(len(pairs))]
    return results, summarize(results, tasks)
