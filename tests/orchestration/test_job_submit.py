"""End to end: `ela cluster up` → `ray job submit --working-dir .` → results in the submitter's
ELA_HOME and MLflow store → `ela cluster down` leaves no Ray process of ours."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from ela.platform.cluster import _psutil, cluster_processes

BIN = Path(sys.executable).parent
HERE = Path(__file__).parent


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 240) -> str:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{cmd} exited {proc.returncode}:\n{out[-4000:]}"
    return out


def _project(tmp_path: Path) -> Path:
    """A small working dir: the driver, plus things the upload must leave out."""
    proj = tmp_path / "proj"
    (proj / ".venv").mkdir(parents=True)
    (proj / ".venv" / "big.bin").write_bytes(b"0" * 1024)
    (proj / "__pycache__").mkdir()
    shutil.copy(HERE / "job_driver.py", proj / "job_driver.py")
    return proj


@pytest.mark.slow  # 40-80 s: two Ray starts' worth of processes on a loaded 2-core machine
def test_cluster_up_submit_down(tmp_path: Path) -> None:
    proj = _project(tmp_path)
    home = proj / "state"  # ELA_HOME inside the working dir: it must not be uploaded
    token = tmp_path / "ray_token"  # a fresh token, so the test proves `up` creates it
    env = {**os.environ, "ELA_HOME": str(home), "RAY_AUTH_TOKEN_PATH": str(token)}
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    for key in ("RAY_ADDRESS", "MLFLOW_TRACKING_URI", "RAY_AUTH_TOKEN"):
        env.pop(key, None)
    ela = str(BIN / "ela")
    up = [ela, "cluster", "up", "--num-cpus", "2", "--port", "0", "--dashboard-port", "0"]
    outputs = [_run(up, proj, env)]
    record = json.loads((home / "cluster.json").read_text())
    try:
        assert "started" in outputs[0] and token.stat().st_mode & 0o777 == 0o600
        assert record["address"].startswith("127.0.0.1:") and record["pids"]
        outputs.append(_run([ela, "cluster", "up", "--num-cpus", "2", "--port", "0"], proj, env))
        assert "already running" in outputs[1]
        assert json.loads((home / "cluster.json").read_text())["pids"] == record["pids"]
        status = _run([ela, "cluster", "status"], proj, env)
        assert "alive_nodes  1" in status and "cpus         2.0" in status

        address = _run([ela, "cluster", "address"], proj, env).strip()
        assert address == record["dashboard_url"] and address.startswith("http://127.0.0.1:")
        assert _listen_ips(int(address.rsplit(":", 1)[1])) == {"127.0.0.1"}
        runtime_env = _run([ela, "cluster", "runtime-env"], proj, env).strip()
        submit = [str(BIN / "ray"), "job", "submit", "--address", address, "--working-dir", "."]
        submit += ["--runtime-env-json", runtime_env, "--", "python", "job_driver.py"]
        outputs.append(_run(submit, proj, env))

        # A driver run by hand with RAY_ADDRESS set to the dashboard URL (as ./dev exports it).
        code = "import ray; from ela.platform.cluster import connect; connect(); "
        code += "print('CPUS', ray.cluster_resources()['CPU'])"
        assert "CPUS 2.0" in _run([sys.executable, "-c", code], proj, {**env, "RAY_ADDRESS": address})

        result = json.loads((home / "job_result.json").read_text())
        assert result["values"] == [0, 1, 4, 9, 16] and result["cpus"] == 2.0
        assert Path(result["cwd"]) != proj  # it ran in an uploaded copy ...
        assert result["files"] == ["job_driver.py"]  # ... without .venv, caches or ELA_HOME
        client = MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db")
        runs = client.search_runs([client.get_experiment_by_name("job-submit").experiment_id])
        by_name = {r.info.run_name: r for r in runs}
        assert by_name["square"].data.metrics == {"sum": 30.0}
        assert by_name["square"].data.tags["mlflow.parentRunId"] == by_name["job"].info.run_id
    finally:
        outputs.append(_run([ela, "cluster", "down"], proj, env))
    assert "stopped" in outputs[-1] and not (home / "cluster.json").exists()
    psutil = _psutil()
    alive = [pid for pid in record["pids"] if psutil.pid_exists(pid) and _ours(psutil, pid, record)]
    assert alive == [] and cluster_processes(record["temp_dir"]) == []
    if record["temp_dir"].startswith("/tmp/ela-ray-"):  # the short fallback lives outside tmp_path
        shutil.rmtree(record["temp_dir"], ignore_errors=True)
    secret = token.read_text()
    assert all(secret not in out for out in outputs)  # the token is never printed


def _listen_ips(port: int) -> set[str]:
    """The addresses something listens on at this TCP port."""
    conns = _psutil().net_connections(kind="tcp")
    return {c.laddr.ip for c in conns if c.status == "LISTEN" and c.laddr.port == port}


def _ours(psutil, pid: int, record: dict) -> bool:
    try:
        proc = psutil.Process(pid)
        cmdline = " ".join(proc.cmdline())  # workers rename themselves ray::<what>
        return proc.status() != "zombie" and (record["temp_dir"] in cmdline or cmdline.startswith("ray::"))
    except psutil.Error:
        return False
