"""``ela teleop`` driven through stdin in a subprocess: the saved episode, the undo, the MCAP log."""

import json
import os
import subprocess
import sys

import numpy as np

from ela.platform.recorder import read_messages
from ela.workers.cliprt.collect import load_dataset

LINES = ["move arm left by 5cm", "undo", "sing a song", "raise arm up by 10cm", "done"]


def _teleop(out, lines, *extra):
    env = {**os.environ, "MUJOCO_GL": "egl", "ELA_HOME": str(out.parent / "home")}
    cmd = [
        sys.executable,
        "-m",
        "ela.orchestration.cli",
        "teleop",
        "--task",
        "pick_up",
        "--seed",
        "2",
        "--out",
        str(out),
        "--image-size",
        "32",
        "--inline",
        "off",
        *extra,
    ]
    return subprocess.run(
        cmd, input="\n".join(lines) + "\n", capture_output=True, text=True, env=env, timeout=300
    )


def test_a_session_with_an_undo_saves_the_kept_steps(tmp_path):
    out = tmp_path / "teleop"
    proc = _teleop(out, LINES)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "undone: back at step 0" in proc.stdout
    assert (
        "could not execute 'sing a song'" in proc.stdout
    )  # an irrelevant line moves nothing, records nothing
    records = [json.loads(line) for line in (out / "index.jsonl").read_text().splitlines()]
    assert len(records) == 1
    record = records[0]
    assert record["task"] == "pick_up" and record["seed"] == 2 and record["source"] == "teleop"
    assert record["steps"] == 1  # the undo removed the first step
    assert [a["supervision"] for a in record["actions"]] == ["raise arm up by 10cm"]
    assert record["actions"][0]["action_text"] == "raise arm up by 10cm"
    frames = np.load(out / record["npz"])
    assert frames["images"].shape == (1, 32, 32, 3)
    assert (out / "episode-00000" / "step-000.png").is_file() and (
        out / "episode-00000" / "step-001.png"
    ).is_file()
    # the MCAP logs the whole session: two actions executed, one undo event
    messages = list(read_messages(out / record["mcap"]))
    actions = [m.data for m in messages if m.topic.endswith("/action")]
    assert [a["text"] for a in actions] == ["move arm to the left by 5cm", "raise arm up by 10cm"]
    assert [m.data["event"] for m in messages if m.topic.endswith("/episode")] == ["reset", "undo"]
    poses = [m.data["pos"] for m in messages if m.topic.endswith("/ee_pose")]
    start, left, up = (np.array(p) for p in poses)
    assert abs((left - start)[1] - 0.05) < 0.01  # moved 5 cm left (+y) ...
    assert abs((up - start)[2] - 0.10) < 0.01 and abs((up - start)[1]) < 0.01  # ... undone, then 10 cm up
    # the kept step was taken from the start state again
    start_proprio = [m.data["proprio_before"] for m in messages if m.topic.endswith("/supervision")]
    np.testing.assert_allclose(frames["proprio"][0], start_proprio[1], atol=1e-6)
    np.testing.assert_allclose(start_proprio[0], start_proprio[1], atol=1e-4)
    assert load_dataset(out / "index.jsonl") == []  # unsuccessful: not training data by default
    samples = load_dataset(out / "index.jsonl", only_success=False)
    assert [s["action_id"] for s in samples] == [record["actions"][0]["action_id"]]
    assert samples[0]["instruction"] == record["instruction"]


def test_quit_saves_nothing_and_a_second_episode_gets_the_next_id(tmp_path):
    out = tmp_path / "teleop"
    proc = _teleop(out, ["move arm forward by 10cm", "quit"])
    assert proc.returncode == 0 and not (out / "index.jsonl").exists()
    proc = _teleop(out, ["close the gripper", "done"])
    assert proc.returncode == 0, proc.stderr
    proc = _teleop(out, ["open the gripper", "done"])
    records = [json.loads(line) for line in (out / "index.jsonl").read_text().splitlines()]
    assert [r["episode"] for r in records] == [1, 2]  # episode 0 was quit (its MCAP stays as a log)
    assert [r["actions"][0]["action_text"] for r in records] == ["close gripper", "open gripper"]


def test_foxglove_port_serves_the_session_live(tmp_path):
    proc = _teleop(tmp_path / "teleop", ["quit"], "--foxglove-port", "0")
    assert proc.returncode == 0, proc.stderr
    line = next(x for x in proc.stdout.splitlines() if x.startswith("Foxglove: open ws://127.0.0.1:"))
    assert int(line.split(":")[3].split()[0]) > 0  # the free port the server got
