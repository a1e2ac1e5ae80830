"""``ela collect``: scripted CLIP-RT collection over Ray into MCAP episodes and a dataset index, then STD.

The tasks' scripted teleoperators speak each supervision, the translator reads it, the arm executes
it (the code path of ``ela teleop``); one Ray task per (task, episode), exactly once in the run
store, so the same ``--run-id`` resumes an interrupted collection. Prints the dataset sizes per task:
human-style steps, and steps after STD (the paper's 911 / 9,841 and 1,276 / 11,578 instances).
"""

from __future__ import annotations

import argparse
import dataclasses

from ela.platform.cluster import connect
from ela.platform.store import RunStore, new_run_id
from ela.sim.cliprt.std import StdConfig
from ela.sim.tasks import TASKS
from ela.sim.world.scene_spec import OBSERVATION_CAMERAS
from ela.workers.cliprt.collect import CollectConfig, collect_dataset, read_index
from ela.workers.cliprt.std import StdRunConfig, run_std


def configure(parser: argparse.ArgumentParser) -> None:
    d = CollectConfig()
    parser.add_argument("--tasks", default="all", help="comma-separated task names, or 'all'")
    parser.add_argument("--episodes", type=int, default=d.episodes, help="episodes per task (paper: 10)")
    parser.add_argument("--seed", type=int, default=d.seed, help="base scene seed")
    parser.add_argument("--image-size", type=int, default=d.image_size, help="px of the square frames")
    parser.add_argument(
        "--camera", choices=list(OBSERVATION_CAMERAS), default=d.camera, help="the frames' camera"
    )
    parser.add_argument(
        "--translator", choices=["rules", "llm"], default=d.translator, help="supervision reader"
    )
    parser.add_argument(
        "--llm-base-url", default=d.llm.base_url, help="OpenAI-compatible root (--translator llm)"
    )
    parser.add_argument(
        "--llm-model", default=d.llm.model, help="the request's model field (--translator llm)"
    )
    parser.add_argument("--paraphrase", action="store_true", help="speak paraphrases, not canonical texts")
    parser.add_argument("--actors", type=int, default=d.actors, help="Ray actors (collection and STD)")
    parser.add_argument(
        "--std-trajectories",
        type=int,
        default=StdConfig().trajectories,
        help="STD trajectories per episode (0: no STD)",
    )
    parser.add_argument("--run-id", default=None, help="run directory under <ELA_HOME>/runs (resumes it)")


def run(args: argparse.Namespace) -> int:
    tasks = list(TASKS) if args.tasks == "all" else [t.strip() for t in args.tasks.split(",") if t.strip()]
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        raise SystemExit(f"--tasks: unknown {unknown}; known: {', '.join(TASKS)}")
    cfg = CollectConfig(
        tasks=tasks,
        episodes=args.episodes,
        seed=args.seed,
        image_size=args.image_size,
        camera=args.camera,
        translator=args.translator,
        llm=dataclasses.replace(CollectConfig().llm, base_url=args.llm_base_url, model=args.llm_model),
        paraphrase=args.paraphrase,
        actors=args.actors,
    )
    store = RunStore(args.run_id or new_run_id())
    connect(local_ok=True, num_cpus=max(2, args.actors), log_to_driver=False)
    print(f"run {store.run_id}: {len(tasks)} tasks x {cfg.episodes} episodes -> {store.root}", flush=True)
    index, report = collect_dataset(cfg, store)  # a progress bar on stderr
    print(f"dataset index: {index} ({len(report.skipped)} episodes were already done)")
    rows = {t: {"episodes": 0, "success": 0, "steps": 0} for t in tasks}
    for r in read_index(index):
        row = rows[r["task"]]
        row["episodes"] += 1
        row["success"] += bool(r["success"])
        row["steps"] += r["steps"] if r["success"] else 0
    per_task = {}
    if args.std_trajectories > 0:
        std_cfg = StdRunConfig(
            std=dataclasses.replace(StdConfig(), trajectories=args.std_trajectories),
            image_size=args.image_size,
            camera=args.camera,
            actors=args.actors,
        )
        std = run_std(index, store, std_cfg)
        per_task = std.per_task
        print(f"STD index: {std.index_path}")
    print_sizes(rows, per_task)
    return 0


def print_sizes(rows: dict[str, dict], std: dict[str, dict]) -> None:
    """The per-task table: successful / collected episodes, their steps (human-style instances),
    successful / run STD trajectories, their recorded steps, and the total: what load_dataset trains on."""
    print(f"{'task':<16}{'episodes':>10}{'steps':>8}{'std traj':>10}{'std steps':>11}{'total':>8}")
    total = {"steps": 0, "std": 0}
    for task, row in rows.items():
        s = std.get(task, {"trajectories": 0, "successes": 0, "samples": 0})
        print(
            f"{task:<16}{row['success']:>5}/{row['episodes']:<4}{row['steps']:>8}"
            f"{s['successes']:>6}/{s['trajectories']:<3}{s['samples']:>11}{row['steps'] + s['samples']:>8}"
        )
        total["steps"] += row["steps"]
        total["std"] += s["samples"]
    for family in ("common", "novel"):
        names = [t for t in rows if TASKS[t].family == family]
        human = sum(rows[t]["steps"] for t in names)
        aug = sum(std.get(t, {}).get("samples", 0) for t in names)
        print(
            f"{family + ' (' + str(len(names)) + ')':<16}{'':>10}{human:>8}{'':>10}{aug:>11}{human + aug:>8}"
        )
    print(
        f"{'all':<16}{'':>10}{total['steps']:>8}{'':>10}{total['std']:>11}{total['steps'] + total['std']:>8}"
    )
    print("paper (§5.4.3): 911 human-style / 9,841 with STD (Common), 1,276 / 11,578 (Novel)")
