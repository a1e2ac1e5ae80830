"""The local Ray cluster: start, stop and inspect a head on 127.0.0.1, and connect drivers to it.

``up`` runs ``ray start --head`` with token authentication and every Ray server bound to 127.0.0.1,
and records what it started in ``<ELA_HOME>/cluster.json``; ``down`` stops exactly those processes
(never every Ray on the machine, as ``ray stop`` would). ``connect`` is the one door for drivers, and
``job_runtime_env`` makes a ``ray job submit --working-dir .`` job write into the submitter's
``ELA_HOME`` and MLflow store.

Loopback: on Linux, Ray 2.61 replaces a node address of 127.0.0.1 by the machine's external address
(``services.resolve_ip_for_localhost``) and its servers then listen there or on every interface, unless
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` (``ray_constants.ENABLE_RAY_CLUSTER``, read once at ``import ray``)
makes ``get_node_ip_address`` answer 127.0.0.1. A driver must agree with its cluster: one without the
variable dials a loopback cluster at the external address and waits for minutes. So this module sets
it at import (when ``import ray`` has not happened yet and the environment does not say otherwise;
``ela.orchestration`` imports it first, which covers the ``ela`` command and every driver), and ``up``,
``connect`` and ``job_runtime_env`` set it to match the cluster's host: 0 for loopback, 1 for any other
address (a real cluster; a worker node's ``ray start --address`` refuses to run with 0).
"""

from __future__ import annotations

import contextlib
import hashlib
import ipaddress
import json
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from ela.platform.home import ela_home, local_home

RECORD_NAME = "cluster.json"
# Unix socket paths must stay under 108 bytes; Ray appends about 62 to the temp dir
# (``/session_<date>_<time>_<usec>_<pid>/sockets/plasma_store``).
MAX_TEMP_DIR_CHARS = 40
# 0: Ray keeps 127.0.0.1 as the node address and binds every server there (see the module docstring).
RAY_CLUSTER_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


# ---------------------------------------------------------------------------- loopback


def is_loopback(host: str) -> bool:
    """True for ``localhost``, 127.0.0.0/8, ``::1`` and IPv4-mapped ``::ffff:127.0.0.1``."""
    if host == "localhost":
        return True
    try:
        ip = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return False
    mapped = getattr(ip, "ipv4_mapped", None)
    return (mapped or ip).is_loopback


def address_host(address: str) -> str | None:
    """The host of a Ray address (``host:port``, ``[::1]:port``, ``http://host:port``, ``ray://host:port``);
    None for ``""``, ``auto`` and ``local``."""
    if not address or address in ("auto", "local"):
        return None
    return urlsplit(address if "://" in address else "//" + address).hostname


def ray_host_env(host: str) -> dict[str, str]:
    """The environment a Ray process needs to keep ``host`` as its node address: ``RAY_CLUSTER_ENV=0`` for
    a loopback host (every server then listens on 127.0.0.1), 1 otherwise (Linux's default)."""
    return {RAY_CLUSTER_ENV: "0" if is_loopback(host) else "1"}


def use_ray_host(host: str) -> None:
    """Make this process's Ray (imported already or not) and what it starts keep ``host`` as node address."""
    os.environ.update(ray_host_env(host))
    constants = sys.modules.get("ray._private.ray_constants")
    if constants is not None:  # imported before the variable was set: services.py reads this attribute
        constants.ENABLE_RAY_CLUSTER = not is_loopback(host)


if "ray" not in sys.modules and RAY_CLUSTER_ENV not in os.environ:
    # Before any ``import ray`` of this process: loopback unless RAY_ADDRESS names another host.
    os.environ.update(ray_host_env(address_host(os.environ.get("RAY_ADDRESS", "")) or "127.0.0.1"))


