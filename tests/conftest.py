"""Fixtures shared by every layer's tests: a real local Ray, an isolated ELA_HOME, EGL rendering."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

# MuJoCo picks its GL backend at import time, which may happen while tests are collected.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

# Before any import of ray: RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 keeps this process's Ray, and the clusters
# and drivers the tests start (they inherit os.environ), on 127.0.0.1.
import ela.platform.cluster  # noqa: E402, F401, I001

# open_clip (through triton) and Mesa's llvmpipe each bring an LLVM; importing open_clip after MuJoCo
# has rendered with EGL crashes the process, so every test process loads it first.
import ela.models.clip.model  # noqa: E402, F401


@pytest.fixture(autouse=True)
def _mujoco_gl(monkeypatch: pytest.MonkeyPatch) -> None:
    """Headless rendering in every test unless the caller chose a backend."""
    if not os.environ.get("MUJOCO_GL"):
        monkeypatch.setenv("MUJOCO_GL", "egl")


@pytest.fixture
def ela_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh ELA_HOME under tmp_path, with the MLflow store inside it."""
    home = tmp_path / "ela"
    home.mkdir()
    monkeypatch.setenv("ELA_HOME", str(home))
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{home}/mlflow.db")
    return home


@pytest.fixture(scope="session")
def ray_local() -> Iterator[object]:
    """An in-process local Ray with 2 CPUs on 127.0.0.1 and no dashboard, shared by the session.

    Yields the ``ray`` module. Always a new local instance (``address="local"``), never a cluster
    that ``ela cluster up`` or another engineer started on this machine. Workers get the test
    folders on their sys.path, so actors and tasks defined in test modules load there.
    """
    import ray
    from ray.job_config import JobConfig

    from ela.platform.cluster import ensure_token, use_ray_host

    if ray.is_initialized():  # some test connected already: reuse, and leave it to its owner
        yield ray
        return
    ensure_token()  # token auth stays on; the token file is created if missing, never printed
    use_ray_host("127.0.0.1")  # every server on loopback, even if ray was imported before the variable
    test_dirs = sorted({str(p.parent) for p in TESTS.rglob("test_*.py")} | {str(TESTS)})
    ray.init(
        address="local",
        job_config=JobConfig(_py_driver_sys_path=test_dirs),
        num_cpus=2,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        object_store_memory=256 * 1024 * 1024,
        logging_level="warning",
        configure_logging=True,
    )
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.fixture
def chat() -> Iterator[object]:
    """An OpenAI-compatible chat endpoint on 127.0.0.1 (tests/chat_server.py), serving for one test."""
    import threading

    from chat_server import ChatServer

    server = ChatServer()
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield server
    server.shutdown()
    server.server_close()
