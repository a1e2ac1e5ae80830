"""The cluster helpers on a real local Ray: actor pools, the job runtime env, tokens, connect errors, and
`ela cluster up` / `down` with every listening socket on loopback."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ela.platform import cluster, provenance
from ela.platform.provenance import COMMIT_ENV


class Squarer:
    """A tiny actor: squares numbers and says which process did it."""

    def square(self, x: int) -> tuple[int, int]:
        return x * x, os.getpid()


def test_actor_pool_maps_work_over_two_actors(ray_local) -> None:
    ray = ray_local
    from ray.util import ActorPool

    assert ray.cluster_resources()["CPU"] == 2.0
    actors = [ray.remote(num_cpus=1)(Squarer).remote() for _ in range(2)]
    pool = ActorPool(actors)
    out = list(pool.map(lambda actor, x: actor.square.remote(x), range(10)))
    assert [value for value, _ in out] == [x * x for x in range(10)]
    assert len({pid for _, pid in out}) == 2  # both actors did work, each in its own process
    for actor in actors:
        ray.kill(actor)


def test_default_temp_dir_stays_short_for_unix_sockets() -> None:
    assert cluster.default_temp_dir("/h") == "/h/ray"
    long_home = "/tmp/pytest-of-someone/pytest-123/test_something_long0/ela"
    short = cluster.default_temp_dir(long_home)
    assert short.startswith("/tmp/ela-ray-") and len(short) <= cluster.MAX_TEMP_DIR_CHARS
    assert short == cluster.default_temp_dir(long_home) != cluster.default_temp_dir(long_home + "2")


def test_cluster_processes_match_our_temp_dir_only() -> None:
    assert cluster._names(["raylet", "--temp_dir=/t/ray"], "/t/ray")
    assert cluster._names(["gcs_server", "--log_dir=/t/ray/session_1/logs"], "/t/ray")
    assert not cluster._names(["raylet", "--temp_dir=/t/ray2"], "/t/ray")
    assert not cluster._names(["gcs_server", "--log_dir=/t/ray2/session_1/logs"], "/t/ray")
    assert not cluster._names(["raylet", "--temp_dir=/x/t/ray", "/x/t/ray/s/sockets"], "/t/ray")


def test_job_runtime_env_carries_home_and_store(ela_home: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("MLFLOW_TRACKING_URI")
    env = cluster.job_runtime_env(str(tmp_path))
    assert env["env_vars"]["ELA_HOME"] == str(ela_home)
    assert env["env_vars"]["MLFLOW_TRACKING_URI"] == f"sqlite:///{ela_home}/mlflow.db"
    assert env["env_vars"][cluster.RAY_CLUSTER_ENV] == "0"  # no record, no RAY_ADDRESS: the loopback cluster
    assert {".venv", ".git", ".ela", "__pycache__", "/ela"} <= set(env["excludes"])
    outside = cluster.job_runtime_env(str(tmp_path / "elsewhere"))
    assert "/ela" not in outside["excludes"]  # ELA_HOME is not inside that working dir
    json.dumps(env)  # what `ela cluster runtime-env` prints must be JSON
    # .git stays out of the upload, so the job learns the submitter's commit from its env (the MLflow tags)
    monkeypatch.setenv(COMMIT_ENV, "0123abc")
    assert cluster.job_runtime_env(str(tmp_path))["env_vars"][COMMIT_ENV] == "0123abc"
    monkeypatch.delenv(COMMIT_ENV)
    monkeypatch.setattr(provenance, "_checkout_commit", lambda: None)  # an installed wheel: no commit known
    assert COMMIT_ENV not in cluster.job_runtime_env(str(tmp_path))["env_vars"]


def _python(code: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    # A fresh process: Ray's token loader caches per process, and the session's Ray must not see these.
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)


def test_ensure_token_creates_a_private_file_and_keeps_an_existing_one(tmp_path: Path) -> None:
    path = tmp_path / "auth" / "token"
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(path)}
    env.pop("RAY_AUTH_TOKEN", None)
    code = "from ela.platform.cluster import ensure_token; print(ensure_token())"
    first = _python(code, env)
    assert first.returncode == 0, first.stderr
    token = path.read_text()
    assert len(token) == 64 and int(token, 16) >= 0  # 256 bits, hex
    assert path.stat().st_mode & 0o777 == 0o600
    assert token not in first.stdout + first.stderr  # never printed
    assert _python(code, env).returncode == 0 and path.read_text() == token


def test_connect_without_a_cluster_says_to_run_ela_cluster_up(tmp_path: Path) -> None:
    env = {**os.environ, "ELA_HOME": str(tmp_path / "home")}
    env.pop("RAY_ADDRESS", None)
    result = _python("from ela.platform.cluster import connect; connect()", env)
    assert result.returncode != 0
    assert "ela cluster up" in result.stderr and "RuntimeError" in result.stderr


# Prints the addresses that this process and its descendants (an in-process Ray's daemons) listen on.
_LISTEN_IPS = """
from ela.platform.cluster import _psutil
psutil = _psutil()
me = psutil.Process()
ips = set()
for proc in [me, *me.children(recursive=True)]:
    try:
        ips |= {c.laddr.ip for c in proc.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN}
    except psutil.Error:
        pass
