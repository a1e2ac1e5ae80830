"""resume=<run id> (orchestration/resume.py, on test_job.py's tiny job): an unknown or malformed run id
and a config that differs from the run's are refused in one line before Ray or MLflow start, naming the
run, where it looked and the differing keys; a finished run resumed runs nothing and adds no run; the
keys a resume may change (resume, telemetry, bus, GST's findings.*) pass."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient
from test_job import TinyConfig, TinyJob, _driver_parsers

from ela.orchestration.job import run_job
from ela.orchestration.resume import CONFIG, ResumeError, config_diff
from ela.platform.bus import BusConfig
from ela.platform.config import load_config, to_dict
from ela.platform.store import RunStore


def _runs(experiment: str = "tiny") -> dict[str, str]:
    """Every run of ``experiment``: id -> status."""
    client = MlflowClient()
    found = client.get_experiment_by_name(experiment)
    return {r.info.run_id: r.info.status for r in client.search_runs([found.experiment_id])} if found else {}


@pytest.mark.parametrize("run_id", ["20990101-000000-deadbeef", "../etc"])
def test_an_unknown_run_is_one_line_naming_the_id_and_where_it_looked(ela_home: Path, capsys, run_id) -> None:
    assert run_job(TinyJob, lambda argv: TinyConfig(resume=run_id), []) == 2
    err = capsys.readouterr().err
    runs = f"{Path(ela_home).resolve()}/runs"
    assert err.count("\n") == 1 and err.startswith("[tiny] resume=") and run_id in err and runs in err
    assert not (ela_home / "mlflow.db").exists()  # refused before MLflow (and Ray) started


def test_a_config_error_of_a_job_is_one_line_and_exit_2(ela_home: Path, capsys) -> None:
    assert run_job(TinyJob, lambda argv: load_config(TinyConfig, None, argv), ["seed=-1"]) == 2
    assert capsys.readouterr().err == "[tiny] seed=-1: expected an integer >= 0\n"


def test_a_resume_with_another_config_is_refused_naming_the_keys(ela_home: Path, ray_local) -> None:
    with pytest.raises(RuntimeError, match="interrupted"), TinyJob(TinyConfig(fail=True)) as job:
        job.run()
    run_id = job.tracker.run_id
    store = RunStore(run_id)
    assert store.read_json(CONFIG) == to_dict(TinyConfig(fail=True))  # the config it started with
    before = _runs()

    with pytest.raises(ResumeError) as err:
        TinyJob(TinyConfig(resume=run_id, preset="smoke", seed=3))
    message = str(err.value)
    assert message.startswith(f"resume={run_id}: the config differs from the one the run started with")
    assert store.path(CONFIG) in message and "at 2 key(s):" in message and "\n" not in message
    assert "preset (started 'default', now 'smoke'), seed (started 0, now 3)" in message
    assert _runs() == before  # nothing was added or continued

    # where progress goes may change (and `fail`, which TinyJob declares)
    bus = BusConfig(listen=["tcp/127.0.0.1:0"])
    with TinyJob(TinyConfig(resume=run_id, telemetry=False, bus=bus)) as again:
        assert again.run()["second"]["twice"] == 6
    after = _runs()
    assert set(after) == set(before) and after[run_id] == "FINISHED"  # the same runs, continued


def test_a_finished_run_resumed_runs_nothing_and_adds_no_run(ela_home: Path, ray_local, capsys) -> None:
    with TinyJob(TinyConfig()) as job:
        job.run()
    run_id, client = job.tracker.run_id, MlflowClient()
    before = _runs()
    summary = Path(client.download_artifacts(run_id, "report/stages.txt")).read_text()

    with TinyJob(TinyConfig(resume=run_id)) as again:
        results = again.run()
    assert again.finished and again.calls == [] and results["second"]["twice"] == 6
    assert _runs() == before and client.get_run(run_id).info.status == "FINISHED"
    assert Path(client.download_artifacts(run_id, "report/stages.txt")).read_text() == summary
    assert "(resumed, finished earlier: only its report is made again)" in capsys.readouterr().out

    class Grown(TinyJob):  # ela gained a stage since the run finished
        def stages(self) -> dict:
            results = super().stages()
            self.stage("third", lambda: {"x": 1})
            return results

    assert run_job(Grown, lambda argv: TinyConfig(resume=run_id), []) == 2
    err = capsys.readouterr().err
    assert f"resume={run_id}: the run finished without a stage 'third'" in err and err.count("\n") == 1
    assert _runs() == before  # still FINISHED, no run added


def test_gst_findings_may_change_on_resume_and_nothing_else_of_its_results() -> None:
    from ela.orchestration.gst.stages import GSTJob

    cfg = _driver_parsers()["gst"](["preset=smoke"])
    logged = to_dict(cfg)
    findings = replace(cfg.findings, no_ppl="20990101-000000-0000abcd", resamples=99)
    again = replace(cfg, resume="x", telemetry=False, findings=findings)
    assert config_diff(logged, to_dict(again), GSTJob.resume_may_change) == []
    n, lr = cfg.iterations, cfg.dialog.lr
    changed = to_dict(replace(again, iterations=n + 1, dialog=replace(cfg.dialog, lr=lr * 2)))
    assert config_diff(logged, changed, GSTJob.resume_may_change) == [
        f"dialog.lr (started {lr}, now {lr * 2})",
        f"iterations (started {n}, now {n + 1})",
    ]


def test_a_key_ela_gained_after_the_run_started_resumes_at_its_default_and_not_otherwise() -> None:
    from ela.orchestration.gst.config import GSTConfig
    from ela.orchestration.gst.stages import GSTJob

    cfg = _driver_parsers()["gst"](["preset=smoke"])
    logged = to_dict(cfg)
    del logged["sweep"]  # a run from before the sweep: its config.json has no sweep.*
    defaults = to_dict(GSTConfig())
    again = to_dict(replace(cfg, resume="x"))
    assert config_diff(logged, again, GSTJob.resume_may_change, defaults) == []
    assert config_diff(logged, again, GSTJob.resume_may_change) == [  # without the schema's defaults
        "sweep.arms (started '<absent>', now [])",
        "sweep.gold_fraction (started '<absent>', now 0.0)",
    ]
    swept = to_dict(replace(cfg, resume="x", sweep=replace(cfg.sweep, arms=["no-ppl"])))
    assert config_diff(logged, swept, GSTJob.resume_may_change, defaults) == [
        "sweep.arms.0 (started '<absent>', now 'no-ppl')"
    ]
