"""The zenoh telemetry bus: real sessions on loopback, a publisher in another process."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time

import pytest

from ela.platform.bus import Bus, BusConfig, Message, NullBus, open_bus, telemetry_key

# A publisher process: its own session connecting to the test's endpoint; waits until the test's
# subscriber matches, then publishes N JSON messages and N frames on two keys of run1, and one on run2.
PUBLISHER = r"""
import sys, time
from ela.platform.bus import Bus, BusConfig
endpoint, n = sys.argv[1], int(sys.argv[2])
with Bus(BusConfig(listen=[], connect=[endpoint])) as bus:
    if not bus.wait_for_subscribers("ela/run1/sim/w0/state", 30):
        sys.exit("no subscriber matched")
    bus.wait_for_subscribers("ela/run1/sim/w0/frame", 30)
    bus.wait_for_subscribers("ela/run2/sim/w0/state", 30)
    for i in range(n):
        bus.publish_json("ela/run1/sim/w0/state", {"step": i, "q": [0.1 * i, -0.2]})
        bus.publish_bytes("ela/run1/sim/w0/frame", bytes([i % 256]) * 100, encoding="image/png")
    bus.publish_json("ela/run2/sim/w0/state", {"step": -1})
    time.sleep(1.0)  # let the last samples leave before the session closes
"""


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def wait_until(predicate, timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def test_telemetry_key_builds_the_layout():
    assert telemetry_key("run1", "sim", "w0", "joint_state") == "ela/run1/sim/w0/joint_state"


@pytest.mark.parametrize(
    ("parts", "bad"),
    [
        (("run/1", "sim", "w0", "s"), "run_id"),
        (("run1", "sim*", "w0", "s"), "role"),
        (("run1", "sim", "", "s"), "worker"),
        (("run1", "sim", "w0", "a?b"), "stream"),
        (("run1", "sim", "w$0", "s"), "worker"),
        (("run1", "si#m", "w0", "s"), "role"),
    ],
)
def test_telemetry_key_rejects_bad_parts_naming_them(parts, bad):
    with pytest.raises(ValueError, match=bad):
        telemetry_key(*parts)


def test_publish_subscribe_between_two_processes_with_wildcards():
    endpoint = free_endpoint()
    n = 50
    run1: list[Message] = []
    frames: list[Message] = []
    everything: list[Message] = []
    lock = threading.Lock()

    def keep(into):
        def cb(message: Message) -> None:
            with lock:
                into.append(message)

        return cb

    with Bus(BusConfig(listen=[endpoint])) as bus:
        bus.subscribe("ela/run1/**", keep(run1))
        bus.subscribe("ela/*/sim/w0/frame", keep(frames))
        bus.subscribe("ela/**", keep(everything))
        proc = subprocess.Popen([sys.executable, "-c", PUBLISHER, endpoint, str(n)])
        try:
            assert wait_until(lambda: len(everything) >= 2 * n + 1), f"got {len(everything)} of {2 * n + 1}"
            assert proc.wait(timeout=60) == 0
        finally:
            proc.kill()
        time.sleep(0.2)

    states = [m for m in run1 if m.key.endswith("/state")]
    assert [m.json()["step"] for m in states] == list(range(n))
    assert states[3].json() == {"step": 3, "q": [pytest.approx(0.3), -0.2]}
    assert states[0].encoding == "application/json"
    assert all(m.key.startswith("ela/run1/") for m in run1) and len(run1) == 2 * n
    assert [m.payload for m in frames] == [bytes([i]) * 100 for i in range(n)]
    assert {m.encoding for m in frames} == {"image/png"}
    assert [m.json() for m in everything if m.key.startswith("ela/run2/")] == [{"step": -1}]
    stamps = [m.timestamp_ns for m in states]
    assert stamps == sorted(stamps) and stamps[0] > 1_600_000_000 * 10**9


JOINER = r"""
import sys, time
from ela.platform.bus import Bus, BusConfig
with Bus(BusConfig.join(sys.argv[1])) as bus:
    assert bus.wait_for_subscribers("ela/run3/std/w1/progress", 30)
    for i in range(20):
        bus.publish_json("ela/run3/std/w1/progress", {"done": i})
    time.sleep(1.0)
