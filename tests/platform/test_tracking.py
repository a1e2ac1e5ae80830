"""Tracker against a real MLflow sqlite store in a temporary ELA_HOME, read back with MlflowClient."""

from __future__ import annotations

import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib
import pytest
from mlflow.tracking import MlflowClient

from ela.orchestration.commands.ui import ui_command
from ela.platform.tracking import PARENT_TAG, Tracker, artifact_root, tracking_uri

matplotlib.use("Agg")


@dataclass
class ModelCfg:
    width: int = 64  # hidden units
    layers: list[int] = field(default_factory=lambda: [1, 2])  # a list, flattened by index


@dataclass
class RootCfg:
    seed: int = 7  # the run's seed
    model: ModelCfg = field(default_factory=ModelCfg)  # nested config
    note: str = "x" * 7000  # longer than MLflow's 6000-character param limit


def _artifacts(client: MlflowClient, run_id: str, path: str | None = None) -> set[str]:
    out: set[str] = set()
    for item in client.list_artifacts(run_id, path):
        out |= _artifacts(client, run_id, item.path) if item.is_dir else {item.path}
    return out


def test_parent_and_nested_runs_read_back(ela_home: Path, tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    tracker = Tracker("unit", run_name="job", tags={"pipeline": "test"})
    tracker.log_config(RootCfg())
    extra = tmp_path / "notes.txt"
    extra.write_text("hello")
    tracker.log_file(extra, artifact_path="files")
    with tracker.stage("iter0", params={"lr": 0.1}) as stage:
        assert tracker.active_run_id == stage.run_id and not stage.resumed
        tracker.log_metrics({"loss": 1.0, "acc": 0.25}, step=0)
        tracker.log_metrics({"loss": 0.5}, step=1)
        fig, ax = plt.subplots()
        ax.plot([0, 1], [1.0, 0.5])
        tracker.log_figure(fig, "plots/loss.png")
        plt.close(fig)
        tracker.log_text("done", "summary.txt")
    assert tracker.active_run_id == tracker.run_id
    tracker.end()

    client = MlflowClient(tracking_uri=f"sqlite:///{ela_home}/mlflow.db")
    parent = client.get_run(tracker.run_id)
    assert parent.info.status == "FINISHED" and parent.info.run_name == "job"
    assert parent.data.tags["pipeline"] == "test"
    assert parent.data.params["seed"] == "7"
    assert parent.data.params["model.width"] == "64"
    assert parent.data.params["model.layers.1"] == "2"
    assert parent.data.params["note"] == "x" * 6000  # cut to MLflow's limit
    assert _artifacts(client, tracker.run_id) == {"config.yaml", "files/notes.txt"}
    exp = client.get_experiment(parent.info.experiment_id)
    assert exp.artifact_location == Path(artifact_root(), "unit").as_uri()
    assert Path(artifact_root()).is_relative_to(ela_home)

    nested = client.get_run(stage.run_id)
    assert nested.data.tags[PARENT_TAG] == tracker.run_id
    assert nested.info.run_name == "iter0" and nested.info.status == "FINISHED"
    assert nested.data.params == {"lr": "0.1"}
    history = client.get_metric_history(stage.run_id, "loss")
    assert [(m.step, m.value) for m in history] == [(0, 1.0), (1, 0.5)]
    assert nested.data.metrics["acc"] == 0.25
    assert _artifacts(client, stage.run_id) == {"plots/loss.png", "summary.txt"}


def test_resume_by_id_continues_the_same_runs(ela_home: Path) -> None:
    first = Tracker("resume", run_name="job")
    first.log_config({"steps": 3})
    with first.stage("collect"):
        first.log_metrics({"episodes": 10})
    with pytest.raises(RuntimeError), first.stage("train"):
        first.log_metrics({"loss": 2.0}, step=0)
        raise RuntimeError("killed mid-stage")
    train_id = first.find_stage("train").info.run_id
    first.end("FAILED")

    again = Tracker("resume", run_id=first.run_id)
    assert again.run_id == first.run_id
    again.log_config({"steps": 3})  # the same config again is fine
    with pytest.raises(ValueError, match="steps"):
        again.log_params({"steps": 4})
    assert again.stage_done("collect") and not again.stage_done("train")
    with again.stage("train") as stage:
        assert stage.resumed and stage.run_id == train_id
        again.log_metrics({"loss": 1.0}, step=1)
    again.end()

    client = MlflowClient(tracking_uri=tracking_uri())
    assert client.get_run(first.run_id).info.status == "FINISHED"
    children = client.search_runs([again.experiment_id], f"tags.`{PARENT_TAG}` = '{first.run_id}'")
    assert sorted(r.info.run_name for r in children) == ["collect", "train"]
    history = client.get_metric_history(train_id, "loss")
    assert [(m.step, m.value) for m in history] == [(0, 2.0), (1, 1.0)]
    assert client.get_run(train_id).info.status == "FINISHED"


def test_tracking_uri_env_override(ela_home: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MLFLOW_TRACKING_URI")
    assert tracking_uri() == f"sqlite:///{ela_home}/mlflow.db"
    other = tmp_path / "elsewhere" / "store.db"
    other.parent.mkdir()
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{other}")
    tracker = Tracker("override")
    tracker.log_metrics({"x": 1.0})
    tracker.end()
    assert other.is_file() and not (ela_home / "mlflow.db").exists()
    run = MlflowClient(tracking_uri=f"sqlite:///{other}").get_run(tracker.run_id)
    assert run.data.metrics == {"x": 1.0}


def test_ela_ui_command_opens_the_store_on_localhost(ela_home: Path) -> None:
    cmd = ui_command(5123)
    assert cmd[cmd.index("--host") + 1] == "127.0.0.1"
    assert cmd[cmd.index("--port") + 1] == "5123"
    assert cmd[cmd.index("--backend-store-uri") + 1] == f"sqlite:///{ela_home}/mlflow.db"
    assert cmd[cmd.index("--default-artifact-root") + 1] == str(ela_home / "mlartifacts")
    # Starting the server takes 25-50 s on a loaded machine; check the flags exist instead.
    help_text = subprocess.run(cmd[:4] + ["--help"], capture_output=True, text=True, check=True).stdout
    for flag in ("--backend-store-uri", "--default-artifact-root", "--host", "--port"):
        assert flag in help_text


def test_every_run_carries_the_git_commit_and_source_tags(
    ela_home: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ela.platform.provenance import COMMIT_ENV, ela_version
    from ela.platform.tracking import COMMIT_TAG, RAY_JOB_ENV

    monkeypatch.setenv(COMMIT_ENV, "0123abc-dirty")  # what `ela cluster runtime-env` hands a job
    monkeypatch.setenv(RAY_JOB_ENV, "{}")  # as Ray sets it in a submitted job's driver
    monkeypatch.setattr("sys.argv", ["orchestration/gst_iter.py", "preset=smoke"])
    tracker = Tracker("source", run_name="job")
    outer_params = {"iteration": 1, "role": "student", "tau": 50.0}
    with (
        tracker.stage("iter1", outer_params) as outer,
        tracker.stage("student", {"silver": {"dialogs": 40}}) as inner,
    ):
        pass
    tracker.end()

    client = MlflowClient(tracking_uri=tracking_uri())
    expected = {COMMIT_TAG: "0123abc", "ela.git.dirty": "true", "ela.version": ela_version(),
                "mlflow.source.name": "orchestration/gst_iter.py", "mlflow.source.type": "JOB"}  # fmt: skip
    for run_id in (tracker.run_id, outer.run_id, inner.run_id):
        tags = client.get_run(run_id).data.tags
        assert {k: tags.get(k) for k in expected} == expected
    assert client.get_run(outer.run_id).data.params == {"iteration": "1", "role": "student", "tau": "50.0"}
    assert client.get_run(inner.run_id).data.params == {"silver.dialogs": "40"}


def test_a_resumed_run_keeps_its_commit_and_gains_the_tags_it_lacks(
    ela_home: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ela.platform.provenance import COMMIT_ENV
    from ela.platform.tracking import COMMIT_TAG

    monkeypatch.setenv(COMMIT_ENV, "aaaa")
    first = Tracker("resume-tags", run_name="job")
    client = first.client
    client.delete_tag(first.run_id, "ela.version")  # a run from before the tags existed lacks some
    with pytest.raises(RuntimeError), first.stage("train"):
        raise RuntimeError("killed")
    first.end("FAILED")

    monkeypatch.setenv(COMMIT_ENV, "bbbb")  # the resume runs another commit
    again = Tracker("resume-tags", run_id=first.run_id)
    with again.stage("train") as resumed:
        assert resumed.resumed
    with again.stage("evaluate") as fresh:
        pass
    again.end()
    parent = client.get_run(first.run_id).data.tags
    assert parent[COMMIT_TAG] == "aaaa" and "ela.version" in parent
    assert client.get_run(resumed.run_id).data.tags[COMMIT_TAG] == "aaaa"
    assert client.get_run(fresh.run_id).data.tags[COMMIT_TAG] == "bbbb"  # made by this attempt's code


def test_the_commit_comes_from_the_checkout_without_the_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    from ela.platform.provenance import COMMIT_ENV, entry_point, git_commit
    from ela.platform.tracking import source_tags

    monkeypatch.delenv(COMMIT_ENV, raising=False)
    root = Path(__file__).resolve().parents[2]
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    assert git_commit().removesuffix("-dirty") == head.stdout.strip()
    monkeypatch.delenv("RAY_JOB_CONFIG_JSON_ENV_VAR", raising=False)
    assert source_tags()["mlflow.source.type"] == "LOCAL"
    monkeypatch.setattr("sys.argv", [str(root / "orchestration" / "gst_iter.py")])
    assert entry_point() == "orchestration/gst_iter.py"
    monkeypatch.setattr("sys.argv", ["/usr/bin/ela", "gst"])
    assert entry_point() == "ela"
