"""The staged-job base on a tiny two-stage job, against the real MLflow sqlite store, zenoh and Ray:
resume skips finished stages, stage runs nest, metric names are cleaned, progress reaches the bus; a
SIGTERM ends the runs KILLED and a resume continues them; a resume redoes a stage whose shards changed;
a taken hub port is said on stderr; the three drivers choose the sim-pretrained CLIP the same way, and
refuse every value out of its range before any stage, in one line with exit status 2 from their entry
points (resume=: test_resume.py)."""

from __future__ import annotations

import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from ela.orchestration.job import JobConfig, StagedJob, metric_name, metrics_of
from ela.platform.bus import Bus, BusConfig
from ela.platform.config import ConfigError, list_presets
from ela.platform.store import RunStore


@dataclass
class TinyConfig(JobConfig):
    experiment: str = "tiny"
    telemetry: bool = False
    fail: bool = False  # the second stage raises after its inner stage finished (an interrupted job)


class TinyJob(StagedJob):
    name = "tiny"
    resume_may_change = (*StagedJob.resume_may_change, "fail")  # a resume continues a failed attempt

    def __init__(self, cfg: TinyConfig):
        super().__init__(cfg)
        self.calls: list[str] = []

    def stages(self) -> dict:
        first = self.stage("first", self.first)
        second = self.stage("second", lambda: self.second(first["n"]), {"n": first["n"]})
        return {"first": first, "second": second}

    def first(self) -> dict:
        self.calls.append("first")
        history = [{"epoch": 1, "loss": 0.5}, {"epoch": 2, "loss": 0.25}]  # logged as train/loss
        numbers = {"n": 3, "r@1": 0.5, "acc@0.5": 0.25, "sum(x)": 2.0}
        return {**numbers, "ok": True, "path": "x", "history": history}

    def second(self, n: int) -> dict:
        self.calls.append("second")
        inner = self.stage("second/inner", lambda: {"half": n / 2})
        if self.cfg.fail:
            raise RuntimeError("interrupted")
        return {"twice": 2 * n, "inner": inner["half"]}

    def report(self, results: dict) -> None:
        self.tracker.log_text(json.dumps(results["second"]), "report/tiny.json")


def _children(client: MlflowClient, runs: list, parent: str) -> dict:
    return {r.info.run_name: r for r in runs if r.data.tags.get("mlflow.parentRunId") == parent}


def test_metric_names_are_mlflow_legal_and_only_numbers_are_metrics():
    assert metric_name("r@1") == "r_at_1" and metric_name("acc@0.5") == "acc_at_0.5"
    assert metric_name("success/common/point_to") == "success/common/point_to"
    assert metric_name("sum(x)") == "sum_x_" and metric_name("λ=0.9") == "λ_0.9"
    assert metrics_of({"a": 1, "b": 0.5, "ok": True, "s": "x", "d": {"e": 1}, "l": [1]}) == {"a": 1, "b": 0.5}


def test_a_failed_job_resumes_skipping_finished_stages_in_the_same_runs(ela_home: Path, ray_local) -> None:
    with pytest.raises(RuntimeError, match="interrupted"), TinyJob(TinyConfig(fail=True)) as job:
        job.run()
    run_id = job.tracker.run_id
    store = RunStore(run_id)
    assert set(store.read_json("state.json")) == {"first", "second/inner"}

    with TinyJob(TinyConfig(resume=run_id)) as again:
        results = again.run()
    assert again.tracker.run_id == run_id and again.calls == ["second"]  # first and inner were not run again
    assert results["second"]["twice"] == 6 and store.read_json("state.json")["second"]["twice"] == 6

    client = MlflowClient()
    runs = client.search_runs([client.get_experiment_by_name("tiny").experiment_id])
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert [p.info.run_id for p in parents] == [run_id] and parents[0].info.status == "FINISHED"
    assert parents[0].info.run_name == "tiny-default" and parents[0].data.params["experiment"] == "tiny"
    stages = _children(client, runs, run_id)
    assert sorted(r.info.run_name for r in runs if r.data.tags.get("mlflow.parentRunId") == run_id) == [
        "first", "second"
    ]  # fmt: skip
    assert stages["second"].info.status == "FINISHED" and stages["second"].data.params == {"n": "3"}
    inner = _children(client, runs, stages["second"].info.run_id)
    assert list(inner) == ["inner"] and inner["inner"].data.metrics["half"] == 1.5  # "second/" dropped
    first = stages["first"].data.metrics
    assert set(first) == {"n", "r_at_1", "acc_at_0.5", "sum_x_", "seconds", "train/loss"}
    curve = client.get_metric_history(stages["first"].info.run_id, "train/loss")
    assert [(p.step, p.value) for p in curve] == [(1, 0.5), (2, 0.25)]
    artifacts = {a.path for a in client.list_artifacts(run_id, "report")}
    assert {"report/tiny.json", "report/stages.txt"} <= artifacts
    summary = Path(client.download_artifacts(run_id, "report/stages.txt")).read_text().splitlines()
    by_name = {line.split()[0]: line for line in summary}
    assert "(earlier)" in by_name["first"] and "(earlier)" in by_name["second/inner"]
    assert "(earlier)" not in by_name["second"] and summary[-1].startswith("this attempt")


