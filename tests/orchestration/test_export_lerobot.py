"""`ela export lerobot`: a real collection (MuJoCo, Ray, STD) read back by LeRobot's own LeRobotDataset."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ela.orchestration.cli import main
from ela.platform.store import RunStore
from ela.sim.cliprt.std import StdConfig
from ela.workers.cliprt.collect import CollectConfig, collect_dataset, read_index
from ela.workers.cliprt.std import StdRunConfig, run_std

SIZE = 64  # px: the AV1 encoder's frames stay above its minimum size
LEROBOT_ENV = Path(sys.prefix) / "lerobot-check"  # ./dev setup: lerobot 0.4.x without its torch pins
LOADER = Path(__file__).parent / "lerobot_load.py"


@pytest.fixture(scope="module")
def run_dir(ray_local, tmp_path_factory) -> Path:
    """Two scripted episodes and one STD trajectory of each, in one run directory."""
    store = RunStore("export", home=str(tmp_path_factory.mktemp("export")))
    index, _ = collect_dataset(
        CollectConfig(tasks=["point_to", "close_laptop"], episodes=1, image_size=SIZE, actors=2), store
    )
    run_std(index, store, StdRunConfig(std=StdConfig(trajectories=1), image_size=SIZE, actors=2))
    return Path(store.root)


def _steps(run_dir: Path, index: str) -> list[tuple[dict, dict]]:
    """(record, its npz rows) of every successful episode of an index, in order."""
    out = []
    for record in read_index(run_dir / index):
        if record["success"]:
            data = np.load(run_dir / record["npz"])
            rows = [a["row"] for a in record["actions"]]
            out.append((record, {k: data[k][rows] for k in data.files}))
    return out


def _load_with_lerobot(dataset: Path, out: Path) -> dict:
    if not (LEROBOT_ENV / "lerobot").is_dir():
        pytest.fail(f"{LEROBOT_ENV}: LeRobot is not installed beside the venv; run ./dev setup")
    env = {**os.environ, "PYTHONPATH": str(LEROBOT_ENV), "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(
        [sys.executable, str(LOADER), str(dataset), str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_collected_shards_carry_the_command_and_the_sim_time(run_dir):
    for index in ("dataset.jsonl", "std_index.jsonl"):
        for record, frames in _steps(run_dir, index):
            assert frames["commands"].shape == (record["steps"], 7)
            assert set(np.unique(frames["commands"][:, 6])) <= {0.0, 1.0}  # absolute gripper, never "keep"
            t = frames["timestamps"]
            assert np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)  # the sim clock, one observation apart
    (record, frames), *_ = _steps(run_dir, "dataset.jsonl")
    gripper_steps = [i for i, a in enumerate(record["actions"]) if "gripper" in a["action_text"]]
    motion = [i for i in range(record["steps"]) if i not in gripper_steps]
    assert np.abs(frames["commands"][motion, :6]).sum(1).min() > 0  # every motion step moved something


@pytest.mark.parametrize("images", ["png", "video"])
def test_lerobot_reads_the_export_frame_for_frame(run_dir, tmp_path, images):
    out = tmp_path / f"lerobot-{images}"
    assert main(["export", "lerobot", str(run_dir), "--out", str(out), f"images={images}"]) == 0
    info = json.loads((out / "meta" / "info.json").read_text())
    steps = _steps(run_dir, "dataset.jsonl") + _steps(run_dir, "std_index.jsonl")
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == len(steps) == 4
    summary = _load_with_lerobot(out, tmp_path / "items.npz")
    assert summary["len"] == summary["total_frames"] == sum(r["steps"] for r, _ in steps)
    assert summary["episodes_sources"] == ["scripted", "scripted", "std", "std"]
    assert summary["video_keys"] == (["observation.images.front"] if images == "video" else [])
    assert {"observation.state", "action", "observation.images.front"} <= set(summary["stats_keys"])
    items = np.load(tmp_path / "items.npz")
    expected = {
        k: np.concatenate([f[k] for _, f in steps]) for k in ("images", "proprio", "commands", "action_ids")
    }
    np.testing.assert_allclose(items["state"], expected["proprio"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(items["action"], expected["commands"], rtol=0, atol=1e-6)
    assert items["action_id"].tolist() == expected["action_ids"].tolist()
    assert items["task"].tolist() == [r["instruction"] for r, _ in steps for _ in range(r["steps"])]
    assert items["language_action"].tolist() == [a["supervision"] for r, _ in steps for a in r["actions"]]
    assert items["frame_index"].tolist() == [i for r, _ in steps for i in range(r["steps"])]
    np.testing.assert_allclose(items["timestamp"], items["frame_index"] / info["fps"], atol=1e-6)
    frames = expected["images"].transpose(0, 3, 1, 2).astype(int)
    got = items["images"].astype(int)
    if images == "png":
        assert np.array_equal(got, frames)  # lossless
    else:  # AV1 at LeRobot's crf 30: close to its own frame; where nearer another, that one looks the same
        distance = np.abs(got[:, None] - frames[None]).mean(axis=(2, 3, 4))  # decoded i vs recorded j
        between = np.abs(frames[:, None] - frames[None]).mean(axis=(2, 3, 4))  # recorded i vs recorded j
        own = np.diag(distance)
        assert own.mean() < 8
        nearest = distance.argmin(axis=1)  # an STD frame may repeat a demonstration's, a step change nothing
        assert np.all(between[np.arange(len(frames)), nearest] <= 2 * own)


def test_export_refuses_what_it_cannot_write(run_dir, tmp_path):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "file").write_text("x")
    with pytest.raises(SystemExit, match="taken: not empty"):
        main(["export", "lerobot", str(run_dir), "--out", str(out)])
    with pytest.raises(SystemExit, match="no dataset.jsonl or std_index.jsonl"):
        main(["export", "lerobot", str(tmp_path), "--out", str(tmp_path / "new")])
    with pytest.raises(SystemExit, match="unknown \\['demos'\\]"):
        main(["export", "lerobot", str(run_dir), "--out", str(tmp_path / "new"), "sources=demos"])
    old = tmp_path / "old"  # a run collected before the shards had commands and timestamps
    old.mkdir()
    record = read_index(run_dir / "dataset.jsonl")[0]
    data = np.load(run_dir / record["npz"])
    np.savez(
        old / "frames.npz", images=data["images"], proprio=data["proprio"], action_ids=data["action_ids"]
    )
    (old / "dataset.jsonl").write_text(json.dumps({**record, "npz": "frames.npz"}) + "\n")
    with pytest.raises(SystemExit, match="frames.npz: no commands, timestamps .*collect it again"):
        main(["export", "lerobot", str(old), "--out", str(tmp_path / "new")])
