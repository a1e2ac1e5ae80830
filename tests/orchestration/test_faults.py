"""The fault campaign's own tools: the comparison of two runs sees every difference but wall-clock ones,
and the killer kills a running Ray worker, which Ray then replaces."""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import pytest
from faults import WorkerKiller, run_metrics, shard_results
from mlflow.tracking import MlflowClient

from ela.platform.store import RunStore


def _run(home: Path, trials: list[dict], metrics: dict[str, float]) -> None:
    store = RunStore("r" + os.urandom(4).hex(), home=str(home))
    store.write_jsonl("trials/cliprt", 0, trials)
    store.write_shard("frames", 0, b"\x00\x01", ext="npz")
    client = MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db")
    experiment = client.create_experiment("cliprt", artifact_location=str(home / "artifacts"))
    parent = client.create_run(experiment, run_name="study").info.run_id
    child = client.create_run(experiment, run_name="cliprt", tags={"mlflow.parentRunId": parent}).info.run_id
    for key, value in metrics.items():
        client.log_metric(child, key, value)


def test_results_differ_only_where_a_correct_rerun_may_differ(tmp_path: Path) -> None:
    trial = {"task": "point_to", "success": True, "steps": 3}
    _run(tmp_path / "a", [{**trial, "seconds": 0.4, "control_hz": 13.0}], {"success": 0.5, "seconds": 14.3})
    _run(tmp_path / "b", [{**trial, "seconds": 0.3, "control_hz": 18.0}], {"success": 0.5, "seconds": 12.0,
                                                                         "restarts": 1})  # fmt: skip
    _run(tmp_path / "c", [{**trial, "steps": 4, "seconds": 0.4}], {"success": 0.25, "trials/point_to": 2})
    a, b, c = (shard_results(tmp_path / h) for h in "abc")
    assert (
        a == b
        and a["trials/cliprt"] == [(0, [trial])]
        and a["frames"] == [(0, hashlib.sha256(b"\x00\x01").hexdigest())]
    )
    assert a["trials/cliprt"] != c["trials/cliprt"]  # a step more is a different result
    metrics = {h: run_metrics(tmp_path / h, "cliprt") for h in "abc"}
    assert metrics["a"] == metrics["b"] == {".": {}, "cliprt": {"success": 0.5}}
    assert metrics["c"]["cliprt"] == {"success": 0.25, "trials/point_to": 2}


def _nap(seconds: float) -> int:
    time.sleep(seconds)
    return os.getpid()


@pytest.mark.slow  # a Ray task killed and run again
def test_the_killer_kills_a_running_task_and_ray_runs_it_again(ray_local) -> None:
    task = ray_local.remote(num_cpus=1, max_retries=1)(_nap)
    with WorkerKiller("_nap") as killer:
        ref = task.remote(3.0)
        deadline = time.time() + 60
        while "_nap" not in killer.killed and time.time() < deadline:
            time.sleep(0.1)
    assert "_nap" in killer.killed
    assert ray_local.get(ref, timeout=120) != killer.killed["_nap"]  # the retry ran in another process