def test_progress_of_every_stage_reaches_the_bus(ela_home: Path, ray_local) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    got: list = []
    with TinyJob(TinyConfig(telemetry=True, bus=BusConfig(listen=[endpoint]))) as job:
        job.bus.subscribe(f"ela/{job.tracker.run_id}/driver/tiny/progress", got.append)
        job.run()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not any("finished:" in m.json()["text"] for m in got):
            time.sleep(0.05)
    messages = [m.json() for m in got]
    texts = [m["text"] for m in messages]
    assert {"first: started", "second/inner: started", "second: started"} <= set(texts)
    first = next(m for m in messages if m["text"].startswith("first: finished"))
    assert first["stage"] == "first" and first["r_at_1"] == 0.5 and "ok" not in first


def _learner_epochs(hub: str, run_id: str) -> int:
    """A learner in a Ray task: two epochs published as EpochProgress does in every job's learners."""
    from ela.platform.progress import EpochProgress

    progress = EpochProgress("train tiny", 2, hub, run_id, "learner", "tiny", stream=io.StringIO())
    joined = progress.bus.wait_for_subscribers(progress.key, timeout_s=20)  # the driver hears the key
    progress.bus.publish_json(progress.key, {"epoch": 1, "text": "not a record"})  # no line, no error
    progress({"epoch": 1, "loss": 0.5, "val_loss": 0.75})
    progress({"epoch": 2, "loss": 0.25, "val_loss": 0.5})
    progress.close()
    return int(joined)


class EpochJob(TinyJob):
    def stages(self) -> dict:
        import ray

        task = ray.remote(num_cpus=1)(_learner_epochs)
        return self.stage("train", lambda: {"joined": ray.get(task.remote(self.hub, self.tracker.run_id))})

    def report(self, results: dict) -> None:
        pass


def test_a_learners_epochs_on_the_bus_are_lines_of_the_job_log(ela_home: Path, ray_local, capsys) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    with EpochJob(TinyConfig(telemetry=True, bus=BusConfig(listen=[endpoint]))) as job:
        assert job.run()["joined"] == 1
        out, deadline = "", time.monotonic() + 10
        while "epoch 2/2" not in out and time.monotonic() < deadline:
            out += capsys.readouterr().out
            time.sleep(0.05)
    lines = [line for line in (out + capsys.readouterr().out).splitlines() if ": epoch " in line]
    assert re.match(r"\[tiny\] train tiny: epoch 1/2: loss 0\.5, val_loss 0\.75, \d+ s, ETA \d+ s$", lines[0])
    assert re.match(r"\[tiny\] train tiny: epoch 2/2: loss 0\.25, val_loss 0\.5, \d+ s$", lines[1])
    assert len(lines) == 2  # once each: the worker's own line stays in its stream, not the job log


