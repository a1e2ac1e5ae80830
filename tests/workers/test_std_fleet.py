"""The STD fleet on a real local Ray: every task's augmented trajectories succeed and pass the
demonstration's waypoints; shards are written exactly once, also when a worker is killed mid-run."""

import os
import socket
import time
from pathlib import Path

import numpy as np
import pytest
import ray

from ela.platform.bus import Bus, BusConfig
from ela.platform.store import RunStore
from ela.sim.cliprt.std import StdConfig, arrays_from_actions, constrained_waypoints, split_segments
from ela.sim.tasks import TASKS
from ela.workers.cliprt.collect import CollectConfig, collect_dataset, load_dataset, read_index
from ela.workers.cliprt.std import STD, STD_FRAMES, StdRunConfig, StdWorker, run_std

SIZE = 32  # px: the images matter for shapes here, not for the physics
WAYPOINT_TOL_M = 0.02  # an augmented trajectory passes a waypoint when its TCP comes this close
# Every task's augmented trajectories must all succeed on these demonstrations (one per task). Measured
# over 10 episodes per task (30 trajectories, sim/cliprt/std.py with each task's StdConstraints): open_drawer,
# open_trash_can and close_laptop 30/30, move_onto and hide_under_cup 28/30, slide_to 27/30, the others
# 30/30.


@pytest.fixture(scope="module")
def demos(ray_local, tmp_path_factory):
    """One scripted episode of every task (the dataset index path and its store's home)."""
    home = tmp_path_factory.mktemp("std")
    cfg = CollectConfig(tasks=list(TASKS), episodes=1, image_size=SIZE, actors=2)
    index, _ = collect_dataset(cfg, RunStore("demos", home=str(home)))
    return index, home


def _tcp(npz_path):
    return np.load(npz_path)["proprio"][:, 6:9]


def test_std_over_every_task_succeeds_and_passes_the_waypoints(demos):
    index, home = demos
    store = RunStore("std-all", home=str(home))
    report = run_std(index, store, StdRunConfig(image_size=SIZE, actors=2))
    demo_records = read_index(index)
    assert all(d["success"] for d in demo_records)
    assert sorted(report.per_task) == sorted(TASKS)
    failures, missed = {}, {}
    for demo, shard in zip(demo_records, range(len(demo_records)), strict=True):
        trajectories = store.read_jsonl(STD, shard)
        assert len(trajectories) == StdConfig().trajectories == 3
        demo_tcp = _tcp(os.path.join(os.path.dirname(index), demo["npz"]))
        ids = [a["action_id"] for a in demo["actions"]]
        gripper0 = 0.0 if demo["task"] == "place_on" else 1.0  # place_on starts holding its object
        deltas, gripper = arrays_from_actions(ids, initial_gripper=gripper0)
        # the paper's waypoints and those the task's constraints add (the plan's segments)
        waypoints = constrained_waypoints(deltas, gripper, TASKS[demo["task"]].std, gripper0)
        segments = split_segments(waypoints)
        std_tcp = _tcp(store.shard_path(STD_FRAMES, shard, "npz"))
        for t in trajectories:
            if not t["success"]:
                failures.setdefault(demo["task"], []).append(t["trajectory"])
            for seg, (w, _) in enumerate(segments):  # segment seg starts at waypoint state w
                rows = [a["row"] for a in t["actions"] if a["segment"] == seg]
                if w == 0 or not rows:  # the start state, or a segment after an early success
                    continue
                gap = float(np.min(np.linalg.norm(std_tcp[rows] - demo_tcp[w], axis=1)))
                if gap > WAYPOINT_TOL_M:
                    missed.setdefault(demo["task"], []).append((t["trajectory"], w, round(gap, 3)))
    assert not failures, f"augmented trajectories that did not succeed, per task: {failures}"
    assert not missed, f"waypoints not passed within {WAYPOINT_TOL_M} m (trajectory, state, gap m): {missed}"
    assert all(v["successes"] == v["trajectories"] == 3 for v in report.per_task.values()), report.per_task
    samples = load_dataset(report.index_path)
    assert len(samples) == sum(t["samples"] for t in report.per_task.values())
    assert samples[0]["image"].shape == (SIZE, SIZE, 3)


@ray.remote(num_cpus=1, max_restarts=0)
class DyingStdWorker(StdWorker):
    """A StdWorker that crashes once, mid-shard, on the episode ``die_on`` (a marker file says it did)."""

    def __init__(self, store, cfg, worker="std0", die_on=None, marker=None):
        super().__init__(store, cfg, worker)
        self.die_on, self.marker = die_on, marker

    def augment(self, index, record):
        if index == self.die_on and not os.path.exists(self.marker):
            open(self.marker, "w").close()
            os._exit(1)  # nothing of this shard written
        return super().augment(index, record)


def _dying(die_on, marker):
    class Factory:
        @staticmethod
        def remote(store, cfg, worker):
            return DyingStdWorker.remote(store, cfg, worker, die_on, marker)

    return Factory


def test_a_killed_std_worker_changes_nothing(demos, tmp_path):
    index, home = demos
    subset = tmp_path / "subset.jsonl"
    subset.write_text("".join(line + "\n" for line in Path(index).read_text().splitlines()[:3]))
    # the subset's npz paths are relative to the demos' run: point them there
    text = subset.read_text().replace('"npz": "frames/', f'"npz": "{os.path.dirname(index)}/frames/')
    subset.write_text(text)
    cfg = StdRunConfig(image_size=SIZE, actors=2)
    clean = RunStore("std-clean", home=str(tmp_path))
    run_std(subset, clean, cfg)
    faulty = RunStore("std-faulty", home=str(tmp_path))
    report = run_std(subset, faulty, cfg, actor_cls=_dying(1, str(tmp_path / "died")))
    assert report.fleet.restarts == 1 and (tmp_path / "died").exists()
    for stage in (STD, STD_FRAMES):
        strip = [(m["index"], m["bytes"], m["sha256"]) for m in clean.manifest(stage)]
        assert [(m["index"], m["bytes"], m["sha256"]) for m in faulty.manifest(stage)] == strip
    assert list(faulty.iter_jsonl(STD)) == list(clean.iter_jsonl(STD))
    assert clean.done_indices(STD) == [0, 1, 2]
    again = run_std(subset, faulty, cfg)  # a rerun skips every shard
    assert again.fleet.skipped == [0, 1, 2] and not again.fleet.results


def test_progress_is_published_on_the_bus(demos, tmp_path):
    index, _ = demos
    records = read_index(index)[:4]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        hub = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    got = []
    with Bus(BusConfig(listen=[hub])) as bus:
        sub = bus.subscribe("ela/std-bus/std/*/progress", lambda m: got.append(m.json()))
        worker = StdWorker(RunStore("std-bus", home=str(tmp_path)), StdRunConfig(image_size=SIZE, hub=hub))
        summaries = {}
        for shard, record in enumerate(records):  # a session may drop what it sends before it has joined
            summaries[shard] = worker.augment(shard, record)
            if got:
                break
        time.sleep(0.5)
        worker.close()
        sub.close()
    assert got, "no progress message arrived"
    by_episode = {s["episode"]: s for s in summaries.values()}
    for message in got:
        assert message == by_episode[message["episode"]]
        assert message["trajectories"] == 3 and message["samples"] > 0
