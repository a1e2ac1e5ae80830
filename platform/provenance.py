"""Where a result came from: the installed ela version and the git commit of the source tree.

A job submitted with ``ray job submit --working-dir .`` runs in an upload without ``.git``: the
submitter passes its commit in ``COMMIT_ENV`` (platform/cluster.py ``job_runtime_env``), which
:func:`git_commit` answers first."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

DISTRIBUTION = "ela-robotics"  # pyproject's [project].name; the import name is ela
_SOURCE = Path(__file__).resolve().parents[1]  # the repo root, which is the ela package
COMMIT_ENV = "ELA_GIT_COMMIT"  # the submitter's commit, for a job that runs without the checkout


@functools.cache
def ela_version() -> str:
    """The installed distribution's version, or "unknown" when ela runs from an uninstalled tree."""
    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        return "unknown"


def git_commit() -> str | None:
    """The commit the running source was checked out at (with "-dirty" when files differ from it):
    ``COMMIT_ENV`` when set, else asked of git; None outside a git work tree (an installed wheel, an
    upload without ``.git``) or without git."""
    return os.environ.get(COMMIT_ENV) or _checkout_commit()


@functools.cache
def _checkout_commit() -> str | None:
    if not (_SOURCE / ".git").exists():
        return None
    try:
        head = subprocess.run(
            ["git", "-C", str(_SOURCE), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5
        )
        dirty = subprocess.run(
            ["git", "-C", str(_SOURCE), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")


def entry_point() -> str:
    """The script this process runs: a Python file of the source tree relative to its root
    (``orchestration/gst_iter.py``; as given when relative, as in a Ray job's upload), else its file
    name (``ela``, ``pytest``)."""
    arg = sys.argv[0] if sys.argv and sys.argv[0] else "python"
    path = Path(arg)
    if not path.is_absolute():
        return path.as_posix() if path.suffix == ".py" else path.name
    resolved = path.resolve()
    if resolved.suffix == ".py" and resolved.is_relative_to(_SOURCE):
        return resolved.relative_to(_SOURCE).as_posix()
    return path.name


def provenance() -> dict[str, str]:
    """``{"ela_version", "git_commit"}`` (the commit only when known), as strings for metadata."""
    out = {"ela_version": ela_version()}
    commit = git_commit()
    if commit:
        out["git_commit"] = commit
    return out
