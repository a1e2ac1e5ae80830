"""``ela export lerobot RUN_DIR --out DIR``: a collected CLIP-RT dataset as a LeRobotDataset v3.0.

RUN_DIR is a run of ``ela collect`` (its ``dataset.jsonl`` and, after STD, ``std_index.jsonl``) or one
index file. Every episode (by default the successful ones, as training reads them; ``--all`` keeps
the rest) becomes a LeRobot episode whose task is its language instruction, with per frame:

    observation.images.<camera>  the frame the step was taken from (video, or PNG with --images png)
    observation.state            [13] proprioception: 6 joint angles (rad), TCP x, y, z (m), roll,
                                 pitch, yaw from home (deg), gripper opening
    action                       [7] the executed command: dx, dy, dz (m), droll, dpitch, dyaw (deg),
                                 gripper (1 open, 0 closed, as commanded after the step)
    action_id                    the language action the step counts as (sim/cliprt/data/actions.yaml)
    language_action              the supervision spoken for the step (the CLIP-RT training text)
    sim_time                     sim time (s) of the observation; ``timestamp`` is frame_index / fps

Each episode's row in meta/episodes also says its ela ``task``, ``source`` (scripted, teleop, std),
scene ``seed``, ``success`` and, for STD, the ``trajectory``. ``--fps`` sets the dataset's rate (by
default the median step of the recorded sim times, rounded). The frames' npz need the ``commands``
and ``timestamps`` that ``ela collect`` writes; older runs are refused, naming the file.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ela.platform.lerobot_format import Feature, LeRobotWriter
from ela.platform.progress import Progress
from ela.sim.cliprt.actions import COMMAND_NAMES
from ela.sim.world.arm import ARM_JOINTS
from ela.workers.cliprt.collect import INDEX, read_index

STD_INDEX = "std_index.jsonl"  # workers/cliprt/std.py's index (not imported: that module imports Ray)
STATE_NAMES = [*ARM_JOINTS, "tcp_x", "tcp_y", "tcp_z", "roll", "pitch", "yaw", "gripper"]
FEATURES = {
    "observation.state": Feature("float32", (13,), STATE_NAMES),
    "action": Feature("float32", (7,), list(COMMAND_NAMES)),
    "action_id": Feature("int64", (1,)),
    "language_action": Feature("string", (1,)),
    "sim_time": Feature("float64", (1,)),
}


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="format", metavar="FORMAT", required=True)
    lerobot = sub.add_parser("lerobot", help="LeRobotDataset v3.0 (parquet + video), what LeRobot trains on")
    lerobot.add_argument("run_dir", help="a run of `ela collect` (or one of its dataset index files)")
    lerobot.add_argument("--out", required=True, help="the new dataset folder (must not exist or be empty)")
    lerobot.add_argument("--fps", type=int, default=0, help="frames per second (0: the recorded median step)")
    lerobot.add_argument(
        "--images", choices=["video", "png"], default="video", help="AV1 video files or PNG in the parquet"
    )
    lerobot.add_argument("--sources", default="scripted,teleop,std", help="which episode sources to export")
    lerobot.add_argument("--all", action="store_true", help="also the unsuccessful episodes")


def index_files(run_dir: Path) -> list[Path]:
    """The dataset indexes of ``run_dir`` (or ``run_dir`` itself if it is an index file)."""
    if run_dir.is_file():
        return [run_dir]
    if not run_dir.is_dir():
        raise SystemExit(f"{run_dir}: no such run directory or index file")
    found = [run_dir / name for name in (INDEX, STD_INDEX) if (run_dir / name).is_file()]
    if not found:
        raise SystemExit(f"{run_dir}: no {INDEX} or {STD_INDEX} (is it a run of `ela collect`?)")
    return found


def episodes_of(indexes: list[Path], sources: set[str], everything: bool) -> list[tuple[Path, dict]]:
    """(index file, record) of every episode to export, in index order."""
    chosen = []
    for index in indexes:
        for record in read_index(index):
            if record.get("source", "scripted") in sources and (everything or record["success"]):
                chosen.append((index, record))
    return chosen


def load_frames(index: Path, record: dict, cache: dict) -> dict[str, np.ndarray]:
    """The episode's rows of its npz: images, proprio, action_ids, commands, timestamps."""
    npz = (index.parent / record["npz"]).resolve()
    if npz not in cache:
        if not npz.is_file():
            raise SystemExit(
                f"{index}: episode {record['episode']} lists {record['npz']!r}, but {npz} does not exist"
            )
        with np.load(npz) as data:
            missing = {"commands", "timestamps"} - set(data.files)
            if missing:
                raise SystemExit(
                    f"{npz}: no {', '.join(sorted(missing))} (collected by an older ela); collect it again "
                    "with `ela collect` to export it"
                )
            cache.clear()  # STD trajectories of one episode share an npz and come in a row
            cache[npz] = {k: data[k] for k in data.files}
    rows = [a["row"] for a in record["actions"]]
    return {k: v[rows] for k, v in cache[npz].items()}


