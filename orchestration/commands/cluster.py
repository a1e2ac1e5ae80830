"""``ela cluster up|down|status|address|runtime-env``: the local Ray cluster of this ELA_HOME."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from ela.platform import cluster


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    up = sub.add_parser("up", help="start the Ray head on 127.0.0.1 (no-op when it already runs)")
    defaults = cluster.ClusterConfig()
    up.add_argument("--num-cpus", type=int, default=defaults.num_cpus, help="CPUs to offer (default: all)")
    up.add_argument("--port", type=int, default=defaults.port, help="GCS port, 0 = a free one")
    up.add_argument("--dashboard-port", type=int, default=defaults.dashboard_port, help="0 = a free one")
    up.add_argument("--host", default=defaults.host, help="address every Ray server binds to")
    up.add_argument("--temp-dir", default=defaults.temp_dir, help="Ray session root (default under ELA_HOME)")
    up.add_argument("--object-store-mb", type=int, default=defaults.object_store_memory_mb, help="MiB")
    sub.add_parser("down", help="stop the cluster `up` started, and nothing else")
    sub.add_parser("status", help="address, dashboard, CPUs and alive nodes, or 'not running'")
    sub.add_parser("address", help="print the dashboard URL, for `ray job submit --address`")
    env = sub.add_parser("runtime-env", help="print the job runtime env JSON, for --runtime-env-json")
    env.add_argument("--working-dir", default=".", help="the directory passed to --working-dir")
    submit = sub.add_parser("submit", help="ray job submit ENTRYPOINT with the address and runtime env")
    submit.add_argument("--working-dir", default=".", help="the directory uploaded for the job")
    submit.add_argument("entrypoint", nargs=argparse.REMAINDER, help="-- python DRIVER.py [key=value ...]")


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except (RuntimeError, ValueError) as e:  # a failed `ray start`, a bad record: say it, no traceback
        print(f"ela cluster {args.action}: {e}", file=sys.stderr)
        return 1


def _run(args: argparse.Namespace) -> int:
    if args.action == "up":
        cfg = cluster.ClusterConfig(
            num_cpus=args.num_cpus,
            port=args.port,
            dashboard_port=args.dashboard_port,
            host=args.host,
            temp_dir=args.temp_dir,
            object_store_memory_mb=args.object_store_mb,
        )
        info = cluster.up(cfg)
        verb = "started" if info.started else "already running"
        print(f"ray cluster {verb}: address {info.address}, dashboard {info.dashboard_url}")
        print(f"session {info.session_dir}; stop it with `ela cluster down`")
        return 0
    if args.action == "down":
        pids = cluster.down()
        print(f"ray cluster stopped ({len(pids)} processes)" if pids else "ray cluster: nothing to stop")
        return 0
    if args.action == "status":
        return 0 if cluster.status() is not None else 1
    if args.action == "address":
        info = cluster.running_cluster()
        if info is None:
            print(f"no running Ray cluster recorded in {cluster.record_path()}: run `ela cluster up`")
            return 1
        print(info.dashboard_url)
        return 0
    if args.action == "submit":
        entrypoint = args.entrypoint[1:] if args.entrypoint[:1] == ["--"] else args.entrypoint
        return subprocess.call(cluster.submit_command(entrypoint, args.working_dir))
    print(json.dumps(cluster.job_runtime_env(args.working_dir)))
    return 0