print("LISTEN", " ".join(sorted(ips)))
"""


@pytest.mark.slow  # a Ray of its own in a subprocess
def test_connect_local_ok_starts_an_in_process_ray_on_loopback(tmp_path: Path) -> None:
    env = {**os.environ, "ELA_HOME": str(tmp_path / "home")}
    env.pop("RAY_ADDRESS", None)
    env.pop(cluster.RAY_CLUSTER_ENV, None)  # and ray imported before ela: connect() must still bind loopback
    code = "import ray; from ela.platform.cluster import connect; connect(local_ok=True, num_cpus=1)\n"
    code += "print('CPUS', ray.cluster_resources()['CPU'], ray.get(ray.remote(lambda: 6 * 7).remote()))"
    result = _python(code + _LISTEN_IPS, env)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "CPUS 1.0 42" in result.stdout
    ips = next(line.split()[1:] for line in result.stdout.splitlines() if line.startswith("LISTEN"))
    assert ips and all(cluster.is_loopback(ip) for ip in ips), ips


def test_loopback_hosts_and_the_variable_for_them() -> None:
    for host in ("127.0.0.1", "127.3.4.5", "localhost", "::1", "[::1]", "::ffff:127.0.0.1"):
        assert cluster.is_loopback(host) and cluster.ray_host_env(host) == {cluster.RAY_CLUSTER_ENV: "0"}
    for host in ("192.0.2.2", "0.0.0.0", "::", "head", "::ffff:10.0.0.1"):
        assert not cluster.is_loopback(host) and cluster.ray_host_env(host) == {cluster.RAY_CLUSTER_ENV: "1"}
    hosts = {
        "127.0.0.1:6379": "127.0.0.1",
        "[::1]:6379": "::1",
        "http://127.0.0.1:8265": "127.0.0.1",
        "ray://head:10001": "head",
        "10.0.0.5:6379": "10.0.0.5",
    }
    assert {a: cluster.address_host(a) for a in hosts} == hosts
    assert cluster.address_host("") is cluster.address_host("auto") is cluster.address_host("local") is None


def test_ela_sets_the_variable_before_ray_is_imported() -> None:
    env = {**os.environ}
    for key in ("RAY_ADDRESS", cluster.RAY_CLUSTER_ENV):
        env.pop(key, None)
    code = "import os, sys, ela.orchestration\n"
    code += f"print(os.environ.get({cluster.RAY_CLUSTER_ENV!r}), 'ray' in sys.modules)"
    assert _python(code, env).stdout.split() == ["0", "False"]  # the `ela` command and every driver
    assert _python(code, {**env, "RAY_ADDRESS": "10.0.0.5:6379"}).stdout.split() == ["1", "False"]
    assert _python(code, {**env, cluster.RAY_CLUSTER_ENV: "1"}).stdout.split() == ["1", "False"]


def test_connect_to_an_address_where_nothing_listens_fails_at_once(tmp_path: Path) -> None:
    env = {**os.environ, "ELA_HOME": str(tmp_path / "home")}
    env["RAY_ADDRESS"] = f"127.0.0.1:{cluster.free_port()}"  # free: nothing listens there
    start = time.monotonic()
    result = _python("from ela.platform.cluster import connect; connect()", env)
    assert result.returncode != 0 and time.monotonic() - start < 60  # ray.init alone waits for minutes
    assert "RuntimeError: no Ray cluster accepts connections at 127.0.0.1:" in result.stderr
    assert "ela cluster up" in result.stderr


def test_status_and_down_when_nothing_runs(ela_home: Path, capsys: pytest.CaptureFixture) -> None:
    assert cluster.status() is None
    assert "not running" in capsys.readouterr().out
    assert cluster.down() == []
    with pytest.raises(RuntimeError, match="ela cluster up"):
        cluster.dashboard_address()


# The servers of a running `ela cluster up`: a fragment of each one's command line.
CLUSTER_SERVERS = {
    "gcs": "gcs_server",
    "raylet": "raylet/raylet",
    "dashboard": "dashboard/dashboard.py",
    "autoscaler monitor": "autoscaler/_private/monitor.py",
    "dashboard agent": "ray::DashboardAgent",
    "runtime-env agent": "ray::RuntimeEnvAgent",
    "ray client server": "ray.util.client.server",
}


@pytest.mark.slow  # a whole `ela cluster up` and `down`: 25-30 s
def test_cluster_up_listens_on_loopback_only_and_down_stops_every_process(tmp_path: Path) -> None:
    env, record = _cluster_up(tmp_path)
    try:
        procs = _session_processes(record)
        listeners = _listeners(procs)
        assert {server for server, _, _ in listeners} == set(CLUSTER_SERVERS), listeners
        exposed = [entry for entry in listeners if not cluster.is_loopback(entry[1])]
        assert exposed == [], f"listening beyond loopback: {exposed}"

        # A driver that imports ray before ela and lacks the variable still reaches the loopback cluster.
        code = "import ray; from ela.platform.cluster import connect; connect(); "
        code += "print('CPUS', ray.cluster_resources()['CPU'])"
        driver = _python(code, {**env, "RAY_ADDRESS": record["address"]})
        assert "CPUS 1.0" in driver.stdout, driver.stderr[-3000:]
    finally:
        _cluster_down(env, record)
    assert [p.pid for p in procs if cluster._alive(p)] == []  # the Ray client server too


def _host_address() -> str | None:
    """An IPv4 address of this machine that is not loopback, or None."""
    for addresses in cluster._psutil().net_if_addrs().values():
        for addr in addresses:
            if addr.family == socket.AF_INET and not cluster.is_loopback(addr.address):
                return addr.address
    return None


@pytest.mark.slow  # a whole `ela cluster up` and `down`: 25-30 s
@pytest.mark.skipif(_host_address() is None, reason="this machine has no address but loopback")
def test_cluster_up_on_another_host_opens_these_ports_behind_the_token(tmp_path: Path) -> None:
    host = str(_host_address())
    env, record = _cluster_up(tmp_path, "--host", host)
    try:
        listeners = _listeners(_session_processes(record))
        scopes = {(server, _scope(ip, host)) for server, ip, _ in listeners}
        assert scopes == {  # README "Pointing ela elsewhere" lists these
            ("gcs", "all"),
            ("raylet", "all"),  # node manager and object manager
            ("dashboard", "host"),  # dashboard and job API
            ("dashboard", "all"),  # its metrics (DASHBOARD_METRIC_PORT)
            ("autoscaler monitor", "all"),  # its metrics (AUTOSCALER_METRIC_PORT)
            ("dashboard agent", "all"),  # gRPC, and metrics export
            ("dashboard agent", "host"),  # HTTP (--dashboard-agent-listen-port), on 127.0.0.1 too
            ("dashboard agent", "loopback"),
            ("runtime-env agent", "host"),
            ("ray client server", "host"),  # on 127.0.0.1 too
            ("ray client server", "loopback"),
        }, listeners
        answers = {}  # (server, port) -> what it says to a caller without the token
        for server, ip, port in listeners:
            target = "127.0.0.1" if cluster.is_loopback(ip) else host
            answers[(server, port)] = _http(target, port) or _grpc(target, port)
        refused = {k: a for k, a in answers.items() if a["refused"]}
        assert refused == answers, f"answers without the token: {answers}"
        # ... except gRPC health checks and server reflection (README says so)
        assert {s for (s, _), a in answers.items() if a.get("open")} == {"gcs", "raylet"}, answers
    finally:
        _cluster_down(env, record)


def _scope(ip: str, host: str) -> str:
    if cluster.is_loopback(ip):
        return "loopback"
    if ip in ("0.0.0.0", "::"):
        return "all"
    return "host" if ip in (host, f"::ffff:{host}") else ip


def _http(host: str, port: int) -> dict | None:
    """What an HTTP GET of /api/version without a token gets; None when the port does not speak HTTP."""
    import http.client

    conn = http.client.HTTPConnection(host, port, timeout=5)
    try:
        conn.request("GET", "/api/version")
        status = conn.getresponse().status
    except (http.client.HTTPException, OSError):
        return None
    finally:
        conn.close()
    return {"http": status, "refused": status == 401}


# One Ray RPC of each gRPC server (GCS, raylet's node and object managers, dashboard agent, client server).
RAY_RPCS = [
    "/ray.rpc.NodeInfoGcsService/GetAllNodeInfo",
    "/ray.rpc.NodeManagerService/GetResourceLoad",
    "/ray.rpc.ObjectManagerService/Pull",
    "/ray.rpc.ReporterService/GetTraceback",
    "/ray.rpc.RayletDriver/ClusterInfo",
]
HEALTH = "/grpc.health.v1.Health/Check"
REFLECTION = "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo"


def _grpc(host: str, port: int) -> dict:
    """The status of each RAY_RPCS call (empty request) without a token: refused when at least one says
    UNAUTHENTICATED and the others UNIMPLEMENTED; open when health and reflection answer anyway."""
    import grpc

    codes, raw = {}, {"request_serializer": bytes, "response_deserializer": bytes}
    with grpc.insecure_channel(f"{host}:{port}") as channel:
        for method in [*RAY_RPCS, HEALTH, REFLECTION]:
            try:
                if method == REFLECTION:  # a stream: one list_services request (field 7, empty)
                    list(channel.stream_stream(method, **raw)(iter([b"\x3a\x00"]), timeout=10))
                else:
                    channel.unary_unary(method, **raw)(b"", timeout=10)
                codes[method] = "OK"
            except grpc.RpcError as e:
                codes[method] = e.code().name
    ray_codes = [codes[m] for m in RAY_RPCS]
    refused = "UNAUTHENTICATED" in ray_codes and set(ray_codes) <= {"UNAUTHENTICATED", "UNIMPLEMENTED"}
    return {"grpc": codes, "refused": refused, "open": codes[HEALTH] == codes[REFLECTION] == "OK"}


def _cluster_up(tmp_path: Path, *args: str) -> tuple[dict[str, str], dict]:
    """`ela cluster up` (1 CPU, free ports, ``args``) with its own ELA_HOME and token; returns the
    environment (without RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER: the CLI must set it) and cluster.json."""
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "ELA_HOME": str(tmp_path / "ela"), "RAY_AUTH_TOKEN_PATH": str(tmp_path / "token")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    for key in ("RAY_ADDRESS", "RAY_AUTH_TOKEN", cluster.RAY_CLUSTER_ENV):
        env.pop(key, None)
    cmd = [str(bin_dir / "ela"), "cluster", "up", "--num-cpus", "1", "--port", "0", "--dashboard-port", "0"]
    run = subprocess.run([*cmd, *args], env=env, capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stdout + run.stderr[-4000:]
    return env, json.loads((tmp_path / "ela" / cluster.RECORD_NAME).read_text())


def _cluster_down(env: dict[str, str], record: dict) -> None:
    """`ela cluster down`; asserts that no process of the cluster is left."""
    ela = str(Path(sys.executable).parent / "ela")
    down = subprocess.run([ela, "cluster", "down"], env=env, capture_output=True, text=True, timeout=240)
    assert down.returncode == 0 and "stopped" in down.stdout, down.stdout + down.stderr
    assert cluster.cluster_processes(record["temp_dir"], record["session_id"]) == []
    if record["temp_dir"].startswith("/tmp/ela-ray-"):  # the short fallback lives outside tmp_path
        shutil.rmtree(record["temp_dir"], ignore_errors=True)


def _session_processes(record: dict) -> list:
    """The cluster's processes, checked to hold every live process of the session `ray start` ran in."""
    psutil = cluster._psutil()
    procs = cluster.cluster_processes(record["temp_dir"], record["session_id"])
    session = set()
    for proc in psutil.process_iter():
        try:
            if os.getsid(proc.pid) == record["session_id"] and proc.status() != psutil.STATUS_ZOMBIE:
                session.add(proc.pid)
        except (OSError, psutil.Error):
            pass
    assert session <= {p.pid for p in procs}
    return procs


def _listeners(procs: list) -> list[tuple[str, str, int]]:
    """(server, address, port) of every listening TCP socket of ``procs``, the server named as in
    CLUSTER_SERVERS (workers that come and go are skipped)."""
    psutil = cluster._psutil()
    out = []
    for proc in procs:
        try:
            conns = proc.net_connections(kind="tcp")
            cmdline = " ".join(proc.cmdline())
        except psutil.NoSuchProcess:
            continue
        server = next((name for name, part in CLUSTER_SERVERS.items() if part in cmdline), cmdline[:80])
        out += [(server, c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN]
    return sorted(set(out))
