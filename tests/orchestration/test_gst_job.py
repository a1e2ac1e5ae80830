"""The GST job end to end on the smoke preset: through `ray job submit` on the cluster that
`ela cluster up` started, and an interrupted job resumed in the same MLflow run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from jobs import BIN, job_env, kill_after_stage, run_ok, submit_to_cluster
from mlflow.tracking import MlflowClient

from ela.platform.store import RunStore


def _runs(home: Path) -> dict:
    client = MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db")
    runs = client.search_runs([client.get_experiment_by_name("gst").experiment_id], max_results=500)
    return client, runs


@pytest.mark.slow
def test_smoke_job_through_ray_job_submit(tmp_path: Path) -> None:
    home = tmp_path / "home"
    env = job_env(home, tmp_path)
    log = submit_to_cluster(
        ["orchestration/gst_iter.py", "preset=smoke", "telemetry=false"], env, timeout=600
    )
    assert "student-iter1" in log and "NDCG" in log
    client, runs = _runs(home)
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    parent = parents[0]
    children = {
        r.info.run_name: r for r in runs if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id
    }
    assert {"scenes", "clip", "regions", "gold", "teacher", "questioner", "iir", "iter1"} <= set(children)
    it = children["iter1"]
    assert {"ndcg", "mrr", "r_at_1", "r_at_5", "r_at_10", "mean"} <= set(it.data.metrics)
    steps = {r.info.run_name: r for r in runs if r.data.tags.get("mlflow.parentRunId") == it.info.run_id}
    assert set(steps) == {"generate", "filter", "student", "evaluate", "samples", "judge"}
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
    assert {"report/table.txt", "report/metrics.png"} <= artifacts


@pytest.mark.slow
def test_an_interrupted_job_resumes_in_the_same_run(tmp_path: Path) -> None:
    home = tmp_path / "home"
    env = job_env(home, tmp_path)
    cmd = [str(BIN / "python"), "orchestration/gst_iter.py", "preset=smoke", "telemetry=false"]
    state_file = kill_after_stage(cmd, env, home, "teacher", tmp_path / "first.log", timeout=400)
    assert state_file, (tmp_path / "first.log").read_text()[-3000:]
    run_id = state_file.parent.name
    before = json.loads(state_file.read_text())
    assert "teacher" in before and "iter1/evaluate" not in before

    log = run_ok([*cmd, f"resume={run_id}"], env, timeout=600)
    assert "teacher: done earlier, skipped" in log and "scenes: done earlier, skipped" in log
    after = json.loads(state_file.read_text())
    assert "iter1/evaluate" in after and after["teacher"] == before["teacher"]
    client, runs = _runs(home)
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert [p.info.run_id for p in parents] == [run_id] and parents[0].info.status == "FINISHED"
    teachers = [
        r for r in runs if r.info.run_name == "teacher" and r.data.tags.get("mlflow.parentRunId") == run_id
    ]
    assert len(teachers) == 1  # the finished stage was not run again
