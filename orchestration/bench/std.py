"""``ela bench std``: STD augmented instances per second with 1 and 2 StdWorker actors, and where the
time goes (rendering, physics, IK).

Demonstrations are collected once (scripted, in this process); then the same STD run goes through
``run_std`` with 1 and with 2 workers, each into a fresh run store. Inside each worker the renderer
(``Renderer.render``), the physics loop (``Arm._execute``: mj_step until the arm settles) and the IK
solve (``solve_ik``) are wrapped with ``time.perf_counter`` timers; nothing in sim/ is edited.
Printed beside the 2-vs-1 ratio: the machine's own 2-process scaling of a CPU-bound loop in the same
run, the ceiling on a shared or loaded machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict

import ray

from ela.platform.cluster import connect
from ela.platform.store import RunStore
from ela.sim.tasks import TASKS
from ela.workers.cliprt.collect import EPISODES, INDEX, CollectConfig, Collector, write_index
from ela.workers.cliprt.std import StdRunConfig, StdWorker, run_std

PARTS = ("render", "physics", "ik")


def _install_timers(totals: dict[str, float]) -> None:
    """Wrap the renderer, the physics loop and the IK solve of this process with perf_counter timers."""
    import ela.sim.world.arm as arm
    import ela.sim.world.render as render

    def timed(fn, part):
        def wrapper(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                totals[part] += time.perf_counter() - t0

        wrapper.__wrapped__ = fn
        return wrapper

    if not hasattr(render.Renderer.render, "__wrapped__"):
        render.Renderer.render = timed(render.Renderer.render, "render")
        arm.Arm._execute = timed(arm.Arm._execute, "physics")
        arm.solve_ik = timed(arm.solve_ik, "ik")  # Arm.apply looks it up in the module at call time


@ray.remote(num_cpus=1, max_restarts=0)
class TimedStdWorker(StdWorker):
    """A StdWorker that also returns the seconds its shard spent in render, physics, IK and in all."""

    def __init__(self, store, cfg, worker="std0"):
        super().__init__(store, cfg, worker)
        self.totals: dict[str, float] = defaultdict(float)
        _install_timers(self.totals)

    def augment(self, index, record):
        before = dict(self.totals)
        t0 = time.perf_counter()
        summary = super().augment(index, record)
        summary["seconds"] = {p: self.totals[p] - before.get(p, 0.0) for p in PARTS}
        summary["seconds"]["all"] = time.perf_counter() - t0
        summary["worker"] = self.worker
        return summary


def _spin(n: int) -> float:
    t0, x = time.perf_counter(), 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def cpu_scaling(n: int = 20_000_000) -> float:
    """The machine's own 2-vs-1 process scaling of a pure-Python loop right now (2.0 = two free cores):
    the ceiling for any 2-worker speed-up measured beside it."""
    import multiprocessing as mp

    one = _spin(n)
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_spin, [1000, 1000])  # start both processes before timing
        t0 = time.perf_counter()
        pool.map(_spin, [n, n])
        two = time.perf_counter() - t0
    return 2 * one / two


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--tasks",
        default="pick_up,push_to,knock_over,stamp_next_to",
        help="comma-separated tasks whose demonstrations are augmented",
    )
    parser.add_argument("--episodes", type=int, default=3, help="demonstrations per task")
    parser.add_argument("--image-size", type=int, default=128, help="px of the square frames")
    parser.add_argument("--repeats", type=int, default=2, help="alternating 1- and 2-worker runs; best kept")
    parser.add_argument("--trajectories", type=int, default=3, help="STD trajectories per demonstration")


def _demos(home: str, tasks: list[str], episodes: int, image_size: int) -> str:
    store = RunStore("bench-std-demos", home=home)
    collector = Collector(store, CollectConfig(tasks=tasks, episodes=episodes, image_size=image_size))
    for index in range(len(tasks) * episodes):
        collector.collect(index)
    return write_index(store, EPISODES, INDEX)


def _measure(index: str, home: str, actors: int, cfg: StdRunConfig, repeat: int = 0) -> dict:
    store = RunStore(f"bench-std-{actors}-{repeat}", home=home)
    cfg = StdRunConfig(std=cfg.std, image_size=cfg.image_size, actors=actors)
    t0 = time.perf_counter()
    report = run_std(index, store, cfg, actor_cls=TimedStdWorker)
    wall = time.perf_counter() - t0
    results = report.fleet.results.values()
    seconds = {p: sum(r["seconds"][p] for r in results) for p in (*PARTS, "all")}
    samples = sum(r["samples"] for r in results)
    busy: dict[str, float] = defaultdict(float)  # seconds each worker spent augmenting (no start-up)
    for r in results:
        busy[r["worker"]] += r["seconds"]["all"]
    return {
        "actors": actors,
        "wall_s": wall,
        "samples": samples,
        "rate": samples / wall,
        "busy_rate": samples / max(busy.values()),
        "seconds": seconds,
    }


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from ela.sim.cliprt.std import StdConfig

    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        raise SystemExit(f"--tasks: unknown {unknown}; known: {', '.join(TASKS)}")
    connect(local_ok=True, num_cpus=2, log_to_driver=False)
    cfg = StdRunConfig(
        std=dataclasses.replace(StdConfig(), trajectories=args.trajectories), image_size=args.image_size
    )
    with tempfile.TemporaryDirectory(prefix="ela-bench-std-") as home:
        index = _demos(home, tasks, args.episodes, args.image_size)
        print(
            f"{len(tasks) * args.episodes} demonstrations of {', '.join(tasks)}, "
            f"{args.trajectories} STD trajectories each, {args.image_size} px"
        )
        runs = [_measure(index, home, actors, cfg, r) for r in range(args.repeats) for actors in (1, 2)]
    best = {n: max((m for m in runs if m["actors"] == n), key=lambda m: m["rate"]) for n in (1, 2)}
    one, two = best[1], best[2]
    for m in runs:
        print(
            f"{m['actors']} worker(s): {m['samples']} augmented instances in {m['wall_s']:.1f} s = "
            f"{m['rate']:.1f} instances/s end to end (actor start-up included), "
            f"{m['busy_rate']:.1f}/s over the busiest worker's augment time"
        )
    print(
        f"scaling 2 vs 1 workers (best of {args.repeats}): {two['rate'] / one['rate']:.2f}x end to end, "
        f"{two['busy_rate'] / one['busy_rate']:.2f}x in augment time (goal >= 1.7x on two cores)"
    )
    print(f"baseline: this machine's 2-process scaling of a CPU-bound loop now: {cpu_scaling():.2f}x")
    s = one["seconds"]
    rest = s["all"] - s["render"] - s["physics"] - s["ik"]
    shares = ", ".join(f"{p} {100 * s[p] / s['all']:.0f}%" for p in PARTS)
    print(f"time in one worker's augment: {shares}, other {100 * rest / s['all']:.0f}% (of {s['all']:.1f} s)")
    return 0
