"""Scripted collection on a real local Ray: MCAP episodes, npz frames, the dataset index, load_dataset."""

import re

import numpy as np
import pytest

from ela.platform.recorder import read_messages
from ela.platform.store import RunStore
from ela.sim.cliprt.translate import RuleTranslator
from ela.sim.env import TabletopEnv, teleop_episode
from ela.workers.cliprt.collect import (
    EPISODES,
    CollectConfig,
    collect_dataset,
    load_dataset,
    read_index,
    scripted_episode,
)


def test_the_translator_path_reproduces_the_scripted_teleoperator():
    """supervision text -> rules -> command -> env gives the same actions as stepping the ids directly."""
    env = TabletopEnv(task="pick_up", image_size=32)
    episode = scripted_episode(env, RuleTranslator(), seed=3)
    direct, success = teleop_episode(env, seed=3)
    env.close()
    assert [s.action_id for s in episode.steps] == [s["supervision"] for s in direct]
    assert episode.success and success
    assert all(len(s.command) == 8 for s in episode.steps)
    assert episode.steps[0].supervision == episode.steps[0].action_text  # canonical text, no paraphrase


def test_collect_writes_episodes_once_and_load_dataset_reads_them(ray_local, tmp_path):
    cfg = CollectConfig(tasks=["point_to", "close_laptop"], episodes=2, image_size=32, actors=2)
    store = RunStore("collect-a", home=str(tmp_path))
    index, report = collect_dataset(cfg, store)
    assert sorted(report.results) == [0, 1, 2, 3] and report.restarts == 0
    records = read_index(index)
    assert [(r["task"], r["episode"]) for r in records] == [
        ("point_to", 0),
        ("point_to", 1),
        ("close_laptop", 2),
        ("close_laptop", 3),
    ]
    assert [r["seed"] for r in records] == [0, 1, 11000, 11001]
    assert all(r["success"] for r in records) and {r["camera"] for r in records} == {"front"}
    for r in records:
        frames = np.load(tmp_path / "runs" / "collect-a" / r["npz"])
        assert frames["images"].shape == (r["steps"], 32, 32, 3)
        assert frames["action_ids"].tolist() == [a["action_id"] for a in r["actions"]]
        messages = list(read_messages(tmp_path / "runs" / "collect-a" / r["mcap"]))
        sup = [m.data for m in messages if m.topic.endswith("/supervision")]
        assert [m["action_id"] for m in sup] == frames["action_ids"].tolist()
        assert [m["supervision"] for m in sup] == [a["supervision"] for a in r["actions"]]
        assert sum(m.topic.endswith("/frame") for m in messages) == r["steps"] + 1  # reset frame + each step
        assert sum(m.topic.endswith("/joint_state") for m in messages) == r["steps"] + 1
    samples = load_dataset(index)
    assert len(samples) == sum(r["steps"] for r in records)
    first = samples[0]
    assert first["image"].shape == (32, 32, 3) and first["task"] == "point_to"
    assert first["action_id"] == records[0]["actions"][0]["action_id"]
    assert first["instruction"] == records[0]["instruction"]
    refs = load_dataset(index, images="ref")
    assert refs[0]["image"].endswith("shard-00000.npz#0")
    again, report2 = collect_dataset(cfg, store)  # exactly once: a rerun finds every shard done
    assert report2.skipped == [0, 1, 2, 3] and not report2.results
    assert read_index(again) == records
    assert len(store.manifest(EPISODES)) == 4


def test_load_dataset_names_a_missing_episode_file(ray_local, tmp_path):
    cfg = CollectConfig(tasks=["point_to"], episodes=1, image_size=32, actors=1)
    store = RunStore("collect-b", home=str(tmp_path))
    index, _ = collect_dataset(cfg, store)
    npz = tmp_path / "runs" / "collect-b" / read_index(index)[0]["npz"]
    npz.unlink()
    with pytest.raises(FileNotFoundError, match=r"episode 0 \(point_to\).*shard-00000.npz"):
        load_dataset(index)


def test_ela_collect_prints_the_sizes_per_task(ray_local, ela_home, capsys):
    import argparse

    from ela.orchestration.cliprt import collect as collect_cmd

    parser = argparse.ArgumentParser()
    collect_cmd.configure(parser)
    args = parser.parse_args(
        [
            "--tasks",
            "point_to",
            "--episodes",
            "1",
            "--image-size",
            "32",
            "--std-trajectories",
            "1",
            "--run-id",
            "cmd",
        ]
    )
    assert collect_cmd.run(args) == 0
    out = capsys.readouterr().out
    records = read_index(ela_home / "runs" / "cmd" / "dataset.jsonl")
    std = read_index(ela_home / "runs" / "cmd" / "std_index.jsonl")
    assert len(records) == 1 and len(std) == 1 and std[0]["source"] == "std"
    row = next(line for line in out.splitlines() if line.startswith("point_to"))
    std_steps = std[0]["steps"] if std[0]["success"] else 0  # the table counts what load_dataset trains on
    human = records[0]["steps"]
    assert row.split()[1:] == [
        "1/1",
        str(human),
        f"{int(std[0]['success'])}/1",
        str(std_steps),
        str(human + std_steps),
    ]


def test_ela_collect_sends_supervisions_to_the_llm_it_is_given(ray_local, ela_home, chat):
    """--translator llm --llm-base-url URL --llm-model NAME reach the requests the actors send."""
    import argparse

    from ela.orchestration.cliprt import collect as collect_cmd

    rules = RuleTranslator()  # the endpoint's "model" reads each supervision with the rules
    chat.answer = lambda prompt: str(rules.translate(re.search(r"supervision, (.*)\.$", prompt).group(1)))
    parser = argparse.ArgumentParser()
    collect_cmd.configure(parser)
    argv = ["--tasks", "point_to", "--episodes", "1", "--image-size", "32", "--std-trajectories", "0"]
    argv += ["--translator", "llm", "--llm-base-url", chat.base_url, "--llm-model", "tiny-teleop"]
    assert collect_cmd.run(parser.parse_args([*argv, "--run-id", "llm"])) == 0
    (record,) = read_index(ela_home / "runs" / "llm" / "dataset.jsonl")
    assert record["success"] and len(chat.requests) == record["steps"] > 0
    assert {r["body"]["model"] for r in chat.requests} == {"tiny-teleop"}
    assert {r["path"] for r in chat.requests} == {"/v1/chat/completions"}
