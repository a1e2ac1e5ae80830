"""`ELA_HOME=s3://…`: the GST smoke job with its run store and artifacts on an S3-compatible server.

The server is moto's standalone S3 on 127.0.0.1, started by the test; the job reads and writes only
through it (and the sqlite tracking file MLflow needs beside a remote ELA_HOME): nothing lands in the
job's working folder.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import fsspec
import mlflow
import pytest

from ela.platform.cluster import free_port

BUCKET = "ela-runs"


@pytest.fixture
def s3_env(tmp_path: Path) -> Iterator[dict[str, str]]:
    """A moto S3 server on 127.0.0.1 with one bucket; the environment that points AWS clients at it."""
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    env = {
        "AWS_ACCESS_KEY_ID": "test",
        "AWS_SECRET_ACCESS_KEY": "test",
        "AWS_DEFAULT_REGION": "us-east-1",
        "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}",
    }
    try:
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)
        deadline = time.monotonic() + 30
        while True:
            try:
                fsspec.filesystem("s3", skip_instance_cache=True).mkdir(BUCKET)
                break
            except Exception:
                if time.monotonic() > deadline or server.poll() is not None:
                    raise
                time.sleep(0.3)
        yield env
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        server.terminate()
        server.wait(timeout=30)


@pytest.mark.slow
def test_the_gst_smoke_job_runs_with_its_home_on_s3(s3_env, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    env = {
        **os.environ,
        **s3_env,
        "ELA_HOME": f"s3://{BUCKET}/ela",
        "MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path}/mlflow.db",
    }
    ela = Path(sys.executable).with_name("ela")
    proc = subprocess.run(
        [str(ela), "gst", "preset=smoke", "--local"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert list(work.iterdir()) == []  # no path of the remote home was taken for a local one
    fs = fsspec.filesystem("s3", skip_instance_cache=True)
    (run,) = fs.ls(f"{BUCKET}/ela/runs")
    run_id = run.rsplit("/", 1)[1]
    state = json.loads(fs.cat_file(f"{run}/state.json"))
    assert {"teacher", "questioner", "eval/teacher", "iter1/student", "iter1/evaluate"} <= set(state)
    assert {p.rsplit("/", 1)[1] for p in fs.ls(f"{run}/checkpoints")} >= {"teacher.pt", "student-iter1.pt"}
    findings = json.loads(fs.cat_file(f"{run}/report/findings.json"))
    assert findings["rows"] and all(r["verdict"] for r in findings["rows"])
    client = mlflow.MlflowClient(tracking_uri=env["MLFLOW_TRACKING_URI"])  # not the process-wide URI
    parent = client.get_run(run_id)
    assert parent.info.status == "FINISHED"
    assert parent.info.artifact_uri.startswith(f"s3://{BUCKET}/ela/mlartifacts/")
    assert "report" in {a.path for a in client.list_artifacts(run_id)}
    assert fs.ls(parent.info.artifact_uri.removeprefix("s3://") + "/report")
