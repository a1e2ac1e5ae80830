"""The CLIP-RT ablation study: presets, bad input, and the smoke study through `ray job submit`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from ela.models.cliprt.model import read_cliprt
from ela.orchestration.cliprt.report import success_chart, summary_table, task_order
from ela.orchestration.cliprt_ablation import VARIANTS, main, parse
from ela.platform.store import RunStore
from ela.sim.cliprt.actions import Vocabulary
from ela.workers.cliprt.pretrain_data import COMMON_TASKS, read_sample_shards


def test_presets_load_and_tasks_reach_every_stage():
    smoke = parse(["preset=smoke"])
    assert smoke.collect.tasks == smoke.eval.tasks == ["point_to", "open_drawer"]
    assert smoke.pretrain.image_size == smoke.eval.image_size == smoke.std.image_size == 64
    assert set(smoke.pretrain.tasks) <= set(COMMON_TASKS)
    assert smoke.variants == list(VARIANTS)
    default = parse(["preset=default"])
    assert len(default.tasks) == 14 and default.eval.trials == 10
    paper = parse(["preset=paper"])
    assert paper.model.clip.name == "ViT-H-14-378-quickgelu"
    with pytest.raises(ValueError, match="unknown variant 'clip_rt'"):
        parse(["preset=smoke", "variants=[cliprt,clip_rt]"])
    with pytest.raises(ValueError, match="unknown task 'pickup'"):
        parse(["preset=smoke", "tasks=[pickup]"])


def test_report_orders_tasks_by_episode_length_and_tabulates():
    assert task_order(["open_drawer", "point_to", "flip"], {"open_drawer": 12.0, "point_to": 7.5}) == [
        "point_to", "open_drawer", "flip"
    ]  # fmt: skip
    results = {
        "cliprt": {"success/common/point_to": 0.5, "success/novel/open_drawer": 0.1, "success/common": 0.5,
                   "success/novel": 0.1, "control_hz": 9.0},
        "bc": {"success/common/point_to": 0.2, "control_hz": 11.0},
    }  # fmt: skip
    table = summary_table(results, ["point_to", "open_drawer"]).splitlines()
    assert table[2].split() == ["CLIP-RT", "50", "10", "50.0", "10.0", "9.0"]
    assert table[3].split() == ["BC", "20", "nan", "-", "-", "11.0"]
    fig = success_chart(results, ["point_to", "open_drawer"])
    heights = sorted(round(p.get_height(), 6) for p in fig.axes[0].patches if np.isfinite(p.get_height()))
    assert heights == [10.0, 20.0, 50.0]


def test_an_index_pointing_at_missing_episodes_names_them(ela_home, tmp_path, ray_local):
    index = tmp_path / "dataset.jsonl"
    record = {"episode": 3, "task": "point_to", "seed": 1, "instruction": "point at the cup",
              "source": "teleop", "mcap": None, "npz": "frames/gone.npz", "steps": 1, "success": True,
              "actions": [{"row": 0, "action_id": 4, "supervision": "move arm forward by 1cm",
                           "action_text": "move arm forward by 1cm"}]}  # fmt: skip
    index.write_text(json.dumps(record) + "\n")
    with pytest.raises(FileNotFoundError, match=r"episode 3 \(point_to\).*gone.npz"):
        main(["preset=smoke", "telemetry=false", f"dataset={index}"])
    client = MlflowClient()
    runs = client.search_runs([client.get_experiment_by_name("cliprt").experiment_id])
    parent = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert len(parent) == 1 and parent[0].info.status == "FAILED"


@pytest.mark.slow
@pytest.mark.timeout(1500)  # the study, then its resubmission: 470 s on a slow 2-core machine
def test_smoke_study_through_ray_job_submit(tmp_path: Path, job_cluster) -> None:
    home = tmp_path / "home"
    driver = ["orchestration/cliprt_ablation.py", "preset=smoke", "telemetry=false"]
    log = job_cluster.submit(driver, home, 900)
    assert "success per task" in log and "CLIP-RT-Passive" in log
    client = MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db")
    runs = client.search_runs([client.get_experiment_by_name("cliprt").experiment_id], max_results=100)
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    parent = parents[0].info.run_id
    children = {r.info.run_name: r for r in runs if r.data.tags.get("mlflow.parentRunId") == parent}
    assert {"collect", "std", "pretrain_data", "pretrain", "pretrain_action", *VARIANTS} <= set(children)
    for name in VARIANTS:
        m = children[name].data.metrics
        assert {
            "success/common/point_to",
            "success/novel/open_drawer",
            "success/common",
            "success/novel",
        } <= set(m)
        assert 0.0 <= m["success/common"] <= 1.0 and m["control_hz"] > 0 and m["trials"] == 4
    for name in ("cliprt", "cliprt_action", "cliprt_passive", "bc"):  # finetuned: a training curve
        curve = client.get_metric_history(children[name].info.run_id, "train/loss")
        assert [p.step for p in curve] == [1] and np.isfinite(curve[0].value)
    assert "train/loss" not in children["cliprt_zero"].data.metrics
    artifacts = {a.path for a in client.list_artifacts(parent, "report")}
    assert {"report/success.png", "report/table.txt"} <= artifacts
    store = RunStore(parent, home=str(home))
    trials = store.read_jsonl("trials/cliprt", 0)
    assert [(t["task"], t["seed"]) for t in trials] == [
        ("point_to", 100000), ("point_to", 100001), ("open_drawer", 100000), ("open_drawer", 100001)
    ]  # fmt: skip
    broad = read_sample_shards(store, "pretrain_data")
    assert broad and {s["task"] for s in broad} <= set(COMMON_TASKS)  # no Novel task in pretraining
    passive = children["cliprt_passive"].data.metrics
    assert passive["trials"] == 4
    state = store.read_json("state.json")
    assert state["std"]["samples"] > 0 and state["collect"]["episodes"] == 4
    # Each CLIP-RT variant starts from its own pretraining (CLIP-RT-Action's with opaque tokens), as a
    # whole: weights, logit scale and bias; Zero is the pretrain checkpoint itself.
    assert state["cliprt_zero"]["checkpoint"] == state["pretrain"]["checkpoint"]
    for name, stage, text in [("cliprt", "pretrain", "language"), ("cliprt_passive", "pretrain", "language"),
                              ("cliprt_action", "pretrain_action", "opaque")]:  # fmt: skip
        assert state[name]["from"] == state[stage]["checkpoint"]
        finetuned, pretrained = (
            read_cliprt(state[name]["checkpoint"]),
            read_cliprt(state[stage]["checkpoint"]),
        )
        assert finetuned.extra["learner"]["init_checkpoint"] == state[stage]["checkpoint"]
        assert finetuned.config("cliprt")["action_text"] == pretrained.config("cliprt")["action_text"] == text
        assert finetuned.vocabulary == pretrained.vocabulary == Vocabulary.default().records()
    # Submitted again with resume=<run id>, the study finds every stage done: it skips them all and
    # leaves the state, the runs and the checkpoints as they were.
    log = job_cluster.submit([*driver, f"resume={parent}"], home, 900)
    for stage in ("collect", "std", "pretrain_data", "pretrain", "pretrain_action", *VARIANTS):
        assert f"{stage}: done earlier, skipped" in log
    assert store.read_json("state.json") == state
    runs = client.search_runs([client.get_experiment_by_name("cliprt").experiment_id], max_results=100)
    assert [r.info.run_id for r in runs if "mlflow.parentRunId" not in r.data.tags] == [parent]
    names = [r.info.run_name for r in runs]
    assert all(names.count(stage) == 1 for stage in ("pretrain", "pretrain_action", *VARIANTS))
    assert client.get_run(parent).info.status == "FINISHED"