@dataclass
class ClusterConfig:
    """How ``up`` starts the local Ray head. Defaults suit a laptop."""

    num_cpus: int | None = None  # CPUs offered to tasks and actors; None = all cores
    port: int = 6379  # GCS port; 0 = pick a free one
    dashboard_port: int = 8265  # dashboard and job-submission HTTP port; 0 = pick a free one
    host: str = "127.0.0.1"  # node IP; loopback: every server binds it; else some bind all interfaces
    temp_dir: str | None = None  # Ray's session root; None = <ELA_HOME>/ray, or /tmp/ela-ray-<hash> if long
    object_store_memory_mb: int | None = None  # shared-memory object store in MiB; None = Ray's default
    start_timeout_s: float = 180.0  # how long ``ray start`` may take before it counts as failed, seconds


@dataclass
class ClusterInfo:
    """What ``up`` started, as recorded in ``<ELA_HOME>/cluster.json``."""

    address: str  # GCS address host:port, for ``ray.init(address=...)``
    dashboard_url: str  # http://host:port, for ``ray job submit --address``
    temp_dir: str  # Ray's session root, unique to this ELA_HOME
    session_dir: str  # the session directory ``ray start`` created under temp_dir
    pids: list[int] = field(default_factory=list)  # the processes ``ray start`` left running
    num_cpus: int | None = None  # CPUs asked for (None = all cores)
    started: bool = True  # False when ``up`` found the cluster already running
    session_id: int | None = None  # the Unix session ``ray start`` ran in: every daemon it left runs in it


# ---------------------------------------------------------------------------- token


def token_path() -> Path:
    """Where Ray's CLI and drivers find the auth token: ``RAY_AUTH_TOKEN_PATH`` or ``~/.ray/auth_token``."""
    value = os.environ.get("RAY_AUTH_TOKEN_PATH")
    return Path(value).expanduser() if value else Path.home() / ".ray" / "auth_token"


def ensure_token() -> Path | None:
    """Create the Ray auth token file (mode 0600) if no token exists; the token is never printed.

    Returns the token file, or None when ``RAY_AUTH_MODE=disabled`` or the token comes from the
    ``RAY_AUTH_TOKEN`` environment variable.
    """
    if os.environ.get("RAY_AUTH_MODE", "").lower() == "disabled" or os.environ.get("RAY_AUTH_TOKEN"):
        return None
    path = token_path()
    if path.is_file() and path.read_text().strip():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    try:  # O_EXCL: a token another process just wrote wins, so all local clusters share one
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return path
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32))  # what ``ray get-auth-token --generate`` writes: 256 bits
    if "ray" in sys.modules:  # the C++ loader caches "no token"; make it read the new file
        from ray._raylet import AuthenticationTokenLoader

        AuthenticationTokenLoader.instance().reset_cache()
    return path


# ---------------------------------------------------------------------------- processes


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def default_temp_dir(home: str) -> str:
    """``<home>/ray`` when short enough for Ray's unix sockets, else ``/tmp/ela-ray-<hash of home>``."""
    candidate = os.path.join(home, "ray")
    if len(candidate) <= MAX_TEMP_DIR_CHARS:
        return candidate
    return f"/tmp/ela-ray-{hashlib.sha1(home.encode()).hexdigest()[:10]}"


def _psutil():
    # ray vendors psutil under ray/thirdparty_files and puts that folder on sys.path
    import ray  # noqa: F401, I001
    import psutil

    return psutil


def cluster_processes(temp_dir: str | None, session_id: int | None = None) -> list[Any]:
    """The live processes of the cluster rooted at ``temp_dir``: those whose command line names it
    (gcs_server, raylet, dashboard, monitors), the Ray processes of Unix session ``session_id`` (where
    ``ray start`` ran; the Ray client server names no directory), and all their descendants (workers
    rename themselves ``ray::IDLE`` and lose their arguments). Returns psutil.Process objects."""
    psutil = _psutil()
    found: dict[int, Any] = {}
    for proc in psutil.process_iter(["pid", "cmdline"]):
        cmdline = proc.info.get("cmdline") or []
        if (temp_dir and _names(cmdline, temp_dir)) or _in_session(proc.pid, cmdline, session_id):
            found[proc.pid] = proc
            try:
                for child in proc.children(recursive=True):
                    found[child.pid] = child
            except psutil.Error:
                pass
    return [p for p in found.values() if p.pid != os.getpid()]


