"""The fault campaign's tools (issue 21, item 7): kill Ray workers of a running job from outside, as a
crashed worker would die, stop the job mid-stage, and read a finished run's results without what may
differ between two correct runs (wall-clock times, actor restarts, the run id in topic names), so a run
that survived faults can be compared with an uninterrupted one."""

from __future__ import annotations

import json
import math
import re
import signal
import threading
import time
import warnings
from pathlib import Path

from jobs import interrupt_after
from mlflow.tracking import MlflowClient

from ela.orchestration.findings import JSON_NAME
from ela.platform.cluster import _psutil
from ela.platform.recorder import TruncatedRecording, read_messages
from ela.platform.store import RunStore, list_runs

psutil = _psutil()  # the copy Ray vendors

# what two correct runs of one config may differ in: wall-clock figures, and what a fault adds
TIMING = re.compile(r"(^|[/_])(seconds|control_hz|policy_hz|[a-z]+_per_second)$")
FAULT_ONLY = {"restarts", "resumed"}


class WorkerKiller:
    """A thread that SIGKILLs, once per name in ``names``, the first Ray worker process seen running an
    actor of that class or a task of that function: Ray titles the process ``ray::<Class>.<method>``
    while an actor's method runs (so the actor dies with a shard in flight) and ``ray::<function>``
    while a task runs. ``killed`` maps each name to the pid killed."""

    def __init__(self, *names: str, poll: float = 0.1):
        self.names, self.poll, self.killed = list(names), poll, {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> WorkerKiller:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set() and len(self.killed) < len(self.names):
            for proc in psutil.process_iter(["cmdline"]):
                title = (proc.info["cmdline"] or [""])[0]
                name = title.removeprefix("ray::").split(".")[0] if title.startswith("ray::") else ""
                if name in self.names and name not in self.killed:
                    try:
                        proc.send_signal(signal.SIGKILL)
                    except psutil.Error:
                        continue
                    self.killed[name] = proc.pid
            time.sleep(self.poll)


def wait_for_stage(home: Path, stage: str, timeout: float, alive=lambda: True) -> dict:
    """The state of the one run under ``home`` once it has ``stage`` (its content then); raises if
    ``timeout`` seconds pass or ``alive()`` turns false first."""
    deadline, checked = time.time() + timeout, time.time()
    while time.time() < deadline:
        # alive() may start processes (a Ray CLI call costs seconds of a core the job needs): every
        # 30 s, counted from when the last call returned
        ended = False
        if time.time() - checked > 30:
            ended = not alive()
            checked = time.time()
        for state_file in (home / "runs").glob("*/state.json") if (home / "runs").exists() else []:
            state = json.loads(state_file.read_text() or "{}")
            if stage in state:
                return state
        if ended:  # the state files were read once more after the job had ended
            raise TimeoutError(f"stage {stage!r} not finished under {home}: the job ended before it")
        time.sleep(0.2)
    raise TimeoutError(f"stage {stage!r} not finished under {home} (waited up to {timeout:.0f} s)")


def crash_after_stage(cmd: list[str], env: dict, home: Path, stage: str, log: Path, *kill: str) -> tuple:
    """Run the driver ``cmd`` in this process's session (jobs.interrupt_after), SIGKILL the first running
    worker of each name in ``kill``, then the driver with its in-process Ray once ``stage`` is finished;
    returns (the run's state file, its content then, the workers killed, the driver's output)."""
    with WorkerKiller(*kill) as killer:
        state_file, before = interrupt_after(cmd, env, home, stage, log, timeout=600)
    return state_file, before, killer.killed, log.read_text()


def stop_in_stage(cluster, driver: list[str], home: Path, stage: str, *kill: str) -> tuple[dict, str]:
    """Submit ``driver`` to ``cluster`` (a jobs.JobCluster) without waiting, SIGKILL the first running
    worker of each name in ``kill`` (:class:`WorkerKiller`), and `ray job stop` the job once the run under
    ``home`` has finished ``stage``; returns (the workers killed, the job's log)."""
    with WorkerKiller(*kill) as killer:
        job_id = cluster.start(driver, home)
        wait_for_stage(home, stage, 600, alive=lambda: cluster.is_running(job_id))
    cluster.job("stop", job_id, timeout=300)
    return killer.killed, cluster.job("logs", job_id)


def _without_timing(value):
    if isinstance(value, dict):
        return {k: _without_timing(v) for k, v in value.items() if not TIMING.search(k)}
    if isinstance(value, list):
        return [_without_timing(v) for v in value]
    return value


def _mcap_messages(path: str, run_id: str) -> list[tuple[str, str, int]]:
    """(topic with the run id replaced, schema, log time) of every message: the sim's clock, not the
    wall's (the payloads carry wall time); a cut file is an error here, not a warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", TruncatedRecording)
        return [(m.topic.replace(run_id, "<run>"), m.schema_name, m.log_time_ns) for m in read_messages(path)]


def shard_results(home: Path) -> dict[str, list]:
    """Every finished shard of the one run under ``home``, per stage in index order: jsonl records
    without timing fields, MCAP messages as (topic, schema, sim time), other files by their sha256."""
    (run_id,) = list_runs(str(home))
    store = RunStore(run_id, home=str(home))
    out = {}
    for stage in store.done_shards():
        rows = []
        for entry in store.manifest(stage):
            name, index = entry["path"], entry["index"]
            if name.endswith(".jsonl"):
                rows.append((index, _without_timing(store.read_jsonl(stage, index))))
            elif name.endswith(".mcap"):
                rows.append((index, _mcap_messages(name, run_id)))
            else:
                rows.append((index, entry["sha256"]))
        out[stage] = rows
    return out


def run_metrics(home: Path, experiment: str) -> dict[str, dict[str, float]]:
    """The metrics of every MLflow run of ``experiment`` under ``home``, keyed by its path of run names
    below the parent ("." the parent); without timing and fault counters, NaN as the string "nan"."""
    client = MlflowClient(tracking_uri=f"sqlite:///{home}/mlflow.db")
    runs = client.search_runs([client.get_experiment_by_name(experiment).experiment_id], max_results=2000)
    by_id = {r.info.run_id: r for r in runs}

    def path(run) -> str:
        names = []
        while "mlflow.parentRunId" in run.data.tags:
            names.append(run.info.run_name)
            run = by_id[run.data.tags["mlflow.parentRunId"]]
        return "/".join(reversed(names)) or "."

    def kept(key: str) -> bool:
        return not TIMING.search(key) and key.split("/")[-1] not in FAULT_ONLY

    out = {}
    for run in runs:
        metrics = {k: "nan" if math.isnan(v) else v for k, v in run.data.metrics.items() if kept(k)}
        assert path(run) not in out, f"two MLflow runs at {path(run)!r}"
        out[path(run)] = metrics
    return out


def assert_same_results(faulty: Path, clean: Path, experiment: str) -> None:
    """The run under ``faulty`` (killed, stopped, resumed) holds what the uninterrupted run under
    ``clean`` holds: the same stages and shards, record for record, the same MLflow metrics and the same
    findings, interval for interval."""
    got, want = shard_results(faulty), shard_results(clean)
    assert sorted(got) == sorted(want)
    for stage in want:
        assert got[stage] == want[stage], f"stage {stage!r} differs from the uninterrupted run"
    got, want = run_metrics(faulty, experiment), run_metrics(clean, experiment)
    assert sorted(got) == sorted(want)
    for path in want:
        assert got[path] == want[path], (
            f"the metrics of MLflow run {path!r} differ from the uninterrupted run"
        )
    (faulty_run,), (clean_run,) = list_runs(str(faulty)), list_runs(str(clean))
    findings = [
        RunStore(r, home=str(h)).read_json(JSON_NAME) for r, h in ((faulty_run, faulty), (clean_run, clean))
    ]
    assert findings[0]["rows"] == findings[1]["rows"], "the findings differ from the uninterrupted run's"
