"""What ``resume=<run id>`` checks before a job starts Ray or touches MLflow: that the run is one under
``<ELA_HOME>/runs``, and that the config given now is the one the run started with (``config.json`` in
its run directory), except the keys a resume may change: ``resume`` itself, where progress goes
(``telemetry``, ``bus.*``), which checkpoints are copied to MLflow (``checkpoint_artifacts_mb``; a run
from before that key lacks it) and what a driver adds (GST: ``findings.*``, to recompute the findings of a
finished run with other runs' ids). A key the run's config lacks (ela gained it later) counts as
unchanged when it is at its schema default. Every refusal is one :class:`ResumeError` line naming the run.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from mlflow.exceptions import MlflowException
from mlflow.tracking import MlflowClient

from ela.platform.config import to_dict
from ela.platform.home import ela_home
from ela.platform.store import RUNS, RunStore, StoreError, check_run_id, list_runs
from ela.platform.tracking import flatten, tracking_uri

CONFIG = "config.json"  # in the run directory: the job's config as it started
# keys (and their sub-keys) any resume may change
MAY_CHANGE = ("resume", "telemetry", "bus", "checkpoint_artifacts_mb")
SHOWN = 6  # differing keys named in the message, the rest counted


class ResumeError(ValueError):
    """A ``resume=<run id>`` that cannot continue: an unknown run, another config, a finished run that
    would need a new stage. The message is one line naming the run."""


def check_resume(cfg: Any, may_change: Sequence[str] = MAY_CHANGE) -> RunStore:
    """The run directory of ``cfg.resume`` if the run exists and ``cfg`` (a job's config dataclass) is
    its logged config up to the keys in ``may_change`` (each with its sub-keys); else ResumeError."""
    run_id, home = cfg.resume, ela_home()
    runs = f"{home}/{RUNS}"
    try:
        check_run_id(run_id)
    except StoreError as e:
        raise ResumeError(f"resume={run_id!r}: {e} (runs live in {runs})") from None
    known = list_runs(home)
    if run_id not in known:
        latest = f"; the latest there: {', '.join(known[-3:])}" if known else "; it holds no runs"
        raise ResumeError(f"resume={run_id}: no run {run_id} in {runs} (ELA_HOME/runs){latest}")
    store = RunStore(run_id)
    logged, where = started_config(store)
    if logged is None:
        raise ResumeError(f"resume={run_id}: the run has no logged config ({where}), so this config cannot "
                          "be checked against it; start a new job")  # fmt: skip
    differ = config_diff(logged, to_dict(cfg), may_change, _defaults(cfg))
    if differ:
        more = f" and {len(differ) - SHOWN} more" if len(differ) > SHOWN else ""
        raise ResumeError(
            f"resume={run_id}: the config differs from the one the run started with ({where}) at "
            f"{len(differ)} key(s): {', '.join(differ[:SHOWN])}{more}; give the run's preset and overrides "
            f"again (a resume may change only {', '.join(may_change)} and their sub-keys)"
        )
    return store


def started_config(store: RunStore) -> tuple[dict | None, str]:
    """(the config run ``store`` started with, where it was read): its ``config.json``, or for a run
    from before that file, the ``config.yaml`` artifact of its MLflow run; (None, where it looked)."""
    if store.exists(CONFIG):
        return store.read_json(CONFIG), store.path(CONFIG)
    uri = tracking_uri()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            path = MlflowClient(tracking_uri=uri).download_artifacts(store.run_id, "config.yaml", tmp)
            return yaml.safe_load(Path(path).read_text()), f"config.yaml of MLflow run {store.run_id}"
    except (MlflowException, OSError, yaml.YAMLError):
        return None, f"{store.path(CONFIG)} or config.yaml of MLflow run {store.run_id} in {uri}"


def config_diff(
    logged: Mapping[str, Any],
    given: Mapping[str, Any],
    may_change: Sequence[str],
    defaults: Mapping[str, Any] | None = None,
) -> list[str]:
    """``key (started X, now Y)`` for each dotted key (list items as ``key.0``) whose value differs between
    the two configs (plain nested dicts), ``preset`` first (it explains the others), then sorted; keys in
    ``may_change`` and their sub-keys left out, and so is a key ``logged`` lacks whose value in ``given``
    is its value in ``defaults`` (the schema's defaults: a key ela gained after the run started)."""
    before, now, default = (
        flatten(json.loads(json.dumps(c or {}, default=str))) for c in (logged, given, defaults)
    )
    out = []
    for key in sorted(set(before) | set(now), key=lambda k: (k != "preset", k)):
        if any(key == k or key.startswith(f"{k}.") for k in may_change):
            continue
        a, b = before.get(key, "<absent>"), now.get(key, "<absent>")
        if a == "<absent>" and key in default and default[key] == b:
            continue
        if a != b:
            out.append(f"{key} (started {_short(a)}, now {_short(b)})")
    return out


def _defaults(cfg: Any) -> dict | None:
    """The defaults of ``cfg``'s schema as a plain dict, or None where the schema has required keys."""
    try:
        return to_dict(type(cfg)())
    except (TypeError, ValueError):
        return None


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
