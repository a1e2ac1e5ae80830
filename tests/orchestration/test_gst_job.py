"""The GST job end to end on the smoke preset, through a fault campaign: actors and the driver killed, the
job stopped, resumed in the same MLflow run through `ray job submit` on the cluster that `ela cluster up`
started, and compared with an uninterrupted run; the finished run resumed once more recomputes its
findings and adds no run, and refuses another config."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from faults import assert_same_results, crash_after_stage, stop_in_stage
from jobs import BIN, REPO
from mlflow.tracking import MlflowClient

from ela.orchestration.gst.findings import CLAIMS
from ela.platform.store import RunStore


def _runs(home: Path) -> dict:
    client = MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db")
    runs = client.search_runs([client.get_experiment_by_name("gst").experiment_id], max_results=500)
    return client, runs


@pytest.mark.slow
@pytest.mark.timeout(1500)  # an uninterrupted run, then three attempts of the faulty one
def test_smoke_job_through_a_fault_campaign_holds_what_an_uninterrupted_run_holds(
    tmp_path: Path, job_cluster
) -> None:
    """Issue 21, item 7. The run is hit by every fault a user's cluster deals out: a scene and a region
    actor SIGKILLed mid-shard, then the driver SIGKILLed (with its in-process Ray) once the teacher is
    trained; resumed through `ray job submit`, a generator actor killed mid-shard, then `ray job stop`
    inside the first iteration; resumed once more, it finishes in the same MLflow run with every stage,
    shard and artifact of a whole job, and the same shards and metrics as an uninterrupted run."""
    clean = tmp_path / "clean"
    job_cluster.submit(["orchestration/gst_iter.py", "preset=smoke", "telemetry=false"], clean, timeout=600)

    home = tmp_path / "home"
    env = job_cluster.env_for(home)
    cmd = [str(BIN / "python"), "orchestration/gst_iter.py", "preset=smoke", "telemetry=false"]
    log = tmp_path / "first.log"
    state_file, before, killed, first = crash_after_stage(
        cmd, env, home, "teacher", log, "SceneWorker", "RegionWorker"
    )
    assert set(killed) == {"SceneWorker", "RegionWorker"}, first[-3000:]
    assert first.count("; replacing it") == 2, first[-3000:]  # each fleet replaced its dead actor
    run_id = state_file.parent.name
    assert "iter1/evaluate" not in before

    driver = ["orchestration/gst_iter.py", "preset=smoke", "telemetry=false", f"resume={run_id}"]
    killed, stopped = stop_in_stage(job_cluster, driver, home, "iter1/student", "GenerationWorker")
    assert set(killed) == {"GenerationWorker"} and "; replacing it" in stopped, stopped[-3000:]
    assert "teacher: done earlier, skipped" in stopped and "stopped by SIGTERM" in stopped, stopped[-3000:]
    assert MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db").get_run(run_id).info.status == "KILLED"
    middle = json.loads(state_file.read_text())
    assert "iter1/student" in middle and "iter1" not in middle  # stopped inside the iteration

    log = job_cluster.submit(driver, home, timeout=600)
    assert "teacher: done earlier, skipped" in log and "scenes: done earlier, skipped" in log
    assert "iter1/student: done earlier, skipped" in log
    assert "student-iter1" in log and "NDCG" in log
    after = json.loads(state_file.read_text())
    assert "iter1/evaluate" in after and after["teacher"] == before["teacher"]
    assert_same_results(home, clean, "gst")
    client, runs = _runs(home)
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert [p.info.run_id for p in parents] == [run_id] and parents[0].info.status == "FINISHED"
    parent = parents[0]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == run_id]
    assert [r.info.run_name for r in children].count("teacher") == 1  # the finished stage was not run again
    children = {r.info.run_name: r for r in children}
    assert {"scenes", "clip", "regions", "gold", "teacher", "questioner", "iir", "iter1"} <= set(children)
    it = children["iter1"]
    assert {"ndcg", "mrr", "r_at_1", "r_at_5", "r_at_10", "mean"} <= set(it.data.metrics)
    steps = {r.info.run_name: r for r in runs if r.data.tags.get("mlflow.parentRunId") == it.info.run_id}
    assert set(steps) == {"generate", "filter", "student", "evaluate", "samples", "judge"}
    # issue 20: each training run says its role and iteration, holds its per-epoch loss and checkpoint
    student, teacher = steps["student"], children["teacher"]
    assert (student.data.params["role"], student.data.params["iteration"]) == ("student", "1")
    assert int(student.data.params["silver_dialogs"]) == 16 and float(student.data.params["tau"]) == 50.0
    assert teacher.data.params["role"] == "teacher" and it.data.params["teacher"] == "teacher"
    for run in (student, teacher):
        curve = client.get_metric_history(run.info.run_id, "train/loss")
        assert [m.step for m in curve] == list(range(1, int(run.data.params["epochs"]) + 1))
        listed = {a.path for a in client.list_artifacts(run.info.run_id, "checkpoints")}
        assert len(listed) == 1 and run.data.tags["mlflow.source.git.commit"]
    judged = steps["judge"].data.metrics
    if judged["judged"] > 0:  # win + lose + tie cover every judged answer
        assert abs(judged["win"] + judged["lose"] + judged["tie"] - 1.0) < 1e-9
    assert 0.0 <= it.data.metrics["ndcg"] <= 1.0
    iir = children["iir"].data.metrics
    assert iir["retrieved"] == 16 and iir["ood_in_pool"] == 12
    # the results land in the submitter's ELA_HOME: silver shards, checkpoints, the report
    store = RunStore(parent.info.run_id, home=str(home))
    silver = list(store.iter_jsonl("silver/iter1"))
    assert len(silver) == 16 and all(len(d["rounds"]) == 3 for d in silver)
    assert all(r["ppl"] > 0 for d in silver for r in d["rounds"])
    filtered = list(store.iter_jsonl("filtered/iter1"))
    kept = sum(r["kept"] for d in filtered for r in d["rounds"])
    assert kept == sum(r["ppl"] < 50.0 for d in silver for r in d["rounds"])
    assert (Path(store.root) / "checkpoints" / "student-iter1.pt").exists()
    artifacts = {a.path for a in client.list_artifacts(parent.info.run_id, "report")}
    reports = {"report/table.txt", "report/metrics.png", "report/findings.json", "report/findings.md",
               "report/kinds.txt"}  # fmt: skip
    assert reports <= artifacts
    # the findings: a row for every claim of chapter 3 (missing ones say why), every model's baseline margins
    findings = json.loads((Path(store.root) / "report" / "findings.json").read_text())
    rows = {r["id"]: r for r in findings["rows"]}
    assert set(CLAIMS) <= set(rows)
    assert all(r["verdict"] != "missing" or r["reason"] for r in rows.values())
    for id in ("t3.2/ndcg", "t3.2/mrr", "fig3.3/fgsm", "baseline/teacher/prior/ndcg"):
        assert rows[id]["verdict"] != "missing" and rows[id]["low"] <= rows[id]["high"]
    # dense relevance on every val round: 8 dialogs x 10 rounds paired; the attacks on one round a dialog
    assert rows["t3.2/ndcg"]["n"] == 80 and rows["fig3.3/fgsm"]["n"] == 8
    assert rows["t3.2/no-ppl"]["verdict"] == "missing" and "findings.no_ppl" in rows["t3.2/no-ppl"]["reason"]
    assert (Path(store.root) / "report" / "units.json").exists()
    assert "offline check: teacher - answer prior NDCG" in stopped  # the attempt that ran check/teacher
    kinds = log[log.index("NDCG by question kind") :].split("findings: gst")[0]  # the table, also an artifact
    assert all(word in kinds for word in ("answer prior", "teacher", "student-iter1", "color", "all"))
    assert "teacher on its own image - on another image's regions NDCG" in stopped
    assert rows["baseline/teacher/other-image/ndcg"]["n"] == 80
    # the job's log ends with the findings table: after its title, only the table and Ray's job footer
    tail = log[log.rindex("findings: gst") :]
    assert all(id in tail for id in CLAIMS)
    assert not any(line.startswith("[gst]") for line in tail.splitlines())

    # The finished run resumed again: a config that differs is refused in one line before anything starts;
    # with findings.* set (what docs/gst.md tells users to pass) every stage is skipped, the findings are
    # recomputed and no MLflow run is added (issue 21: it used to add an empty iter1 run).
    before = sorted((r.info.run_id, r.info.run_name) for r in runs)
    again = [str(BIN / "python"), *driver, "iterations=2"]  # driver starts with the script
    env = job_cluster.env_for(home)
    refused = subprocess.run(again, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    said = [line for line in refused.stderr.splitlines() if line.startswith("[gst]")]
    assert refused.returncode == 2 and "Traceback" not in refused.stderr and len(said) == 1
    assert f"resume={run_id}: the config differs" in said[0] and "iterations (started 1, now 2)" in said[0]
    log = job_cluster.submit([*driver, f"findings.no_ppl={run_id}"], home, timeout=600)
    assert "(resumed, finished earlier: only its report is made again)" in log
    assert "iter1: done earlier, skipped" in log and "findings: gst" in log
    client, runs = _runs(home)
    assert sorted((r.info.run_id, r.info.run_name) for r in runs) == before
    assert client.get_run(run_id).info.status == "FINISHED"
    findings = json.loads((Path(store.root) / "report" / "findings.json").read_text())
    no_ppl = {r["id"]: r for r in findings["rows"]}["t3.2/no-ppl"]
    assert "ppl=true" in no_ppl["reason"]  # recomputed: it read the run named (itself, not an ablation)
