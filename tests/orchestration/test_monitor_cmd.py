"""``ela monitor --once`` against a live publisher, and its table helpers."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading

from ela.orchestration.commands.monitor import StreamTable, human_size, summarize
from ela.platform.bus import Bus, BusConfig, Message


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def test_monitor_once_shows_the_published_keys(tmp_path):
    endpoint = free_endpoint()
    stop = threading.Event()
    with Bus(BusConfig(listen=[endpoint])) as bus:

        def publish() -> None:
            i = 0
            while not stop.is_set():
                bus.publish_json("ela/run7/sim/w0/joint_state", {"step": i, "q": [0.1, 0.2]})
                bus.publish_bytes("ela/run7/sim/w0/frame", b"\x89PNG" + b"\x00" * 4200, encoding="image/png")
                i += 1
                stop.wait(0.05)

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        env = dict(os.environ, COLUMNS="200", ELA_HOME=str(tmp_path))
        cmd = [sys.executable, "-m", "ela.orchestration.cli", "monitor", "--once", "--duration", "3"]
        cmd += ["--connect", endpoint, "ela/run7/**"]
        try:
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=env)
        finally:
            stop.set()
            thread.join()
    assert out.returncode == 0, out.stderr
    assert "ela/run7/sim/w0/joint_state" in out.stdout
    assert "ela/run7/sim/w0/frame" in out.stdout
    assert "<png 4.1 KB>" in out.stdout
    assert '"q":[0.1,0.2]' in out.stdout


def test_summaries_and_rates():
    assert human_size(512) == "512 B" and human_size(4200) == "4.1 KB" and human_size(3 << 20) == "3.0 MB"
    long = Message("k", b'{"text": "' + b"a" * 200 + b'"}', "application/json", 0)
    assert len(summarize(long, width=40)) == 40 and summarize(long, width=40).endswith("…")
    assert summarize(Message("k", b"\xff" * 10, "image/jpeg", 0)) == "<jpeg 10 B>"
    table = StreamTable(window_s=5.0)
    for i in range(3):
        table.add(Message("ela/a/b/c/d", b'{"i": %d}' % i, "application/json", 0))
    stats = table.streams["ela/a/b/c/d"]
    assert stats.count == 3 and stats.last_value == '{"i":2}'
    assert table.render("t").row_count == 1
