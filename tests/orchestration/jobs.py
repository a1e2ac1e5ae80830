"""Plumbing for the end-to-end job tests: run the CLI and the drivers in subprocesses with their own
ELA_HOME, submit drivers to one cluster that `ela cluster up` started for the session (the
``job_cluster`` fixture of conftest.py), and kill a driver mid-job."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

BIN = Path(sys.executable).parent  # the venv's bin: ela, ray, python
REPO = Path(__file__).resolve().parents[2]
ELA = str(BIN / "ela")


def job_env(home: Path, tmp_path: Path, token: Path | None = None) -> dict[str, str]:
    """This process's environment with ELA_HOME at ``home``, the Ray token file at ``token`` (default
    ``tmp_path/ray_token``), the venv's bin first on PATH and EGL rendering; no Ray address, tracking URI
    or token is inherited."""
    token = token or tmp_path / "ray_token"
    env = {**os.environ, "ELA_HOME": str(home), "RAY_AUTH_TOKEN_PATH": str(token)}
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


class JobCluster:
    """One `ela cluster up` (2 CPUs, free ports) that the job tests of a session share: starting a cluster
    costs tens of seconds of both cores. Each job is submitted with its own ELA_HOME in its runtime env,
    so its runs, shards and MLflow store land in that test's home, as a user's would in theirs."""

    def __init__(self, root: Path):
        self.root, self.token = root, root / "ray_token"
        self.env = job_env(root / "home", root, token=self.token)  # the cluster's own ELA_HOME
        self._address = ""  # `ela cluster address`, asked once per cluster (each call imports Ray)
        self._runtime_envs: dict[Path, str] = {}  # `ela cluster runtime-env` of each submitter's home

    def up(self, timeout: float = 300) -> None:
        run_ok(
            [ELA, "cluster", "up", "--num-cpus", "2", "--port", "0", "--dashboard-port", "0"],
            self.env,
            timeout,
        )

    def down(self, timeout: float = 300) -> None:
        run_ok([ELA, "cluster", "down"], self.env, timeout)
        self._address, self._runtime_envs = "", {}

    @property
    def address(self) -> str:
        if not self._address:
            self._address = run_ok([ELA, "cluster", "address"], self.env, 60).strip()
        return self._address

    def runtime_env(self, home: Path) -> str:
        if home not in self._runtime_envs:
            self._runtime_envs[home] = run_ok([ELA, "cluster", "runtime-env"], self.env_for(home), 60).strip()
        return self._runtime_envs[home]

    def env_for(self, home: Path) -> dict[str, str]:
        """The environment of a submitter whose ELA_HOME is ``home`` (and who holds the cluster's token)."""
        return job_env(home, self.root, token=self.token)

    def _submit_cmd(self, driver: list[str], home: Path, *options: str) -> list[str]:
        return [str(BIN / "ray"), "job", "submit", "--address", self.address, "--working-dir", ".",
                "--runtime-env-json", self.runtime_env(home), *options, "--", "python", *driver]  # fmt: skip

    def submit(self, driver: list[str], home: Path, timeout: float) -> str:
        """`ray job submit` of ``python *driver`` with the repo as working dir and the runtime env of a
        submitter at ``home``; asserts the job succeeded within ``timeout`` seconds and returns its log."""
        return run_ok(self._submit_cmd(driver, home), self.env_for(home), timeout)

    def start(self, driver: list[str], home: Path) -> str:
        """:meth:`submit` without waiting for the job: returns its submission id."""
        job_id = f"ela-test-{uuid.uuid4().hex[:12]}"
        run_ok(
            self._submit_cmd(driver, home, "--no-wait", "--submission-id", job_id), self.env_for(home), 120
        )
        return job_id

    def job(self, verb: str, job_id: str, timeout: float = 120) -> str:
        """`ray job <verb> <job_id>` (stop, status, logs) on the cluster; returns what it printed."""
        return run_ok([str(BIN / "ray"), "job", verb, "--address", self.address, job_id], self.env, timeout)

    def is_running(self, job_id: str) -> bool:
        return any(s in self.job("status", job_id) for s in ("PENDING", "RUNNING"))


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


def interrupt_after(cmd: list[str], env: dict[str, str], home: Path, stage: str, log: Path, timeout: float):
    """:func:`kill_after_stage`, asserting that ``stage`` finished before the kill (else the driver's log
    tail is the failure message); returns (the run's state file, its content then)."""
    state_file = kill_after_stage(cmd, env, home, stage, log, timeout)
    assert state_file, log.read_text()[-3000:]
    before = json.loads(state_file.read_text())
    assert stage in before, log.read_text()[-3000:]
    return state_file, before