"""


def test_worker_joins_the_hub_and_a_monitor_on_the_hub_hears_it():
    """The job topology: the driver listens on the hub, workers join it, a monitor connects to the hub."""
    hub = free_endpoint()
    got: list[Message] = []
    with Bus(BusConfig(listen=[hub])), Bus(BusConfig(listen=[], connect=[hub])) as monitor:
        monitor.subscribe("ela/**", got.append)
        proc = subprocess.run([sys.executable, "-c", JOINER, hub], timeout=90)
        assert proc.returncode == 0
        time.sleep(0.2)
    assert [m.json()["done"] for m in got] == list(range(20))


def test_publish_without_subscriber_completes_every_call():
    with Bus(BusConfig(listen=[free_endpoint()])) as bus:
        key = telemetry_key("run1", "sim", "w0", "frame")
        for i in range(2000):
            bus.publish_bytes(key, b"\x00" * 4096, encoding="image/png")
            bus.publish_json(key + "_json", {"i": i})
        assert bus.published == 4000 and bus.failed == 0


def test_slow_subscriber_in_process_does_not_stop_publishing():
    endpoint = free_endpoint()
    received = []

    def slow(message: Message) -> None:
        time.sleep(0.01)
        received.append(message)

    with Bus(BusConfig(listen=[endpoint])) as sub_bus, Bus(BusConfig(listen=[], connect=[endpoint])) as pub:
        sub_bus.subscribe("ela/**", slow)
        key = "ela/run1/sim/w0/frame"
        assert pub.wait_for_subscribers(key, 30)
        for _ in range(3000):
            pub.publish_bytes(key, b"\x01" * 1024)
        # All 3000 publishes returned; the slow subscriber got only part of them (DROP, not BLOCK).
        assert pub.published == 3000
        time.sleep(0.5)
    assert 0 < len(received) < 3000


def test_unserialisable_json_and_closed_bus_never_raise():
    bus = Bus(BusConfig(listen=[free_endpoint()]))
    bus.publish_json("ela/r/a/w/s", {"bad": object()})  # falls back to str()
    bus.close()
    bus.publish_json("ela/r/a/w/s", {"x": 1})
    bus.publish_bytes("ela/r/a/w/s", b"x")
    bus.close()
    assert bus.failed == 2 and bus.published == 1


def test_bad_subscription_key_and_bad_config_are_errors():
    with (
        Bus(BusConfig(listen=[free_endpoint()])) as bus,
        pytest.raises(ValueError, match="ela/\\*\\*/\\*\\*"),
    ):
        bus.subscribe("ela/**/**", lambda m: None)
    with pytest.raises(ValueError, match="mode"):
        Bus(BusConfig(mode="router-ish"))
    with pytest.raises(ValueError, match="listen"):
        Bus(BusConfig(listen="tcp/127.0.0.1:7447"))  # type: ignore[arg-type]


def test_message_json_error_names_the_key():
    message = Message(key="ela/r/a/w/frame", payload=b"\x89PNG", encoding="image/png", timestamp_ns=0)
    with pytest.raises(ValueError, match="ela/r/a/w/frame"):
        message.json()
    assert json.loads(Message("k", b"[1]", "application/json", 0).payload) == [1]


def test_null_bus_has_the_publish_api():
    with NullBus() as bus:
        bus.publish_json("anything", {"x": 1})
        bus.publish_bytes("anything", b"")


def test_open_bus_says_on_stderr_that_telemetry_is_off_when_the_port_is_taken(capsys):
    endpoint = free_endpoint()
    with Bus(BusConfig(listen=[endpoint])):
        second = open_bus(BusConfig(listen=[endpoint]))
        assert isinstance(second, NullBus)
        second.publish_json("ela/r/a/w/s", {"x": 1})
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("ela: telemetry OFF: the bus cannot listen on " + endpoint)
    assert "the port is taken" in err[0] and "bus.listen=" in err[0] and "telemetry=false" in err[0]
    assert "port is taken" in second.reason
    off = open_bus(enabled=False)
    assert isinstance(off, NullBus) and off.reason == "" and capsys.readouterr().err == ""
    with open_bus(BusConfig(listen=[free_endpoint()])) as bus:
        assert isinstance(bus, Bus)
    assert capsys.readouterr().err == ""