def test_a_job_whose_hub_port_is_taken_says_on_stderr_that_telemetry_is_off(ela_home, ray_local, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    hub = BusConfig(listen=[endpoint])
    with Bus(hub), TinyJob(TinyConfig(telemetry=True, bus=hub)) as job:  # another driver holds the hub
        results = job.run()
    assert results["second"]["twice"] == 6  # the work went on
    err = capsys.readouterr().err
    assert f"ela: telemetry OFF: the bus cannot listen on {endpoint}: the port is taken" in err


# A driver run by `ray job submit`: stage "long" waits for `ray job stop` (WAIT), unless it is resumed.
STOPPABLE = r"""
import sys, time
import ray
from dataclasses import dataclass
from ela.orchestration.job import JobConfig, StagedJob, run_job

@dataclass
class StopConfig(JobConfig):
    experiment: str = "stop"
    telemetry: bool = False

class StopJob(StagedJob):
    name = "stop"

    def stages(self):
        self.stage("first", lambda: {"n": 1})
        return self.stage("long", self.long)

    def long(self):
        if self.cfg.resume:
            return {"resumed": 1}
        print("in long", self.tracker.run_id, flush=True)
        WAIT
        return {"resumed": 0}

@ray.remote
def nap():
    time.sleep(300)

sys.exit(run_job(StopJob, lambda argv: StopConfig(resume=argv[0] if argv else "")))
"""


@pytest.mark.slow  # two driver subprocesses
@pytest.mark.parametrize("wait", ["time.sleep(300)", "ray.get(nap.remote())"])  # in Python; inside Ray
def test_sigterm_ends_the_runs_killed_and_a_resume_continues_them(ela_home: Path, ray_local, wait) -> None:
    env = {**os.environ, "RAY_ADDRESS": ray_local.get_runtime_context().gcs_address}
    script = STOPPABLE.replace("WAIT", wait)
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ela_home,
    )
    try:
        lines = []
        while not (lines and lines[-1].startswith("in long")):
            line = proc.stdout.readline()
            assert line, f"the driver ended before stage long: {lines}"
            lines.append(line)
        run_id = lines[-1].split()[-1]
        time.sleep(2)  # well inside the wait
        proc.send_signal(signal.SIGTERM)  # what `ray job stop` sends
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

    client = MlflowClient()
    experiment = client.get_experiment_by_name("stop").experiment_id

    def runs() -> tuple[str, dict]:
        found = client.search_runs([experiment])
        return client.get_run(run_id).info.status, {
            r.info.run_name: (r.info.run_id, r.info.status) for r in _children(client, found, run_id).values()
        }

    status, stages = runs()
    assert status == "KILLED" and stages["first"][1] == "FINISHED" and stages["long"][1] == "KILLED"
    killed = stages["long"][0]
    assert proc.returncode == 128 + signal.SIGTERM
    assert f"[stop] stopped by SIGTERM: runs ended KILLED; resume={run_id} continues" in out
    assert "Traceback" not in err, err  # a stop, not a crash

    again = subprocess.run([sys.executable, "-c", script, run_id], env=env, cwd=ela_home, timeout=120)
    assert again.returncode == 0
    status, stages = runs()
    assert status == "FINISHED" and stages == {"first": stages["first"], "long": (killed, "FINISHED")}
    assert client.get_run(killed).data.metrics["resumed"] == 1 and len(client.search_runs([experiment])) == 3


@dataclass
class ShardConfig(JobConfig):
    experiment: str = "shards"
    telemetry: bool = False
    fail: bool = False  # stage "read" raises: an interrupted job


class ShardJob(StagedJob):
    """Stage "write" writes two shards; stage "read" adds up what they hold."""

    name = "shards"
    resume_may_change = (*StagedJob.resume_may_change, "fail")

    def __init__(self, cfg: ShardConfig):
        super().__init__(cfg)
        self.wrote: list[int] = []

    def stages(self) -> dict:
        self.stage("write", self.write)
        return self.stage("read", self.read)

    def write(self) -> dict:
        for index in range(2):
            if not self.store.is_done("data", index):
                self.wrote.append(index)
            self.store.write_jsonl("data", index, [{"index": index, "n": n} for n in range(3)])
        return {"shards": 2}

    def read(self) -> dict:
        if self.cfg.fail:
            raise RuntimeError("interrupted")
        return {"total": sum(r["n"] for r in self.store.iter_jsonl("data")), "records": 6}


def test_a_resume_redoes_the_stage_whose_shards_no_longer_match(ela_home: Path, ray_local, caplog) -> None:
    with pytest.raises(RuntimeError, match="interrupted"), ShardJob(ShardConfig(fail=True)) as job:
        job.run()
    assert job.wrote == [0, 1] and job.store.read_json("shards.json") == {"write": {"data": [0, 1]}}
    shard = Path(job.store.shard_path("data", 1))
    shard.write_bytes(shard.read_bytes().split(b"\n", 1)[0] + b"\n")  # cut at a line boundary

    with ShardJob(ShardConfig(resume=job.tracker.run_id)) as again:
        results = again.run()
    assert again.wrote == [1]  # the stage ran again and redid only the changed shard
    assert results == {"total": 6, "records": 6, "seconds": results["seconds"]}
    assert "shard-00001.jsonl" in caplog.text and "not done" in caplog.text


def _driver_parsers():
    from ela.orchestration import cliprt_ablation, gst_iter, prograsp_eval

    return {"gst": gst_iter.parse, "prograsp": prograsp_eval.parse, "cliprt": cliprt_ablation.parse}


@pytest.mark.parametrize("driver", ["gst", "prograsp", "cliprt"])
def test_every_driver_chooses_the_sim_pretrained_clip_with_clip_pretrained(driver: str) -> None:
    parse = _driver_parsers()[driver]
    default, smoke = parse(["preset=default"]), parse(["preset=smoke"])
    clip = (lambda c: c.model.clip) if driver == "cliprt" else (lambda c: c.clip)
    key = "model.clip.pretrained" if driver == "cliprt" else "clip.pretrained"
    assert clip(default).pretrained == "ela-sim" and clip(smoke).pretrained == ""
    assert clip(parse(["preset=smoke", f"{key}=ela-sim"])).pretrained == "ela-sim"
    with pytest.raises(ConfigError, match="clip_pretrain"):
        parse(["preset=smoke", "clip_pretrain=true"])  # the old GST / PROGrasp switch is gone
    assert isinstance(default, JobConfig) and default.experiment == driver and default.telemetry


