"""The CLIP-RT ablation study: presets, bad input, and the smoke study through `ray job submit`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from faults import assert_same_results, crash_after_stage, stop_in_stage
from jobs import BIN
from mlflow.tracking import MlflowClient

from ela.models.cliprt.model import read_cliprt
from ela.orchestration.cliprt.findings import (
    LEARNED,
    claim_ids,
    cliprt_findings,
    offline_check,
    paired_trials,
    trial_outcomes,
)
from ela.orchestration.cliprt.report import success_chart, success_interval, summary_table, task_order
from ela.orchestration.cliprt_ablation import VARIANTS, main, parse
from ela.platform.config import ConfigError
from ela.platform.provenance import git_commit
from ela.platform.store import RunStore
from ela.sim.cliprt.actions import Vocabulary
from ela.workers.cliprt.pretrain_data import COMMON_TASKS, read_sample_shards


def test_presets_load_and_tasks_reach_every_stage():
    smoke = parse(["preset=smoke"])
    assert smoke.collect.tasks == smoke.eval.tasks == ["point_to", "open_drawer"]
    assert smoke.pretrain.image_size == smoke.eval.image_size == smoke.std.image_size == 64
    assert set(smoke.pretrain.tasks) <= set(COMMON_TASKS)
    assert smoke.variants == list(VARIANTS) and "random" in VARIANTS and smoke.seeds == 1
    default = parse(["preset=default"])
    assert len(default.tasks) == 14 and default.eval.trials >= 20  # issue 15: >= 20 trials per task
    clip = default.model.clip  # the convolutional tower, sim-pretrained (docs/cliprt.md)
    assert clip.name == "ela-conv" and clip.pretrained == "ela-sim"
    assert parse(["preset=smoke", "seeds=3"]).seeds == 3
    top = parse(["preset=smoke", "camera=top"])  # one camera for every stage's observations
    assert top.collect.camera == top.std.camera == top.pretrain.camera == top.eval.camera == "top"
    with pytest.raises(ConfigError, match="camera: unknown camera 'hand'; known: front, top, side, wrist"):
        parse(["preset=smoke", "camera=hand"])
    with pytest.raises(ValueError, match=r"CLIPRTConfig.fusion='cross': expected one of"):
        parse(["preset=smoke", "model.fusion=cross"])
    with pytest.raises(ValueError, match=r"LearnerConfig.schedule='linear': expected one of"):
        parse(["preset=smoke", "learner.schedule=linear"])
    with pytest.raises(ConfigError, match="seeds=0: expected an integer >= 1"):
        parse(["preset=smoke", "seeds=0"])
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
                   "success/novel": 0.1, "heldout/accuracy": 0.25, "control_hz": 9.0, "trials/point_to": 20},
        "bc": {"success/common/point_to": 0.2, "control_hz": 11.0},
    }  # fmt: skip
    table = summary_table(results, ["point_to", "open_drawer"]).splitlines()
    assert table[0].split() == ["variant", "point_to", "open_drawer", "common", "novel", "held-out", "Hz"]
    assert table[2].split() == ["CLIP-RT", "50", "10", "50.0", "10.0", "25.0", "9.0"]
    assert table[3].split() == ["BC", "20", "nan", "-", "-", "-", "11.0"]
    fig = success_chart(results, ["point_to", "open_drawer"])
    heights = sorted(round(p.get_height(), 6) for p in fig.axes[0].patches if np.isfinite(p.get_height()))
    assert heights == [10.0, 20.0, 50.0]
    low, high = success_interval(results["cliprt"], "point_to")  # 10 of 20 trials: Wilson [0.30, 0.70]
    assert low == pytest.approx(0.299, abs=1e-3) and high == pytest.approx(0.701, abs=1e-3)
    assert np.isnan(success_interval(results["bc"], "point_to")[0])  # no trial count, no interval
    bars = [c for c in fig.axes[0].containers if getattr(c, "errorbar", None) is not None]
    segments = bars[0].errorbar.lines[2][0].get_segments()  # CLIP-RT's error bars, one per task
    assert segments[0][0][1] == pytest.approx(100 * low) and segments[0][1][1] == pytest.approx(100 * high)


def _trials(successes: dict[str, list[int]]) -> list[dict]:
    """Evaluator-style trial records: task -> success per trial i (scene seed 100000 + i)."""
    family = {"point_to": "common", "pick_up": "common", "open_drawer": "novel"}
    return [{"task": t, "family": family[t], "trial": i, "seed": 100_000 + i, "success": bool(s), "steps": 3}
            for t, row in successes.items() for i, s in enumerate(row)]  # fmt: skip


def test_trial_outcomes_are_keyed_by_task_and_scene_seed_and_pair_across_variants():
    a = _trials({"point_to": [1, 0, 1], "open_drawer": [0, 1]})
    b = list(reversed(_trials({"point_to": [0, 0, 1], "open_drawer": [1, 1]})))  # any order
    assert trial_outcomes(a, "novel") == {("open_drawer", 100_000): 0, ("open_drawer", 100_001): 1}
    keys, sa, sb = paired_trials(a, b)
    assert keys == [("open_drawer", 100_000), ("open_drawer", 100_001), ("point_to", 100_000),
                    ("point_to", 100_001), ("point_to", 100_002)]  # fmt: skip
    assert sa.tolist() == [0, 1, 1, 0, 1] and sb.tolist() == [1, 1, 0, 0, 1]
    assert paired_trials(a, b, "common")[1].tolist() == [1, 0, 1]
    with pytest.raises(ValueError, match=r"different trials: \[\('point_to', 100002\)\]"):
        paired_trials(a, _trials({"point_to": [1, 0], "open_drawer": [0, 1]}))
    with pytest.raises(ValueError, match="appears twice"):
        trial_outcomes(a + a[:1])


def _seed(n: int, good: int, variants=(*VARIANTS,)) -> dict:
    """One training seed's outcomes: CLIP-RT succeeds on ``good`` of ``n`` trials per task and
    every step; the other variants fail everywhere."""
    trials = {v: _trials({t: [int(v == "cliprt" and i < good) for i in range(n)]
                          for t in ("point_to", "pick_up", "open_drawer")}) for v in variants}  # fmt: skip
    heldout = {v: [int(v == "cliprt")] * 40 for v in variants if v in LEARNED}
    return {"trials": trials, "heldout": heldout}


def test_the_findings_give_every_claim_its_row_from_constructed_results():
    ids = claim_ids()
    for family in ("common", "novel"):
        for other in ("passive", "action", "zero", "bc"):
            assert f"fig5.26/{family}/cliprt-vs-{other}" in ids
        assert {f"baseline/{family}/{v}-vs-random" for v in LEARNED} <= set(ids)
    assert {f"baseline/heldout/{v}-vs-majority" for v in LEARNED} <= set(ids) and len(ids) == len(
        set(ids)
    ) == 34
    offline = {f"fig5.26/heldout/cliprt-vs-{other}" for other in ("passive", "action", "zero", "bc")}
    assert offline | {"deviation/heldout/film-vs-cliprt"} <= set(ids)
    assert {f"deviation/{scope}/film-vs-cliprt" for scope in ("common", "novel", "point_to")} <= set(ids)
    majority = [0, 1] * 20
    report = cliprt_findings([_seed(20, 20)], majority, n_resamples=2000)
    rows = {r.claim.id: r for r in report.rows}
    assert [r.claim.id for r in report.rows] == ids
    common = rows["fig5.26/common/cliprt-vs-passive"]
    assert common.finding.n == 40 and common.test == "mcnemar" and common.verdict == "reproduced"
    assert common.finding.effect == 1.0 and common.mean_a == 1.0 and common.mean_b == 0.0
    assert rows["fig5.26/novel/cliprt-vs-bc"].finding.n == 20  # open_drawer's trials only
    assert rows["baseline/heldout/cliprt-vs-majority"].finding.effect == 0.5
    # the ablations offline: CLIP-RT right on every held-out step, the others on none, paired by step
    offline = rows["fig5.26/heldout/cliprt-vs-passive"]
    assert offline.finding.n == 40 and offline.verdict == "reproduced" and offline.finding.effect == 1.0
    assert offline.claim.metric == rows["baseline/heldout/cliprt-vs-majority"].claim.metric
    assert rows["deviation/heldout/film-vs-cliprt"].verdict == "contradicted"
    assert rows["baseline/heldout/bc-vs-majority"].verdict == "contradicted"  # 0 vs the majority's 50%
    assert rows["baseline/common/cliprt_zero-vs-random"].verdict == "inconclusive"  # both fail everywhere
    film = rows["deviation/point_to/film-vs-cliprt"]  # point_to's trials alone: the film arm fails them
    assert film.finding.n == 20 and film.finding.effect == -1.0 and film.verdict == "contradicted"
    assert rows["deviation/common/film-vs-cliprt"].finding.n == 40
    # two training seeds pool by the two-level bootstrap, on the same units
    pooled = {
        r.claim.id: r for r in cliprt_findings([_seed(20, 20), _seed(20, 15)], majority, n_resamples=500).rows
    }
    row = pooled["fig5.26/common/cliprt-vs-action"]
    assert (
        row.test == "seed-bootstrap" and row.finding.seeds == 2 and row.finding.effect == pytest.approx(0.875)
    )


def test_findings_rows_of_arms_not_run_are_missing_and_say_why():
    variants = ("cliprt", "cliprt_passive", "random")
    seed = _seed(4, 2, variants)
    seed["trials"] = {v: [t for t in r if t["family"] == "common"] for v, r in seed["trials"].items()}
    report = cliprt_findings([seed], None, {"bc": "BC (bc) not in this preset's variants"}, n_resamples=200)
    rows = {r.claim.id: r for r in report.rows}
    assert [r.claim.id for r in report.rows] == claim_ids()
    measured = rows["fig5.26/common/cliprt-vs-passive"].finding  # 4 wins, no loss: exact p = 2 / 2**4
    assert measured.n == 8 and measured.effect == 0.5 and measured.p_value == 0.125
    assert rows["fig5.26/novel/cliprt-vs-passive"].reason == "no Novel task among the study's tasks"
    assert rows["fig5.26/common/cliprt-vs-bc"].reason == "BC (bc) not in this preset's variants"
    assert "CLIP-RT-Action (cliprt_action) not run" in rows["fig5.26/common/cliprt-vs-action"].reason
    assert rows["baseline/heldout/cliprt-vs-majority"].reason == "no held-out steps in this run"
    assert report.counts()["missing"] == len(claim_ids()) - 3  # passive, and CLIP-RT and Passive over random
    # with held-out steps, the offline rows pair the variants that ran and name the one that did not
    offline = {r.claim.id: r for r in cliprt_findings([seed], [0, 1] * 20, n_resamples=200).rows}
    assert offline["fig5.26/heldout/cliprt-vs-passive"].finding.n == 40
    assert "BC (bc) not run" in offline["fig5.26/heldout/cliprt-vs-bc"].reason
    assert "CLIP-RT-FiLM (cliprt_film) not run" in offline["deviation/heldout/film-vs-cliprt"].reason
    json_rows = report.to_dict()["rows"]
    assert all(r["verdict"] == "missing" and r["effect"] is None and r["reason"] for r in json_rows
               if r["id"] not in ("fig5.26/common/cliprt-vs-passive", "baseline/common/cliprt-vs-random",
                                  "baseline/common/cliprt_passive-vs-random"))  # fmt: skip
    assert "missing: no Novel task" in report.text(width=200)


def test_the_offline_check_says_whether_a_variant_beats_the_majority_action():
    row, line = offline_check("cliprt", [1, 1, 0, 1] * 10, [0, 1, 0, 0] * 10, 50, n_resamples=2000)
    assert row.claim.id == "baseline/heldout/cliprt-vs-majority" and row.verdict == "reproduced"
    assert line.startswith(
        "offline check: CLIP-RT held-out top-1 75.0% vs majority action 25.0% (chance 2.0%)"
    )
    assert "on 40 steps: margin +50.0%" in line and "does not beat" not in line
    _, flat = offline_check("bc", [0, 1, 0, 0] * 10, [0, 1, 0, 0] * 10, 50, n_resamples=200)
    assert "margin +0.0% [+0.0%, +0.0%]" in flat and "does not beat the majority action" in flat
    with pytest.raises(ValueError, match="'random' is not a learned variant"):
        offline_check("random", [1], [0], 50)


def test_an_index_pointing_at_missing_episodes_names_them(ela_home, tmp_path, ray_local):
    index = tmp_path / "dataset.jsonl"
    record = {"episode": 3, "task": "point_to", "seed": 1, "instruction": "point at the cup",
              "source": "teleop", "mcap": None, "npz": "frames/gone.npz", "steps": 1, "success": True,
              "actions": [{"row": 0, "action_id": 4, "supervision": "move arm forward by 1cm",
                           "action_text": "move arm forward by 1cm"}]}  # fmt: skip
    index.write_text(json.dumps(record) + "\n")
    with pytest.raises(FileNotFoundError, match=r"episode 3 \(point_to\).*gone.npz"):
        main(["preset=smoke", "telemetry=false", f"dataset={index}"])
    # a record without a camera is from the front camera; a wrist-camera study refuses it, naming both
    with pytest.raises(ValueError, match=r"episode 3 \(point_to\) was recorded from camera 'front', but this "
                                         r"study's camera='wrist'"):  # fmt: skip
        main(["preset=smoke", "telemetry=false", "camera=wrist", f"dataset={index}"])
    client = MlflowClient()
    runs = client.search_runs([client.get_experiment_by_name("cliprt").experiment_id])
    parent = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert len(parent) == 2 and {r.info.status for r in parent} == {"FAILED"}


@pytest.mark.slow
@pytest.mark.timeout(2400)  # the study, its resubmission, then three attempts of the faulty one
def test_smoke_study_through_ray_job_submit_and_a_fault_campaign(tmp_path: Path, job_cluster) -> None:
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
    assert {"collect", "std", "heldout", "pretrain_data", "pretrain", "pretrain_action", *VARIANTS} <= set(
        children
    )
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
    assert "train/loss" not in children["random"].data.metrics
    # issue 20: what sets the variants apart is in their params (the MLflow compare view), every run
    # says which commit made it, and each trained checkpoint is in its run's artifacts
    params = {name: children[name].data.params for name in VARIANTS}
    keys = set().union(*params.values())
    differing = {k for k in keys if len({p.get(k) for p in params.values()}) > 1}
    assert {
        "variant",
        "kind",
        "action_text",
        "std",
        "finetune",
        "language_supervision",
        "train.loop",
    } <= differing
    assert params["cliprt_passive"]["std"] == "False" and params["cliprt"]["std"] == "True"
    commit = git_commit().removesuffix("-dirty")
    for run in [*children.values(), *parents]:
        assert run.data.tags["mlflow.source.git.commit"] == commit and run.data.tags["ela.version"]
    assert children["cliprt"].data.tags["mlflow.source.type"] == "JOB"
    for name, files in [("cliprt", {"cliprt.pt"}), ("bc", {"bc.pt"}), ("cliprt_zero", set()),
                        ("pretrain", {"pretrain.pt", "pretrain-backbone.pt"})]:  # fmt: skip
        listed = client.list_artifacts(children[name].info.run_id, "checkpoints")
        assert {Path(a.path).name for a in listed} == files
    # the offline check of every learned variant, said before its trials
    for name in LEARNED:
        assert {"heldout/accuracy", "heldout/majority", "heldout/margin_low"} <= set(
            children[name].data.metrics
        )
        assert log.index(f"] {name}: offline check: ") < log.index(f"] {name}: common ")
    for name in ("cliprt", "cliprt_action", "cliprt_passive"):  # the epochs' baseline is the check's
        curve = client.get_metric_history(children[name].info.run_id, "train/heldout_majority")
        assert [p.value for p in curve] == [children[name].data.metrics["heldout/majority"]]
    artifacts = {a.path for a in client.list_artifacts(parent, "report")}
    assert {
        "report/success.png",
        "report/table.txt",
        "report/findings.json",
        "report/findings.md",
    } <= artifacts
    store = RunStore(parent, home=str(home))
    trials = store.read_jsonl("trials/cliprt", 0)
    assert [(t["task"], t["seed"]) for t in trials] == [
        ("point_to", 100000), ("point_to", 100001), ("open_drawer", 100000), ("open_drawer", 100001)
    ]  # fmt: skip
    for name in VARIANTS:  # every variant, the random baseline too, on the same trials
        assert [(t["task"], t["seed"]) for t in store.read_jsonl(f"trials/{name}", 0)] == [
            (t["task"], t["seed"]) for t in trials
        ]
    # the findings: every claim's row, measured (smoke verdicts are mostly inconclusive), and the log
    # ends with their table
    findings = store.read_json("report/findings.json")
    assert [r["id"] for r in findings["rows"]] == claim_ids() and findings["counts"]["missing"] == 0
    assert all(r["low"] <= r["high"] and r["n"] > 0 and r["p_value"] is not None for r in findings["rows"])
    assert "finding/fig5.26/common/cliprt-vs-passive/effect" in client.get_run(parent).data.metrics
    assert log.index("findings: cliprt") > log.index("] finished: ")
    heldout = store.read_json("outcomes/heldout.json")
    assert heldout["episodes"] and len(store.read_json("outcomes/cliprt.json")["heldout"]) == len(
        heldout["majority"]
    )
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
    for stage in ("collect", "std", "heldout", "pretrain_data", "pretrain", "pretrain_action", *VARIANTS):
        assert f"{stage}: done earlier, skipped" in log
    assert log.index("findings: cliprt") > log.index("] finished: ")  # recomputed from the run's outcomes
    assert store.read_json("state.json") == state
    runs = client.search_runs([client.get_experiment_by_name("cliprt").experiment_id], max_results=100)
    assert [r.info.run_id for r in runs if "mlflow.parentRunId" not in r.data.tags] == [parent]
    names = [r.info.run_name for r in runs]
    assert all(names.count(stage) == 1 for stage in ("pretrain", "pretrain_action", *VARIANTS))
    assert client.get_run(parent).info.status == "FINISHED"

    # Issue 21, item 7: the same study hit by faults holds what this uninterrupted one holds. A collector
    # and an STD worker SIGKILLed mid-shard, then the driver SIGKILLed (with its in-process Ray) once the
    # backbone is pretrained; resumed through `ray job submit`, an evaluator actor killed mid-trial, then
    # `ray job stop` once CLIP-RT-Action is evaluated; resumed once more to its end.
    faulty = tmp_path / "faulty"
    cmd, env = [str(BIN / "python"), *driver], job_cluster.env_for(faulty)
    log = tmp_path / "first.log"
    state_file, _, killed, first = crash_after_stage(
        cmd, env, faulty, "pretrain", log, "Collector", "StdWorker"
    )
    assert set(killed) == {"Collector", "StdWorker"}, first[-3000:]
    assert first.count("; replacing it") == 2, first[-3000:]  # each fleet replaced its dead actor
    resume = [*driver, f"resume={state_file.parent.name}"]
    killed, stopped = stop_in_stage(job_cluster, resume, faulty, "cliprt_action", "SimEvaluator")
    assert set(killed) == {"SimEvaluator"} and "; replacing it" in stopped, stopped[-3000:]
    assert "pretrain: done earlier, skipped" in stopped and "stopped by SIGTERM" in stopped, stopped[-3000:]
    log = job_cluster.submit(resume, faulty, 900)
    assert "cliprt_action: done earlier, skipped" in log and "findings: cliprt" in log
    assert_same_results(faulty, home, "cliprt")
