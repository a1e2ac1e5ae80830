"""Broad pretraining data for CLIP-RT (PAPER.md §5.3.2): 7-D actions converted to language.

CLIP-RT pretrains on Open X-Embodiment episodes whose 7-D end-effector actions are turned into
language supervisions. Offline, the broad data are episodes of the *Common* tasks (§5.4.1) in the
sim: scripted ones (the language teleoperator drives) and exploratory ones (random vocabulary actions
from the task's start state, seeded). Each executed step is measured as an OXE-style delta — the TCP
moved by (dx, dy, dz) m and turned by (droll, dpitch, dyaw) rad about the world axes, the gripper
changed by +1 (opened) / -1 (closed) / 0 — and ``Vocabulary.nearest(delta, units="oxe",
allow_none=True)`` converts it; a step below half the smallest vocabulary step has no supervision
and is dropped. The Novel tasks never appear here.

Samples are stored as npz shards in the run store (``images`` [N, H, W, 3] uint8 and ``rows``, one
JSON string per sample); a sample's ``image`` is ``"<shard>.npz#<row>"`` (workers/cliprt/samples.py).
The in-domain data of the ablation (teleoperation and STD) are written the same way.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from ela.platform.checks import at_least, non_empty
from ela.platform.store import RunStore
from ela.sim.cliprt.actions import Vocabulary
from ela.sim.tasks import TASKS

COMMON_TASKS = tuple(name for name, cls in TASKS.items() if cls.family == "common")
NOVEL_TASKS = tuple(name for name, cls in TASKS.items() if cls.family == "novel")


@dataclass
class PretrainDataConfig:
    """Which broad episodes are generated; laptop defaults."""

    tasks: list[str] = non_empty(factory=lambda: list(COMMON_TASKS))  # Common tasks only (§5.4.1)
    scripted_episodes: int = at_least(0, default=4)  # teleoperated episodes per task
    exploratory_episodes: int = at_least(0, default=4)  # random-action episodes per task
    exploratory_steps: int = at_least(1, default=10)  # random vocabulary actions per exploratory episode
    image_size: int = at_least(1, default=128)  # px, square RGB observations (the CLIP input side)
    camera: str = "front"  # the camera the observations come from (sim/world/scene_spec.py CAMERAS)
    # episode e of task k starts from scene seed seed + 1000 * k + e; 500 keeps clear of the in-domain
    # collection (workers/cliprt/collect.py: 0 + 1000 * k + e) and of the evaluation seeds (100000 + i)
    seed: int = 500


def check_pretrain_tasks(tasks: list[str], where: str = "PretrainDataConfig.tasks") -> list[str]:
    """``tasks`` if each is a Common task; a Novel or unknown name raises naming it."""
    for name in tasks:
        if name in NOVEL_TASKS:
            raise ValueError(
                f"{where}: {name!r} is a Novel task; pretraining uses Common tasks {COMMON_TASKS}"
            )
        if name not in COMMON_TASKS:
            raise ValueError(f"{where}: unknown task {name!r}; Common tasks are {COMMON_TASKS}")
    return list(tasks)


# --- the conversion ----------------------------------------------------------------------------------


def tcp_state(env) -> tuple[np.ndarray, np.ndarray, float]:
    """(TCP position [3] m, rotation 3x3 world, commanded gripper 1 open / 0 closed) of an env."""
    pos, rot = env.arm.ee_pose()
    return pos, rot, float(round(env.arm.gripper_target))


def oxe_delta(before: tuple, after: tuple) -> np.ndarray:
    """The executed 7-D action between two `tcp_state`s in Open X-Embodiment units.

    Returns [dx, dy, dz (m, world); droll, dpitch, dyaw (rad, right-handed about world x, y, z,
    R_after = Rz(dyaw) Ry(dpitch) Rx(droll) R_before); gripper change (+1 opened, -1 closed, 0)]."""
    (p0, r0, g0), (p1, r1, g1) = before, after
    rpy = pin.rpy.matrixToRpy(r1 @ r0.T)
    return np.array([*(p1 - p0), *rpy, g1 - g0], dtype=float)


def run_episode(env, seed: int, kind: str, steps: int, rng: np.random.Generator) -> list[dict]:
    """One broad episode; returns its supervised steps (image, instruction, supervision, action_id,
    executed OXE delta). ``kind``: "scripted" (teleoperator) or "exploratory" (``steps`` random ids)."""
    if kind not in ("scripted", "exploratory"):
        raise ValueError(f"episode kind {kind!r}: expected 'scripted' or 'exploratory'")
    vocab: Vocabulary = env.vocab
    obs, _ = env.reset(seed=seed)
    limit = env.max_steps if kind == "scripted" else steps
    out = []
    for _ in range(limit):
        chosen = env.teleop_action().id if kind == "scripted" else int(rng.integers(len(vocab)))
        before = tcp_state(env)
        image, instruction = obs["rgb"], obs["instruction"]
        obs, _, terminated, truncated, _ = env.step(chosen)
        delta = oxe_delta(before, tcp_state(env))
        action = vocab.nearest(delta, units="oxe", allow_none=True)
        if action is not None:  # None: the executed motion was below the smallest step
            out.append(
                {
                    "image": image,
                    "instruction": instruction,
                    "supervision": action.text,
                    "action_id": action.id,
                    "commanded": chosen,
                    "delta": delta.round(6).tolist(),
                }
            )
        if terminated or (kind == "scripted" and truncated):
            break
    return out


def task_samples(task: str, cfg: PretrainDataConfig) -> list[dict]:
    """All broad samples of one Common task (scripted, then exploratory episodes)."""
    from ela.sim.env import TabletopEnv

    check_pretrain_tasks([task])
    k = COMMON_TASKS.index(task)
    env = TabletopEnv(task=task, image_size=cfg.image_size, camera=cfg.camera)
    samples = []
    try:
        plan = [("scripted", e) for e in range(cfg.scripted_episodes)]
        plan += [("exploratory", cfg.scripted_episodes + e) for e in range(cfg.exploratory_episodes)]
        for kind, e in plan:
            seed = cfg.seed + 1000 * k + e
            rng = np.random.default_rng([cfg.seed, k, e])
            for step in run_episode(env, seed, kind, cfg.exploratory_steps, rng):
                samples.append({**step, "task": task, "kind": kind, "episode": f"{task}/{kind}/{seed}"})
    finally:
        env.close()
    return samples


# --- shards ------------------------------------------------------------------------------------------


def write_sample_shard(store: RunStore, stage: str, index: int, samples: list[dict]) -> str:
    """Write samples (inline uint8 images) as npz shard ``index`` of ``stage``, exactly once."""
    if store.is_done(stage, index):
        return store.shard_path(stage, index, "npz")
    images = (
        np.stack([np.asarray(s["image"], dtype=np.uint8) for s in samples])
        if samples
        else np.zeros((0, 1, 1, 3), np.uint8)
    )
    rows = np.array([json.dumps({k: v for k, v in s.items() if k != "image"}) for s in samples], dtype=str)
    buf = io.BytesIO()
    np.savez(buf, images=images, rows=rows)
    return store.write_shard(stage, index, buf.getvalue(), ext="npz")


def read_sample_shards(store: RunStore, stage: str, indices: list[int] | None = None) -> list[dict]:
    """The samples of the finished npz shards of ``stage`` (all, or ``indices``), images as
    ``"<shard>.npz#<row>"``. A requested shard that is not done raises naming it."""
    done = store.done_indices(stage)
    wanted = done if indices is None else list(indices)
    missing = [i for i in wanted if i not in done]
    if missing:
        names = [store.shard_path(stage, i, "npz") for i in missing]
        raise FileNotFoundError(f"run {store.run_id}, stage {stage!r}: shards not written: {names}")
    out = []
    for index in wanted:
        path = store.shard_path(stage, index, "npz")
        with np.load(path, allow_pickle=False) as shard:
            rows = [json.loads(r) for r in shard["rows"]]
        out += [{**row, "image": f"{path}#{i}"} for i, row in enumerate(rows)]
    return out


class PretrainDataWorker:
    """Writes one Common task's broad samples as a shard (the fleet's unit of work)."""

    def __init__(self, store: RunStore, cfg: PretrainDataConfig, stage: str = "pretrain_data"):
        self.store, self.cfg, self.stage = store, cfg, stage
        check_pretrain_tasks(cfg.tasks)

    def shard(self, index: int) -> dict[str, Any]:
        """Shard ``index`` = task ``cfg.tasks[index]``; returns {"task", "samples", "path"}."""
        task = self.cfg.tasks[index]
        if self.store.is_done(self.stage, index):
            return {"task": task, "samples": -1, "path": self.store.shard_path(self.stage, index, "npz")}
        samples = task_samples(task, self.cfg)
        path = write_sample_shard(self.store, self.stage, index, samples)
        return {"task": task, "samples": len(samples), "path": path}


def pretrain_data_actor(num_cpus: float = 1):
    """The Ray actor class of `PretrainDataWorker` (import ray only when used)."""
    import ray

    return ray.remote(num_cpus=num_cpus)(PretrainDataWorker)
