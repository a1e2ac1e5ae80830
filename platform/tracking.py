"""MLflow tracking for drivers: one parent run per job, one nested run per stage, resumable by run id.

The store defaults to ``sqlite:///<ELA_HOME>/mlflow.db`` with artifacts under
``<ELA_HOME>/mlartifacts``; ``MLFLOW_TRACKING_URI`` overrides it (``ela cluster runtime-env``
passes it on to jobs). Every run, parent and nested, carries the tags of :func:`source_tags` (git
commit, entry script, source type, ela version). Only drivers use this module: workers return metric
dicts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mlflow
import yaml
from mlflow.entities import Metric, Param, RunStatus, RunTag
from mlflow.tracking import MlflowClient
from mlflow.utils.validation import MAX_ENTITY_KEY_LENGTH, MAX_PARAM_VAL_LENGTH, MAX_PARAMS_TAGS_PER_BATCH

from ela.platform.home import ela_home
from ela.platform.provenance import ela_version, entry_point, git_commit

PARENT_TAG = "mlflow.parentRunId"
RUN_NAME_TAG = "mlflow.runName"
STAGE_TAG = "ela.stage"  # marks a nested run as a stage, valued with its name
COMMIT_TAG = "mlflow.source.git.commit"  # what MLflow's UI shows as the run's git commit
RAY_JOB_ENV = "RAY_JOB_CONFIG_JSON_ENV_VAR"  # set by Ray in the driver of a `ray job submit` job


def tracking_uri() -> str:
    """``MLFLOW_TRACKING_URI`` if set, else ``sqlite:///<ELA_HOME>/mlflow.db`` (absolute)."""
    uri = os.environ.get("MLFLOW_TRACKING_URI")
    if uri:
        return uri
    home = ela_home()
    if "://" in home:
        raise ValueError(f"ELA_HOME={home!r} is remote: set MLFLOW_TRACKING_URI to a tracking server")
    return f"sqlite:///{home}/mlflow.db"


def artifact_root() -> str:
    """``<ELA_HOME>/mlartifacts``, where experiments this module creates keep their artifacts."""
    return os.path.join(ela_home(), "mlartifacts")


def source_tags() -> dict[str, str]:
    """The tags that say which code made a run: ``mlflow.source.git.commit`` (the commit's hash, with
    ``ela.git.dirty`` "true" when the tree differed from it; both absent when the commit is unknown),
    ``mlflow.source.name`` (the entry script, platform/provenance.py ``entry_point``),
    ``mlflow.source.type`` (JOB in a ``ray job submit`` driver, else LOCAL) and ``ela.version``."""
    tags = {
        "mlflow.source.name": entry_point(),
        "mlflow.source.type": "JOB" if RAY_JOB_ENV in os.environ else "LOCAL",
        "ela.version": ela_version(),
    }
    commit = git_commit()
    if commit:
        tags[COMMIT_TAG] = commit.removesuffix("-dirty")
        tags["ela.git.dirty"] = str(commit.endswith("-dirty")).lower()
    return tags


def flatten(cfg: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts, lists and dataclasses as ``{"a.b.0": value}``."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        cfg = dataclasses.asdict(cfg)
    if isinstance(cfg, Mapping):
        items = [(str(k), v) for k, v in cfg.items()]
    elif isinstance(cfg, list | tuple):
        items = [(str(i), v) for i, v in enumerate(cfg)]
    else:
        return {prefix: cfg} if prefix else {"value": cfg}
    out: dict[str, Any] = {}
    for key, value in items:
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, Mapping | list | tuple) or dataclasses.is_dataclass(value):
            out.update(flatten(value, name) if value else {name: value})
        else:
            out[name] = value
    return out


def to_plain(cfg: Any) -> Any:
    """A dataclass, OmegaConf config or mapping as plain dicts and lists (for YAML)."""
    if type(cfg).__module__.startswith("omegaconf"):
        from omegaconf import OmegaConf

        return OmegaConf.to_container(cfg, resolve=True)
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return dataclasses.asdict(cfg)
    if isinstance(cfg, Mapping):
        return {str(k): to_plain(v) for k, v in cfg.items()}
    if isinstance(cfg, list | tuple):
        return [to_plain(v) for v in cfg]
    return cfg


