"""A two-node Ray cluster on 127.0.0.1 running the smoke jobs (test_two_nodes.py runs this script).

Run inside a network namespace of its own (``unshare -rn``): on Linux, Ray lets a second node join only
with ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=1``, and then swaps 127.0.0.1 for the machine's address unless
loopback is the only interface there is. In the namespace it is, so both nodes and every job stay on
127.0.0.1 and nothing is reachable from outside. Usage:

    unshare -rn python two_nodes.py WORK_DIR JOB [JOB ...]     (JOB: gst, prograsp, cliprt)

The head is ``ela cluster up`` (2 CPUs); the second node joins with ``ray start --address`` (2 CPUs);
``RAY_scheduler_spread_threshold=0`` makes Ray spread actors over the nodes instead of packing the head
first. Each job is submitted with ``ray job submit`` as a user submits it; the script then lists the
actors the job created and the node each ran on, and writes ``WORK_DIR/result.json``:
{"nodes": [node ids], "jobs": {JOB: {"ok", "actor_nodes": {class: [node ids]}, "log_tail"}}}.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from ela.platform.cluster import default_temp_dir

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[2]
DRIVERS = {
    "gst": "orchestration/gst_iter.py",
    "prograsp": "orchestration/prograsp_eval.py",
    "cliprt": "orchestration/cliprt_ablation.py",
}


def run(cmd: list[str], env: dict, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)


def ok(cmd: list[str], env: dict, timeout: float = 300) -> str:
    proc = run(cmd, env, timeout)
    if proc.returncode != 0:
        raise SystemExit(f"{cmd} exited {proc.returncode}:\n{(proc.stdout + proc.stderr)[-4000:]}")
    return proc.stdout


def listed(cmd: list[str], env: dict) -> list[dict]:
    """The JSON list a ``ray list ...`` command prints (after any warning lines)."""
    out = ok(cmd + ["--format", "json"], env)
    start = out.find("[")
    try:
        return json.loads(out[start:]) if start >= 0 else []
    except ValueError:
        raise SystemExit(f"{cmd}: no JSON list in its output:\n{out[-2000:]}") from None


def stop_node(temp_dir: str, session_id: int) -> None:
    """Stop the second node's daemons: those naming its folder or in the session ``ray start`` made
    (not `ray stop`: it would stop every Ray process on the machine, the namespaces share the pids)."""
    from ela.platform.cluster import _psutil, cluster_processes

    psutil = _psutil()
    procs = cluster_processes(temp_dir, session_id)
    for proc in procs:
        with contextlib.suppress(psutil.Error):
            proc.terminate()
    _, alive = psutil.wait_procs(procs, timeout=10)
    for proc in alive:
        with contextlib.suppress(psutil.Error):
            proc.kill()


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(work: Path, jobs: list[str]) -> None:
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    env = {**os.environ, "ELA_HOME": str(work / "home"), "RAY_AUTH_TOKEN_PATH": str(work / "ray_token")}
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    env["RAY_scheduler_spread_threshold"] = "0"
    for key in ("RAY_ADDRESS", "MLFLOW_TRACKING_URI", "RAY_AUTH_TOKEN"):
        env.pop(key, None)
    ela, ray = str(BIN / "ela"), str(BIN / "ray")
    ok([ela, "cluster", "up", "--num-cpus", "2", "--port", "0", "--dashboard-port", "0"], env)
    record = json.loads((work / "home" / "cluster.json").read_text())
    node_env = {**env, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "1", "RAY_USAGE_STATS_ENABLED": "0"}
    join = [ray, "start", "--address", record["address"], "--node-ip-address", "127.0.0.1", "--num-cpus", "2"]
    # a session folder of its own: two nodes' runtime-env agents in one folder delete each other's
    # unpacked working_dir under a running driver
    node_dir = default_temp_dir(str(work / "node2"))  # short enough for Ray's unix socket paths
    join += ["--temp-dir", node_dir, "--disable-usage-stats"]
    join += ["--dashboard-agent-listen-port", str(free_port())]
    join += ["--metrics-export-port", str(free_port()), "--runtime-env-agent-port", str(free_port())]
    worker_node = subprocess.Popen(join, cwd=REPO, env=node_env, start_new_session=True)
    result: dict = {"jobs": {}}
    try:
        if worker_node.wait(timeout=300) != 0:
            raise SystemExit("the second node did not start (ray start --address)")
        address = ok([ela, "cluster", "address"], env).strip()
        nodes = listed([ray, "list", "nodes", "--address", address], env)
        result["nodes"] = sorted(n["node_id"] for n in nodes if n["state"] == "ALIVE")
        runtime_env = ok([ela, "cluster", "runtime-env"], env).strip()
        for job in jobs:
            submit = [ray, "job", "submit", "--address", address, "--working-dir", "."]
            submit += ["--runtime-env-json", runtime_env, "--", "python", DRIVERS[job], "preset=smoke"]
            try:
                proc = run(submit, env, timeout=600)
            except subprocess.TimeoutExpired as e:  # say which job hung (a lease no node can hold, ...)
                out = (e.stdout or b"") + (e.stderr or b"")
                out = out.decode(errors="replace") if isinstance(out, bytes) else out
                proc = subprocess.CompletedProcess(submit, 124, out + "\n[timed out after 600 s]", "")
            log = proc.stdout + proc.stderr
            (work / f"{job}.log").write_text(log)
            found = re.search(r"raysubmit_[A-Za-z0-9]+", log)
            actor_nodes: dict[str, set[str]] = {}
            if found:
                jobs_now = listed([ray, "list", "jobs", "--address", address], env)
                job_id = next(j["job_id"] for j in jobs_now if j.get("submission_id") == found.group(0))
                actors = listed([ray, "list", "actors", "--address", address, "--filter", f"job_id={job_id}",
                                 "--limit", "10000"], env)  # fmt: skip
                for actor in actors:
                    actor_nodes.setdefault(actor["class_name"], set()).add(actor["node_id"])
            result["jobs"][job] = {
                "ok": proc.returncode == 0,
                "actor_nodes": {k: sorted(v) for k, v in actor_nodes.items()},
                "log_tail": log[-3000:],
            }
    finally:
        run([ela, "cluster", "down"], env, 300)
        stop_node(node_dir, worker_node.pid)
        if not node_dir.startswith(str(work)):
            shutil.rmtree(node_dir, ignore_errors=True)
        (work / "result.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    main(Path(sys.argv[1]), sys.argv[2:])