def _in_session(pid: int, cmdline: list[str], session_id: int | None) -> bool:
    """True for a Ray process (its command line says ray) in Unix session ``session_id``. A session id is a
    pid that is not reused while the session has a member; the ray check covers a reuse after that."""
    if session_id is None or "ray" not in " ".join(cmdline):
        return False
    try:
        return os.getsid(pid) == session_id
    except OSError:
        return False


def _names(cmdline: list[str], temp_dir: str) -> bool:
    """True when an argument is ``temp_dir`` or a path under it (not ``<dir>2``, not ``/x<dir>``)."""
    pattern = re.compile(r"(^|[=:,\s])" + re.escape(temp_dir.rstrip("/")) + r"(/|$)")
    return any(pattern.search(arg) for arg in cmdline)


def is_running(info: ClusterInfo) -> bool:
    """True when the recorded cluster's GCS and raylet are alive (a reused pid does not count)."""
    names = " ".join(_cmdline(p) for p in cluster_processes(info.temp_dir) if _alive(p))
    return "gcs_server" in names and "raylet/raylet" in names


def _alive(proc: Any) -> bool:
    try:
        return proc.is_running() and proc.status() != "zombie"
    except Exception:
        return False


def _cmdline(proc: Any) -> str:
    try:
        return " ".join(proc.cmdline())
    except Exception:
        return ""


def _terminate(procs: list[Any], grace_s: float) -> None:
    """SIGTERM the processes, wait up to ``grace_s`` seconds, SIGKILL what is left."""
    psutil = _psutil()
    for proc in procs:
        with contextlib.suppress(psutil.Error):
            proc.send_signal(signal.SIGTERM)
    _, alive = psutil.wait_procs(procs, timeout=grace_s)
    for proc in alive:
        with contextlib.suppress(psutil.Error):
            proc.kill()
    psutil.wait_procs(alive, timeout=grace_s)


# ---------------------------------------------------------------------------- record


def record_path() -> Path:
    """``<ELA_HOME>/cluster.json``."""
    return local_home() / RECORD_NAME


def read_record() -> ClusterInfo | None:
    """The cluster ``up`` recorded in this ELA_HOME, or None (running or not)."""
    path = record_path()
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
        return ClusterInfo(**{k: v for k, v in data.items() if k in ClusterInfo.__dataclass_fields__})
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: not a cluster record written by `ela cluster up` ({e})") from e


def running_cluster() -> ClusterInfo | None:
    """The recorded cluster if it is alive, else None (also for a remote ELA_HOME: no local record)."""
    if "://" in ela_home():
        return None
    info = read_record()
    return info if info is not None and is_running(info) else None


# ---------------------------------------------------------------------------- up / down


def _ray_executable() -> str:
    beside = Path(sys.executable).parent / "ray"
    return str(beside) if beside.exists() else "ray"


def _start_command(cfg: ClusterConfig, temp_dir: str, port: int, dashboard_port: int) -> list[str]:
    cmd = [_ray_executable(), "start", "--head", "--node-ip-address", cfg.host, "--port", str(port)]
    cmd += ["--include-dashboard", "true", "--dashboard-host", cfg.host]
    cmd += ["--dashboard-port", str(dashboard_port)]
    # Fixed defaults (10001, 52365) would collide with another engineer's cluster on this machine.
    cmd += ["--ray-client-server-port", str(free_port(cfg.host))]
    cmd += ["--dashboard-agent-listen-port", str(free_port(cfg.host))]
    cmd += ["--temp-dir", temp_dir, "--disable-usage-stats"]
    if cfg.num_cpus is not None:
        cmd += ["--num-cpus", str(cfg.num_cpus)]
    if cfg.object_store_memory_mb is not None:
        cmd += ["--object-store-memory", str(cfg.object_store_memory_mb * 1024 * 1024)]
    return cmd