@dataclass
class Stage:
    """A nested run under the job's parent run."""

    name: str  # the stage's name, also its MLflow run name
    run_id: str  # the nested MLflow run
    resumed: bool  # True when an unfinished run of this name was continued


class Tracker:
    """A job's parent MLflow run, its nested stage runs, and what they log.

    ``Tracker(experiment)`` starts a new parent run; ``Tracker(experiment, run_id=...)`` continues
    that run (a resumed job; ValueError naming the store if it holds no such run). ``log_*`` write to
    the innermost open stage, else to the parent. Every run it starts carries :func:`source_tags`; a
    continued run keeps those it has (the commit it started at) and gains those it lacks.
    """

    def __init__(
        self,
        experiment: str,
        run_id: str | None = None,
        run_name: str | None = None,
        tags: dict[str, str] | None = None,
    ) -> None:
        self.uri = tracking_uri()
        self.client = MlflowClient(tracking_uri=self.uri)
        self.experiment_id = self._experiment_id(experiment)
        self.resumed_status: str | None = None  # the status a continued run had (FINISHED, KILLED, ...)
        self.source = source_tags()
        if run_id is None:
            run = self.client.create_run(
                self.experiment_id, run_name=run_name, tags={**self.source, **(tags or {})}
            )
        else:
            try:
                run = self.client.get_run(run_id)
            except mlflow.exceptions.MlflowException as e:
                raise ValueError(f"run {run_id} is not in the MLflow store {self.uri}: {e.message}") from None
            status = run.info.status
            self.resumed_status = RunStatus.to_string(status) if isinstance(status, int) else status
            if run.info.experiment_id != self.experiment_id:
                found = run.info.experiment_id
                raise ValueError(f"run {run_id} belongs to experiment {found}, not {experiment!r}")
            self.client.update_run(run_id, status="RUNNING")
            self._tag_missing(run)
            if tags:
                self.client.log_batch(run_id, tags=[RunTag(k, str(v)) for k, v in tags.items()])
        self.run_id: str = run.info.run_id
        self._stack: list[Stage] = []

    def _experiment_id(self, name: str) -> str:
        found = self.client.get_experiment_by_name(name)
        if found is not None:
            return found.experiment_id
        location = None
        if self.uri.startswith(("sqlite:", "file:")) or "://" not in self.uri:
            slug = re.sub(r"[^A-Za-z0-9._-]+", "_", name)
            root = artifact_root()  # under a remote ELA_HOME (s3://...) the artifacts go there too
            location = f"{root.rstrip('/')}/{slug}" if "://" in root else Path(root, slug).as_uri()
        try:
            return self.client.create_experiment(name, artifact_location=location)
        except mlflow.exceptions.MlflowException:  # another driver created it just now
            return self.client.get_experiment_by_name(name).experiment_id

    def _tag_missing(self, run: Any) -> None:
        """Add the source tags a continued run lacks (one from before they existed); keep the others."""
        missing = [RunTag(k, v) for k, v in self.source.items() if k not in run.data.tags]
        if missing:
            self.client.log_batch(run.info.run_id, tags=missing)

    # -------------------------------------------------------------- stages

    @property
    def active_run_id(self) -> str:
        """The run ``log_*`` write to: the innermost open stage, else the parent."""
        return self._stack[-1].run_id if self._stack else self.run_id

    def find_stage(self, name: str) -> Any | None:
        """The latest nested run called ``name`` under the current run (an mlflow Run), or None."""
        if "'" in name:
            raise ValueError(f"stage name {name!r}: quotes are not allowed")
        parent = self.active_run_id
        runs = self.client.search_runs(
            [self.experiment_id],
            filter_string=f"tags.`{PARENT_TAG}` = '{parent}' and tags.`{STAGE_TAG}` = '{name}'",
            order_by=["attributes.start_time DESC"],
            max_results=1,
        )
        return runs[0] if runs else None

    def stage_done(self, name: str) -> bool:
        """True when a stage called ``name`` finished under the current run (a resumed job skips it)."""
        run = self.find_stage(name)
        return run is not None and run.info.status == "FINISHED"

    @contextlib.contextmanager
    def stage(self, name: str, params: dict[str, Any] | None = None) -> Iterator[Stage]:
        """A nested run for one stage; continues an unfinished one of that name under the same parent.

        ``params`` (flattened, see :meth:`log_params`) say what makes this stage what it is (a variant,
        an iteration, a role); the run carries the source tags. Ends FINISHED, or FAILED (KILLED on
        Ctrl-C) when the block raises.
        """
        previous = self.find_stage(name)
        if previous is not None and previous.info.status != "FINISHED":
            run_id, resumed = previous.info.run_id, True
            self.client.update_run(run_id, status="RUNNING")
            self._tag_missing(previous)
        else:
            tags = {**self.source, PARENT_TAG: self.active_run_id, STAGE_TAG: name}
            run = self.client.create_run(self.experiment_id, run_name=name, tags=tags)
            run_id, resumed = run.info.run_id, False
        stage = Stage(name=name, run_id=run_id, resumed=resumed)
        self._stack.append(stage)
        status = "FAILED"
        try:
            if params:
                self.log_params(params)
            yield stage
            status = "FINISHED"
        except KeyboardInterrupt:
            status = "KILLED"
            raise
        finally:
            self._stack.pop()
            self.client.set_terminated(run_id, status=status)

    # -------------------------------------------------------------- logging

    def log_params(self, params: Mapping[str, Any]) -> None:
        """Log flattened params (values as strings cut to MLflow's limit); a value already logged
        unchanged is skipped, so a resumed run may log its config again."""
        flat = flatten(dict(params))
        flat = {k[:MAX_ENTITY_KEY_LENGTH]: str(v)[:MAX_PARAM_VAL_LENGTH] for k, v in flat.items()}
        logged = self.client.get_run(self.active_run_id).data.params
        for key, value in flat.items():
            if key in logged and logged[key] != value:
                raise ValueError(
                    f"param {key!r} of run {self.active_run_id} is already {logged[key]!r}; "
                    f"MLflow params are immutable, cannot log {value!r}"
                )
        fresh = [Param(k, v) for k, v in flat.items() if k not in logged]
        for i in range(0, len(fresh), MAX_PARAMS_TAGS_PER_BATCH):
            self.client.log_batch(self.active_run_id, params=fresh[i : i + MAX_PARAMS_TAGS_PER_BATCH])

    def log_config(self, cfg: Any, name: str = "config.yaml") -> None:
        """Log a config (dataclass, OmegaConf or dict) as a YAML artifact and as flattened params."""
        plain = to_plain(cfg)
        self.log_text(yaml.safe_dump(plain, sort_keys=False), name)
        self.log_params(flatten(plain))

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        """Log numeric metrics at ``step`` (0 when None)."""
        now = int(time.time() * 1000)
        batch = [Metric(k, float(v), now, step or 0) for k, v in metrics.items()]
        self.client.log_batch(self.active_run_id, metrics=batch)

    def log_figure(self, fig: Any, name: str) -> None:
        """Log a matplotlib (or plotly) figure as the artifact ``name`` (e.g. ``plots/loss.png``)."""
        self.client.log_figure(self.active_run_id, fig, name)

    def log_file(self, path: str | os.PathLike, artifact_path: str | None = None) -> None:
        """Copy a local file (or directory) into the run's artifacts, under ``artifact_path``."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"log_file: {path} does not exist")
        if path.is_dir():
            self.client.log_artifacts(self.active_run_id, str(path), artifact_path)
        else:
            self.client.log_artifact(self.active_run_id, str(path), artifact_path)

    def log_text(self, text: str, name: str) -> None:
        """Log a string as the artifact ``name`` (e.g. ``notes/summary.md``)."""
        self.client.log_text(self.active_run_id, text, name)

    def end(self, status: str = "FINISHED") -> None:
        """End the parent run with ``status`` (FINISHED, FAILED or KILLED)."""
        if status not in ("FINISHED", "FAILED", "KILLED"):
            raise ValueError(f"end(status={status!r}): expected FINISHED, FAILED or KILLED")
        self.client.set_terminated(self.run_id, status=status)

    def __enter__(self) -> Tracker:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.end("FINISHED")
        else:
            self.end("KILLED" if issubclass(exc_type, KeyboardInterrupt) else "FAILED")


def run_status(run_id: str) -> str:
    """The status of a run in the current store (RUNNING, FINISHED, FAILED, KILLED)."""
    status = MlflowClient(tracking_uri=tracking_uri()).get_run(run_id).info.status
    return RunStatus.to_string(status) if isinstance(status, int) else status
