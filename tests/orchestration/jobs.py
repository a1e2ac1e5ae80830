"""Plumbing for the end-to-end job tests: run the CLI and the drivers in subprocesses with their own
ELA_HOME, submit a driver to the cluster that `ela cluster up` started, and kill a driver mid-job."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent  # the venv's bin: ela, ray, python
REPO = Path(__file__).resolve().parents[2]
ELA = str(BIN / "ela")


def job_env(home: Path, tmp_path: Path) -> dict[str, str]:
    """This process's environment with ELA_HOME at ``home``, the Ray token file under ``tmp_path``, the
    venv's bin first on PATH and EGL rendering; no Ray address, tracking URI or token is inherited."""
    env = {**os.environ, "ELA_HOME": str(home), "RAY_AUTH_TOKEN_PATH": str(tmp_path / "ray_token")}
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    env["MUJOCO_GL"] = "egl"
    for key in ("RAY_ADDRESS", "MLFLOW_TRACKING_URI", "RAY_AUTH_TOKEN"):
        env.pop(key, None)
    return env


def run_ok(cmd: list[str], env: dict[str, str], timeout: float) -> str:
    """Run ``cmd`` in the repo root, assert it exits 0 within ``timeout`` seconds; returns stdout + stderr."""
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{cmd} exited {proc.returncode}:\n{out[-5000:]}"
    return out


def submit_to_cluster(driver: list[str], env: dict[str, str], timeout: float) -> str:
    """`ela cluster up` (2 CPUs, free ports), `ray job submit` of ``python *driver`` with the repo as
    working dir and the cluster's runtime env, then `ela cluster down` whatever happened.

    Each command gets ``timeout`` seconds. Returns the job's log.
    """
    run_ok([ELA, "cluster", "up", "--num-cpus", "2", "--port", "0", "--dashboard-port", "0"], env, timeout)
    try:
        address = run_ok([ELA, "cluster", "address"], env, timeout).strip()
        runtime_env = run_ok([ELA, "cluster", "runtime-env"], env, timeout).strip()
        submit = [str(BIN / "ray"), "job", "submit", "--address", address, "--working-dir", ".",
                  "--runtime-env-json", runtime_env, "--", "python", *driver]  # fmt: skip
        return run_ok(submit, env, timeout)
    finally:
        run_ok([ELA, "cluster", "down"], env, timeout)


def kill_after_stage(
    cmd: list[str], env: dict[str, str], home: Path, stage: str, log: Path, timeout: float
) -> Path | None:
    """Start the driver ``cmd`` in its own session, writing stdout + stderr to ``log``, and SIGKILL its
    process group (the driver and its in-process Ray) once ``home/runs/*/state.json`` has ``stage``,
    the driver exits, or ``timeout`` seconds pass.

    Returns the state file seen last (it may lack ``stage`` on a timeout), None if none appeared.
    """
    state_files: list[Path] = []
    with open(log, "w") as out:  # the child writes it while we poll
        proc = subprocess.Popen(
            cmd, cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
        deadline = time.time() + timeout
        while time.time() < deadline and proc.poll() is None:
            state_files = list((home / "runs").glob("*/state.json")) if (home / "runs").exists() else []
            if state_files and stage in json.loads(state_files[0].read_text() or "{}"):
                break
            time.sleep(0.5)
        with contextlib.suppress(ProcessLookupError):  # a driver that died early leaves no group
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    return state_files[0] if state_files else None