def _start_env(host: str) -> dict[str, str]:
    env = dict(os.environ)
    # A job's ``python`` entrypoint resolves through the raylet's PATH: make it this interpreter.
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    env.update(ray_host_env(host))  # the daemons, workers and job drivers all inherit it
    # The metrics servers' fixed ports (44217, 44227) would collide with another cluster on this machine.
    for key in ("AUTOSCALER_METRIC_PORT", "DASHBOARD_METRIC_PORT"):
        env.setdefault(key, str(free_port(host)))
    return env


def up(cfg: ClusterConfig | None = None) -> ClusterInfo:
    """Start the local Ray head (token auth on, bound to ``cfg.host``) unless the one this ELA_HOME
    recorded is already running; returns what runs, with ``started`` telling which happened."""
    cfg = cfg or ClusterConfig()
    existing = read_record()
    if existing is not None and is_running(existing):
        existing.started = False
        return existing
    if existing is not None:  # a half-dead cluster from before: clear what is left of it
        down()
    ensure_token()
    home = local_home()
    temp_dir = os.path.abspath(cfg.temp_dir or default_temp_dir(str(home)))
    Path(temp_dir).mkdir(parents=True, exist_ok=True)
    port = cfg.port or free_port(cfg.host)
    dashboard_port = cfg.dashboard_port or free_port(cfg.host)
    log_path = home / "ray-start.log"
    cmd = _start_command(cfg, temp_dir, port, dashboard_port)
    # A new session keeps the daemons out of the caller's process group and its Ctrl-C, and names them
    # all: its id is the pid of ``ray start``, and every process that ``ray start`` leaves running is in it.
    with open(log_path, "w") as log:
        env = _start_env(cfg.host)
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        try:
            returncode = proc.wait(timeout=cfg.start_timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            returncode = None
    if returncode != 0:
        _terminate(cluster_processes(None, proc.pid), grace_s=5.0)  # what it started before failing
        tail = log_path.read_text()[-3000:]
        what = f"exit code {returncode}" if returncode is not None else f"timeout ({cfg.start_timeout_s} s)"
        raise RuntimeError(f"`ray start` failed with {what}; see {log_path}:\n{tail}")
    info = ClusterInfo(
        address=f"{cfg.host}:{port}",
        dashboard_url=f"http://{cfg.host}:{dashboard_port}",
        temp_dir=temp_dir,
        session_dir=os.path.realpath(os.path.join(temp_dir, "session_latest")),
        pids=sorted(p.pid for p in cluster_processes(temp_dir, proc.pid)),
        num_cpus=cfg.num_cpus,
        session_id=proc.pid,
    )
    record_path().write_text(json.dumps(asdict(info), indent=2) + "\n")
    return info


def down(grace_s: float = 10.0) -> list[int]:
    """Stop the cluster this ELA_HOME recorded, and only it; returns the pids that were stopped.

    Like ``ray stop``: the raylet (with its workers) first, then the other daemons (the Ray client
    server among them: it runs in the recorded session), the GCS last, each SIGTERM then SIGKILL after
    ``grace_s`` seconds. Other Ray instances on the machine live on.
    """
    info = read_record()
    if info is None:
        return []
    procs = {p.pid: p for p in cluster_processes(info.temp_dir, info.session_id)}
    raylets = [p for p in procs.values() if "raylet/raylet" in _cmdline(p)]
    workers = [c for r in raylets for c in _children(r)]
    gcs = [p for p in procs.values() if "gcs_server" in _cmdline(p)]
    first = {p.pid: p for p in raylets + workers}
    rest = [p for p in procs.values() if p.pid not in first and p not in gcs]
    for bucket in (list(first.values()), rest, gcs):
        _terminate(bucket, grace_s)
    record_path().unlink(missing_ok=True)
    return sorted(procs)


def _children(proc: Any) -> list[Any]:
    try:
        return proc.children(recursive=True)
    except Exception:
        return []


# ---------------------------------------------------------------------------- status / connect


def status() -> dict[str, Any] | None:
    """Print and return the recorded cluster's address, dashboard, CPUs and alive nodes, or print
    "not running" and return None."""
    info = running_cluster()
    if info is None:
        print("ray cluster: not running (start it with `ela cluster up`)")
        return None
    import ray

    use_ray_host(address_host(info.address) or "127.0.0.1")
    ray.init(address=info.address, logging_level="error", log_to_driver=False)
    try:
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        cpus = ray.cluster_resources().get("CPU", 0.0)
    finally:
        ray.shutdown()
    result = {"address": info.address, "dashboard": info.dashboard_url, "cpus": cpus}
    result.update(alive_nodes=len(nodes), session_dir=info.session_dir)
    for key, value in result.items():
        print(f"{key:12s} {value}")
    return result


def dashboard_address() -> str:
    """The dashboard URL of the running recorded cluster (for ``ray job submit --address``)."""
    info = running_cluster()
    if info is None:
        raise RuntimeError(f"no running Ray cluster recorded in {record_path()}: run `ela cluster up`")
    return info.dashboard_url


def connect(local_ok: bool = False, num_cpus: int | None = None, **init_kwargs: Any) -> Any:
    """Connect this driver to Ray and return ray.init's context (or None if already connected).

    Order: ``RAY_ADDRESS`` (as inside ``ray job submit``), else the cluster ``ela cluster up``
    recorded in ELA_HOME, else, with ``local_ok``, a new in-process local Ray with ``num_cpus``
    on 127.0.0.1 (tests, single-process use); otherwise a RuntimeError saying to run ``ela cluster up``.
    Ray is told the cluster's host first (:func:`use_ray_host`: a driver that imported ray before ela
    would dial a loopback cluster at the machine's external address), and an address where nothing
    accepts connections is a RuntimeError at once, where ``ray.init`` would wait for minutes.
    """
    import ray

    if ray.is_initialized():
        return None
    address = os.environ.get("RAY_ADDRESS") or None
    if address is None or address.startswith(("http://", "https://")):
        info = running_cluster()
        # A dashboard URL is what `ray job submit` takes; a driver needs the GCS address behind it.
        if address and (info is None or info.dashboard_url != address.rstrip("/")):
            raise RuntimeError(
                f"RAY_ADDRESS={address!r} is a dashboard URL; a driver needs the GCS host:port "
                f"(no running cluster with that dashboard is recorded in ELA_HOME={ela_home()})"
            )
        address = info.address if info is not None else None
    if address is not None:
        _require_token()
        host = address_host(address)
        if host is not None:
            use_ray_host(host)
            _require_listener(address)
        return ray.init(address=address, **init_kwargs)
    if not local_ok:
        raise RuntimeError(
            f"no Ray cluster: RAY_ADDRESS is unset and none runs from ELA_HOME={ela_home()}; "
            "run `ela cluster up` first (or pass local_ok=True for an in-process Ray)"
        )
    ensure_token()
    use_ray_host("127.0.0.1")
    init_kwargs.setdefault("include_dashboard", False)
    return ray.init(address="local", num_cpus=num_cpus, _node_ip_address="127.0.0.1", **init_kwargs)


def _require_listener(address: str, timeout_s: float = 5.0) -> None:
    """A RuntimeError saying what to do when nothing accepts TCP connections at the Ray ``address``."""
    parts = urlsplit(address if "://" in address else "//" + address)
    if parts.hostname is None or parts.port is None:
        return  # no port to try: leave it to ray.init
    try:
        socket.create_connection((parts.hostname, parts.port), timeout=timeout_s).close()
    except OSError as e:
        local = is_loopback(parts.hostname)
        todo = "start the local one with `ela cluster up`" if local else "check that it runs there"
        raise RuntimeError(
            f"no Ray cluster accepts connections at {address} ({e.strerror or e}), where ray.init would "
            f"wait for minutes: {todo}, or set RAY_ADDRESS to a running cluster's GCS host:port "
            f"(RAY_ADDRESS={os.environ.get('RAY_ADDRESS', '')!r}, ELA_HOME={ela_home()})"
        ) from e


def _require_token() -> None:
    """Fail early, as Ray's CLI does, when token auth is on and this machine has no token."""
    from ray._private.authentication.authentication_token_setup import ensure_token_if_auth_enabled

    ensure_token_if_auth_enabled(None, create_token_if_missing=False)


# ---------------------------------------------------------------------------- jobs

# Never uploaded with ``--working-dir``: environments, VCS data, caches, local stores.
JOB_EXCLUDES = [".venv", ".git", ".ela", "__pycache__", "*.pyc", ".pytest_cache", ".ruff_cache"]
JOB_EXCLUDES += ["*.egg-info", "mlruns", "mlartifacts", "mlflow.db"]
# Forwarded to jobs when set here, so a job renders and logs like the submitter.
FORWARDED_ENV = ["MUJOCO_GL", "PYOPENGL_PLATFORM"]


def job_runtime_env(working_dir: str = ".") -> dict[str, Any]:
    """The runtime env for ``ray job submit --working-dir <working_dir> --runtime-env-json``.

    ``env_vars`` carry the absolute ``ELA_HOME`` and ``MLFLOW_TRACKING_URI`` so that a job running
    in an uploaded copy of the working directory writes into the submitter's home and store, and
    ``RAY_CLUSTER_ENV`` for the host of the cluster the job goes to (:func:`job_cluster_host`), and the
    submitter's git commit (``ELA_GIT_COMMIT``, platform/provenance.py) when known, since ``excludes``
    keep virtualenvs, ``.git``, caches and ELA_HOME itself out of the upload.
    """
    from ela.platform.provenance import COMMIT_ENV, git_commit
    from ela.platform.tracking import tracking_uri

    home = ela_home()
    env_vars = {"ELA_HOME": home, "MLFLOW_TRACKING_URI": tracking_uri()}
    commit = git_commit()
    if commit:  # the job's MLflow runs and recordings say which code made them
        env_vars[COMMIT_ENV] = commit
    env_vars.update({k: os.environ[k] for k in FORWARDED_ENV if os.environ.get(k)})
    env_vars.update(ray_host_env(job_cluster_host()))
    excludes = list(JOB_EXCLUDES)
    if "://" not in home:
        root = Path(working_dir).resolve()
        try:
            rel = Path(home).relative_to(root)
            if rel.parts:
                excludes.append("/" + rel.as_posix())
        except ValueError:
            pass  # ELA_HOME lives outside the working dir: nothing to leave out
    return {"env_vars": env_vars, "excludes": excludes}


def job_cluster_host() -> str:
    """The host of the cluster a job of this ELA_HOME goes to: the one ``ela cluster up`` recorded here,
    else ``RAY_ADDRESS``'s, else 127.0.0.1."""
    home = ela_home()
    if "://" not in home and (Path(home) / RECORD_NAME).is_file():
        info = read_record()
        if info is not None and address_host(info.address):
            return str(address_host(info.address))
    return address_host(os.environ.get("RAY_ADDRESS", "")) or "127.0.0.1"


def submit_command(entrypoint: list[str], working_dir: str = ".") -> list[str]:
    """The ``ray job submit`` argument list that runs ``entrypoint`` on the running recorded cluster
    in an upload of ``working_dir``, writing into this ELA_HOME and MLflow store."""
    if not entrypoint:
        raise ValueError("submit: no entrypoint given; expected e.g. `-- python orchestration/gst_iter.py`")
    cmd = [_ray_executable(), "job", "submit", "--address", dashboard_address(), "--working-dir", working_dir]
    cmd += ["--runtime-env-json", json.dumps(job_runtime_env(working_dir)), "--", *entrypoint]
    return cmd
