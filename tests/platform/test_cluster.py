"""The cluster helpers on a real local Ray: actor pools, the job runtime env, tokens, connect errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ela.platform import cluster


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
    assert {".venv", ".git", ".ela", "__pycache__", "/ela"} <= set(env["excludes"])
    outside = cluster.job_runtime_env(str(tmp_path / "elsewhere"))
    assert "/ela" not in outside["excludes"]  # ELA_HOME is not inside that working dir
    json.dumps(env)  # what `ela cluster runtime-env` prints must be JSON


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


def test_connect_local_ok_starts_an_in_process_ray(tmp_path: Path) -> None:
    env = {**os.environ, "ELA_HOME": str(tmp_path / "home")}
    env.pop("RAY_ADDRESS", None)
    code = "import ray; from ela.platform.cluster import connect; connect(local_ok=True, num_cpus=1)\n"
    code += "print('CPUS', ray.cluster_resources()['CPU'], ray.get(ray.remote(lambda: 6 * 7).remote()))"
    result = _python(code, env)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "CPUS 1.0 42" in result.stdout


def test_status_and_down_when_nothing_runs(ela_home: Path, capsys: pytest.CaptureFixture) -> None:
    assert cluster.status() is None
    assert "not running" in capsys.readouterr().out
    assert cluster.down() == []
    with pytest.raises(RuntimeError, match="ela cluster up"):
        cluster.dashboard_address()
