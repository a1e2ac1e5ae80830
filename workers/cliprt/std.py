"""The STD fleet (§5.3.3, Fig. 5.5): ``StdWorker`` actors, each with its own sim, augment demonstrations.

A worker takes one episode record of a dataset index (workers/cliprt/collect.py), rebuilds its start state
from the seed, runs ``ela.sim.cliprt.std.augment_demonstration`` and writes two shards of the run store,
exactly once (the episode's index in the dataset is the shard index):

    <run>/std_frames/shard-00017.npz   images [N, H, W, 3], proprio [N, 13], action_ids [N], commands
                                       [N, 7], timestamps [N] of every recorded step of the episode's
                                       augmented trajectories
    <run>/std/shard-00017.jsonl        one index record per augmented trajectory (the layout of
                                       workers/cliprt/collect.py, source "std", plus "trajectory", "attempt")

``run_std`` drives the fleet (``run_fleet``: backpressure, dead-actor replacement) and writes
``<run>/std_index.jsonl``, which ``ela.workers.cliprt.collect.load_dataset`` reads like the human-style index.
Workers publish progress on the bus under ela/<run_id>/std/<worker>/progress.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

import ray

from ela.platform.bus import BusConfig, open_bus, telemetry_key
from ela.platform.checks import at_least
from ela.platform.store import RunStore
from ela.sim.cliprt.std import StdConfig, StdTrajectory, augment_demonstration
from ela.sim.env import TabletopEnv
from ela.workers.cliprt.collect import frames_npz, read_index, write_index
from ela.workers.fleet import FleetReport, run_fleet

STD, STD_FRAMES = "std", "std_frames"  # run-store stages
STD_INDEX = "std_index.jsonl"  # the augmented dataset's index at the run root


@dataclass
class StdRunConfig:
    """The STD fleet; laptop defaults."""

    std: StdConfig = field(default_factory=StdConfig)  # how each demonstration is augmented (3 trajectories)
    image_size: int = at_least(1, default=128)  # px, square observations (match the demonstrations' npz)
    camera: str = "front"  # the camera the observations come from (match the demonstrations')
    actors: int = at_least(1, default=2)  # StdWorker actors
    only_success: bool = True  # augment successful demonstrations only (the paper augments what worked)
    hub: str | None = None  # zenoh endpoint of the driver's bus for progress telemetry; None = no telemetry


class StdWorker:
    """Augments demonstrations with STD in its own sim; one env per task, reused across episodes."""

    def __init__(self, store: RunStore, cfg: StdRunConfig, worker: str = "std0"):
        self.store, self.cfg, self.worker = store, cfg, worker
        self.envs: dict[str, TabletopEnv] = {}
        self.bus = open_bus(BusConfig.join(cfg.hub), enabled=cfg.hub is not None)

    def env(self, task: str) -> TabletopEnv:
        if task not in self.envs:
            self.envs[task] = TabletopEnv(task=task, image_size=self.cfg.image_size, camera=self.cfg.camera)
        return self.envs[task]

    def augment(self, index: int, record: dict) -> dict:
        """Augment the demonstration ``record`` (an index record) into shard ``index``; returns
        {"episode", "task", "trajectories", "successes", "samples"} (read back if already done)."""
        if self.store.is_done(STD, index):
            return summarize(self.store.read_jsonl(STD, index))
        env = self.env(record["task"])
        env.reset(seed=int(record["seed"]))
        start = env.get_state()
        ids = [int(a["action_id"]) for a in record["actions"]]
        std_cfg = dataclasses.replace(self.cfg.std, seed=self.cfg.std.seed + 7919 * int(record["episode"]))
        trajectories = augment_demonstration(env, start, ids, std_cfg)
        self.store.write_shard(STD_FRAMES, index, trajectories_npz(trajectories, self.cfg.image_size), "npz")
        npz = os.path.relpath(self.store.shard_path(STD_FRAMES, index, "npz"), self.store.root)
        records = trajectory_records(record, trajectories, npz, env.vocab)
        self.store.write_jsonl(STD, index, records)
        summary = summarize(records)
        self.bus.publish_json(telemetry_key(self.store.run_id, "std", self.worker, "progress"), summary)
        return summary

    def close(self) -> None:
        for env in self.envs.values():
            env.close()
        self.bus.close()


def trajectories_npz(trajectories: list[StdTrajectory], image_size: int) -> bytes:
    """images [N, H, W, 3] uint8, proprio [N, 13] float32, action_ids [N], commands [N, 7] float32 and
    timestamps [N] float64 (sim s) of all recorded samples in order (the layout of collect's npz)."""
    rows = [(s.rgb, s.proprio, s.action_id, s.command, s.time_s) for t in trajectories for s in t.samples]
    return frames_npz(rows, image_size)


def trajectory_records(demo: dict, trajectories: list[StdTrajectory], npz: str, vocab: Any) -> list[dict]:
    """One index record per augmented trajectory of ``demo``; rows count on through the shared npz."""
    records, row = [], 0
    for t in trajectories:
        actions = []
        recorded = [p for p in t.plan if p.record]  # samples follow these (fewer on early success)
        for s, p in zip(t.samples, recorded, strict=False):
            text = vocab[s.action_id].text
            actions.append(
                {
                    "row": row,
                    "action_id": s.action_id,
                    "supervision": text,
                    "action_text": text,
                    "kind": s.kind,
                    "segment": p.segment,
                }
            )
            row += 1
        records.append(
            {
                "episode": demo["episode"],
                "task": demo["task"],
                "seed": demo["seed"],
                "instruction": demo["instruction"],
                "source": "std",
                "mcap": None,
                "npz": npz,
                "steps": len(actions),
                "success": t.success,
                "actions": actions,
                "trajectory": t.index,
                "attempt": t.attempt,
                "executed": t.steps,
                "planned": len(t.plan),
            }
        )
    return records


def summarize(records: list[dict]) -> dict:
    """{"episode", "task", "trajectories", "successes", "samples"} of one shard's trajectory records."""
    first = records[0] if records else {}
    return {
        "episode": first.get("episode"),
        "task": first.get("task"),
        "trajectories": len(records),
        "successes": sum(bool(r["success"]) for r in records),
        "samples": sum(r["steps"] for r in records),
    }


StdWorkerActor = ray.remote(num_cpus=1, max_restarts=0)(StdWorker)


@dataclass
class StdReport:
    """What a run of the fleet did."""

    index_path: str  # <run>/std_index.jsonl
    fleet: FleetReport  # per-shard summaries, skipped shards, actor restarts
    # task -> trajectories, successes, samples (recorded steps of the successful trajectories)
    per_task: dict[str, dict] = field(default_factory=dict)


def run_std(
    index_path: str | os.PathLike, store: RunStore, cfg: StdRunConfig, actor_cls: Any = None, on_result=None
) -> StdReport:
    """Augment the demonstrations of the dataset index at ``index_path`` (only the successful ones
    unless ``cfg.only_success`` is False) over ``cfg.actors`` StdWorker actors (Ray must be
    initialized); shard i is the index's i-th record. ``actor_cls`` replaces ``StdWorkerActor`` (a
    ray.remote class with the same constructor and ``augment``)."""
    demos = read_index(index_path)
    cls = actor_cls or StdWorkerActor
    refs = [ray.put(d) for d in demos]  # each record once into the object store, passed by ref
    shards = [i for i, d in enumerate(demos) if d["success"] or not cfg.only_success]
    fleet = run_fleet(
        lambda slot: cls.remote(store, cfg, f"std{slot}"),
        "augment",
        shards,
        cfg.actors,
        is_done=lambda i: store.is_done(STD, i),
        args=lambda i: (i, refs[i]),
        on_result=on_result,
        progress="std",
    )
    per_task: dict[str, dict] = {}
    for record in store.iter_jsonl(STD):
        agg = per_task.setdefault(record["task"], {"trajectories": 0, "successes": 0, "samples": 0})
        agg["trajectories"] += 1
        agg["successes"] += bool(record["success"])
        agg["samples"] += record["steps"] if record["success"] else 0  # what load_dataset trains on
    return StdReport(write_index(store, STD, STD_INDEX), fleet, per_task)
