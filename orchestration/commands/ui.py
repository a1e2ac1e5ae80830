"""``ela ui``: the MLflow UI on 127.0.0.1 against ela's tracking store and artifact root."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

DEFAULT_PORT = 5000  # `ela ui --port`; the links the job commands print assume it
HOST = "127.0.0.1"


def ui_command(port: int = DEFAULT_PORT, host: str = HOST) -> list[str]:
    """The ``mlflow ui`` argument list for the current ELA_HOME / MLFLOW_TRACKING_URI store."""
    from ela.platform.tracking import artifact_root, tracking_uri  # mlflow: only when the UI starts

    uri = tracking_uri()
    if uri.startswith(("http://", "https://")):
        raise ValueError(f"MLFLOW_TRACKING_URI={uri!r} is already a server: open it in a browser")
    cmd = [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", uri]
    cmd += ["--default-artifact-root", artifact_root(), "--host", host, "--port", str(port)]
    return cmd


def ui_url(port: int = DEFAULT_PORT, host: str = HOST) -> str:
    """Where the MLflow UI is: the tracking server of ``MLFLOW_TRACKING_URI`` when it is one, else
    what ``ela ui --port <port>`` serves."""
    uri = os.environ.get("MLFLOW_TRACKING_URI", "")
    return uri.rstrip("/") if uri.startswith(("http://", "https://")) else f"http://{host}:{port}"


def run_url(run_id: str, port: int = DEFAULT_PORT, host: str = HOST) -> str:
    """The MLflow UI page of run ``run_id`` (its ``/runs/<id>`` route finds the experiment itself)."""
    return f"{ui_url(port, host)}/#/runs/{run_id}"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=int, default=5000, help="HTTP port on 127.0.0.1")
    parser.add_argument("--host", default="127.0.0.1", help="bind address (keep 127.0.0.1)")


def run(args: argparse.Namespace) -> int:
    cmd = ui_command(args.port, args.host)
    print(f"mlflow ui on {ui_url(args.port, args.host)} (store {cmd[5]}); Ctrl-C stops it", flush=True)
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 0
