"""Where ela keeps its state: ``ELA_HOME`` (runs, checkpoints, recordings, the MLflow store)."""

from __future__ import annotations

import os
from pathlib import Path

DEFAULT_HOME = ".ela"


def ela_home() -> str:
    """The absolute ``ELA_HOME``: a local path or a shared-storage URI (``s3://…``).

    Defaults to ``./.ela`` resolved against the current directory, so that a job started with
    ``ray job submit --working-dir .`` still writes to the submitter's home when the submitter
    passes ``ELA_HOME`` on (the cluster helpers do).
    """
    value = os.environ.get("ELA_HOME") or DEFAULT_HOME
    if "://" in value:
        return value.rstrip("/")
    return str(Path(value).expanduser().resolve())


def local_home() -> Path:
    """``ELA_HOME`` as a local directory, created if missing; an error for a remote URI."""
    home = ela_home()
    if "://" in home:
        raise ValueError(f"ELA_HOME={home!r} is a remote URI; this operation needs a local directory")
    path = Path(home)
    path.mkdir(parents=True, exist_ok=True)
    return path