def median_fps(chosen: list[tuple[Path, dict]]) -> int:
    """The rate of the median recorded step of the episodes, rounded (at least 1 frame per second);
    reads only their timestamps."""
    times = []
    for index, record in chosen:
        with np.load((index.parent / record["npz"]).resolve()) as data:
            times.append(data["timestamps"][[a["row"] for a in record["actions"]]])
    steps = np.concatenate([np.diff(t) for t in times if len(t) > 1] or [[]])
    steps = steps[np.isfinite(steps) & (steps > 0)]
    return max(1, int(round(1.0 / float(np.median(steps))))) if len(steps) else 1


def run(args: argparse.Namespace) -> int:
    sources = {s.strip() for s in args.sources.split(",") if s.strip()}
    unknown = sources - {"scripted", "teleop", "std"}
    if unknown:
        raise SystemExit(f"--sources: unknown {sorted(unknown)}; known: scripted, teleop, std")
    out = Path(args.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SystemExit(f"--out {out}: not empty; the export writes a new folder")
    chosen = episodes_of(index_files(Path(args.run_dir)), sources, args.all)
    if not chosen:
        raise SystemExit(f"{args.run_dir}: no episodes to export (sources {sorted(sources)}, all={args.all})")
    cameras = {r.get("camera", "front") for _, r in chosen}
    if len(cameras) != 1:
        raise SystemExit(
            f"{args.run_dir}: episodes from several cameras {sorted(cameras)}; export one run at a time"
        )
    camera_key = f"observation.images.{cameras.pop()}"
    cache: dict = {}
    first = load_frames(*chosen[0], cache)
    height, width = first["images"].shape[1:3]
    fps = args.fps or median_fps(chosen[:20])
    writer = LeRobotWriter(
        args.out,
        fps,
        FEATURES,
        {camera_key: (height, width)},
        robot_type="ela_arm",
        video=args.images == "video",
    )
    with Progress(len(chosen), "export lerobot", "episodes") as progress:
        for index, record in chosen:
            frames = load_frames(index, record, cache)
            writer.add_episode(
                record["instruction"],
                {
                    "observation.state": frames["proprio"],
                    "action": frames["commands"],
                    "action_id": frames["action_ids"],
                    "language_action": np.array([a["supervision"] for a in record["actions"]]),
                    "sim_time": frames["timestamps"],
                },
                {camera_key: frames["images"]},
                {
                    "ela/task": record["task"],
                    "ela/source": record.get("source", "scripted"),
                    "ela/seed": int(record["seed"]),
                    "ela/success": bool(record["success"]),
                    "ela/trajectory": int(record.get("trajectory", -1)),
                },
            )
            progress.update()
    info = writer.finalize()
    print(
        f"[export] {info['total_episodes']} episodes, {info['total_frames']} frames, "
        f"{info['total_tasks']} tasks at {fps} fps -> {args.out} (LeRobotDataset {info['codebase_version']})"
    )
    return 0