def test_component_configs_are_nodes_of_the_driver_trees() -> None:
    from ela.models.gst.iir import IIRConfig
    from ela.models.prograsp.pragmatic import PragmaticConfig

    parsers = _driver_parsers()
    gst = parsers["gst"](["preset=smoke", "seed=5", "iir.enabled=false", "iir.shrinkage=ledoit_wolf"])
    assert isinstance(gst.iir, IIRConfig) and gst.iir.top_m == 16 and not gst.iir.enabled
    assert gst.iir.shrinkage == "ledoit_wolf" and gst.dialog.seed == 5
    prograsp = parsers["prograsp"](["preset=paper", "pragmatic.lam=0.8", "pragmatic.rounds=2", "seed=7"])
    assert isinstance(prograsp.pragmatic, PragmaticConfig) and prograsp.pragmatic.lam == 0.8
    assert prograsp.eval.rounds == 2 and prograsp.eval.seed == prograsp.pragmatic.seed == 7
    with pytest.raises(ConfigError, match="pragmatic.rounds"):
        parsers["prograsp"](["preset=smoke", "eval.rounds=2"])  # T has one key
    with pytest.raises(ConfigError, match="pragmatic.lam"):
        parsers["prograsp"](["preset=smoke", "pragmatic.lam=1.5"])


@pytest.mark.parametrize("driver", ["gst", "prograsp", "cliprt"])
def test_every_preset_of_every_driver_is_within_the_ranges(driver: str) -> None:
    presets = list_presets(driver)
    assert {"default", "smoke", "paper"} <= set(presets)
    for preset in presets:
        assert _driver_parsers()[driver]([f"preset={preset}"]).preset == preset


@pytest.mark.parametrize(
    ("driver", "override", "expected"),
    [
        ("gst", "iterations=0", "an integer >= 1"),
        ("gst", "iterations=-3", "an integer >= 1"),
        ("gst", "tau=-1", "a finite number > 0"),
        ("gst", "tau=nan", "a finite number > 0"),
        ("gst", "gold_fraction=2", "a finite number in (0, 1]"),
        ("gst", "data.train=-5", "an integer >= 1"),
        ("gst", "shard_size=0", "an integer >= 1"),
        ("gst", "actors=0", "an integer >= 1"),
        ("gst", "dialog.batch_size=0", "an integer >= 1"),
        ("gst", "dialog.lr=-1", "a finite number > 0"),
        ("gst", "epsilons=[]", "a non-empty list of numbers > 0"),
        ("prograsp", "actors=0", "an integer >= 1"),
        ("prograsp", "pragmatic.lam=5", "a finite number in [0, 1]"),
        ("prograsp", "eval.rounds=-2", "an integer >= 1"),
        ("prograsp", "image_size=-1", "an integer >= 1"),
        ("prograsp", "sizes.train=0", "an integer >= 1"),
        ("prograsp", "online.non_ambiguous=1.5", "a finite number in [0, 1]"),
        ("prograsp", "train.lr=-1", "a finite number > 0"),
        ("cliprt", "tasks=[]", "a non-empty list"),
        ("cliprt", "learner.lr=-1", "a finite number > 0"),
        ("cliprt", "image_size=-1", "an integer >= 1"),
        ("cliprt", "learner.batch_size=0", "an integer >= 1"),
        ("cliprt", "learner.heldout_fraction=1", "a finite number in [0, 1)"),
        ("cliprt", "eval.trials=0", "an integer >= 1"),
        ("cliprt", "seed=-1", "an integer >= 0"),
    ],
)
def test_a_driver_refuses_a_value_out_of_range_naming_the_key_and_the_range(driver, override, expected):
    key = override.split("=", 1)[0]
    with pytest.raises(ConfigError) as err:
        _driver_parsers()[driver](["preset=smoke", override])
    message = str(err.value)
    assert err.value.key == key and message.startswith(f"{key}=") and message.endswith(f"expected {expected}")


@pytest.mark.parametrize("driver", ["gst", "prograsp", "cliprt"])
def test_an_entry_point_says_a_refused_config_in_one_line_and_exits_2(driver: str, capsys) -> None:
    from ela.orchestration import cliprt_ablation, gst_iter, prograsp_eval

    main = {"gst": gst_iter.main, "prograsp": prograsp_eval.main, "cliprt": cliprt_ablation.main}[driver]
    assert main(["preset=smoke", "seeds=0"]) == 2  # nothing started: no Ray, no MLflow run
    assert capsys.readouterr().err == f"[{driver}] seeds=0: expected an integer >= 1\n"
