"""``ela ui``: the MLflow UI on 127.0.0.1 against ela's tracking store and artifact root."""

from __future__ import annotations

import argparse
import subprocess
import sys

from ela.platform.tracking import artifact_root, tracking_uri


def ui_command(port: int = 5000, host: str = "127.0.0.1") -> list[str]:
    """The ``mlflow ui`` argument list for the current ELA_HOME / MLFLOW_TRACKING_URI store."""
    uri = tracking_uri()
    if uri.startswith(("http://", "https://")):
        raise ValueError(f"MLFLOW_TRACKING_URI={uri!r} is already a server: open it in a browser")
    cmd = [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", uri]
    cmd += ["--default-artifact-root", artifact_root(), "--host", host, "--port", str(port)]
    return cmd


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=int, default=5000, help="HTTP port on 127.0.0.1")
    parser.add_argument("--host", default="127.0.0.1", help="bind address (keep 127.0.0.1)")


def run(args: argparse.Namespace) -> int:
    cmd = ui_command(args.port, args.host)
    print(f"mlflow ui on http://{args.host}:{args.port} (store {cmd[5]}); Ctrl-C stops it", flush=True)
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 0
