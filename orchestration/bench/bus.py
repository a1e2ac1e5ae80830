"""``ela bench bus``: messages per second through the zenoh bus on loopback.

Cases, each for ``--seconds``: (a) 1 KB JSON and (b) 64×64 PNG frames from this process to a receiving
subscriber in another process, counting what arrives; then the publish rate of 1 KB JSON with no
subscriber (the baseline) against a deliberately slow subscriber that sleeps in its callback. The
last ratio should be about 1: with congestion control DROP a publisher never waits for anyone.
"""

from __future__ import annotations

import argparse
import io
import json
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np
from PIL import Image
from rich.console import Console
from rich.table import Table

from ela.platform.bus import Bus, BusConfig, Message

KEY = "ela/bench/sender/main/{case}"


@dataclass
class CaseResult:
    """One case: what was published and received, over how long."""

    name: str
    sent: int  # publish calls that returned
    received: int | None  # messages the receiver counted (None: no receiver)
    seconds: float  # wall time of the publish loop, s

    @property
    def publish_rate(self) -> float:
        return self.sent / self.seconds

    @property
    def receive_rate(self) -> float | None:
        return None if self.received is None else self.received / self.seconds


def json_payload(size: int = 1024) -> dict:
    """A JSON message of about ``size`` bytes once encoded."""
    return {"step": 0, "q": [0.0] * 7, "text": "x" * max(0, size - 80)}


def png_frame(seed: int = 0, size: int = 64) -> bytes:
    """A ``size``×``size`` RGB PNG of seeded noise (noise does not compress: the worst case)."""
    pixels = np.random.default_rng(seed).integers(0, 256, (size, size, 3), dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG")
    return buffer.getvalue()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def publish_for(bus: Bus, key: str, seconds: float, data: bytes, encoding: str) -> tuple[int, float]:
    """Publish ``data`` on ``key`` as fast as possible for ``seconds``; (count, elapsed seconds)."""
    sent = 0
    start = time.perf_counter()
    deadline = start + seconds
    while True:
        for _ in range(64):
            bus.publish_bytes(key, data, encoding)
        sent += 64
        now = time.perf_counter()
        if now >= deadline:
            return sent, now - start


def start_receiver(endpoint: str, keyexpr: str, slow_ms: float) -> subprocess.Popen:
    """A receiver process subscribed to ``keyexpr``; returns once it has subscribed."""
    cmd = [sys.executable, "-m", "ela.orchestration.bench.bus", "--receiver", endpoint, keyexpr, str(slow_ms)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline().strip()
    if line != "ready":
        proc.kill()
        raise RuntimeError(f"bench receiver did not start (said {line!r}); command: {cmd}")
    return proc


def stop_receiver(proc: subprocess.Popen) -> int:
    """Close the receiver's stdin; it prints its count and exits."""
    out, _ = proc.communicate(input="", timeout=60)
    return int(json.loads(out.strip().splitlines()[-1])["received"])


def run_case(
    bus: Bus,
    endpoint: str,
    name: str,
    seconds: float,
    data: bytes,
    encoding: str,
    slow_ms: float | None = None,
) -> CaseResult:
    """One case; ``slow_ms`` None means no receiver at all, else the receiver's sleep per message (ms)."""
    key = KEY.format(case=name)
    proc = None
    if slow_ms is not None:
        proc = start_receiver(endpoint, key, slow_ms)
        if not bus.wait_for_subscribers(key, 30):
            proc.kill()
            raise RuntimeError(f"bench receiver never matched {key!r} on {endpoint}")
    sent, elapsed = publish_for(bus, key, seconds, data, encoding)
    received = None
    if proc is not None:
        time.sleep(0.5)  # in flight
        received = stop_receiver(proc)
    return CaseResult(name, sent, received, elapsed)


def receiver_main(endpoint: str, keyexpr: str, slow_ms: float) -> int:
    """The receiver process: count messages until stdin closes, then print ``{"received": n}``."""
    count = 0
    lock = threading.Lock()

    def on_message(message: Message) -> None:
        nonlocal count
        if slow_ms > 0:
            time.sleep(slow_ms / 1000)
        with lock:
            count += 1

    with Bus(BusConfig(listen=[], connect=[endpoint])) as bus:
        bus.subscribe(keyexpr, on_message)
        print("ready", flush=True)
        sys.stdin.read()
        with lock:
            received = count
    print(json.dumps({"received": received}), flush=True)
    return 0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=3.0, help="seconds per case (default 3)")
    parser.add_argument("--port", type=int, default=0, help="sender TCP port on loopback (default: free)")
    parser.add_argument("--slow-ms", type=float, default=10.0, help="slow subscriber sleep per message, ms")


def run(args: argparse.Namespace) -> int:
    if args.seconds <= 0:
        raise SystemExit(f"ela bench bus: --seconds={args.seconds}: expected > 0")
    endpoint = f"tcp/127.0.0.1:{args.port or free_port()}"
    frame = png_frame()
    one_kb = json.dumps(json_payload()).encode()
    console = Console()
    with Bus(BusConfig(listen=[endpoint])) as bus:
        results = [
            run_case(bus, endpoint, "json-1KB", args.seconds, one_kb, "application/json", slow_ms=0),
            run_case(bus, endpoint, "png-64x64", args.seconds, frame, "image/png", slow_ms=0),
            run_case(bus, endpoint, "no-sub", args.seconds, one_kb, "application/json"),
            run_case(bus, endpoint, "slow-sub", args.seconds, one_kb, "application/json", args.slow_ms),
        ]
    table = Table(title=f"ela bench bus  ({endpoint}, {args.seconds:g} s per case)")
    for column in ("case", "bytes", "sent", "sent/s", "recv", "recv/s", "recv %"):
        table.add_column(column, justify="left" if column == "case" else "right")
    sizes = [len(one_kb), len(frame), len(one_kb), len(one_kb)]
    for result, size in zip(results, sizes, strict=True):
        got = result.received
        table.add_row(
            result.name,
            str(size),
            str(result.sent),
            f"{result.publish_rate:,.0f}",
            "-" if got is None else str(got),
            "-" if got is None else f"{result.receive_rate:,.0f}",
            "-" if got is None else f"{got / result.sent:.1%}",
        )
    console.print(table)
    baseline, slow = results[2], results[3]
    ratio = slow.publish_rate / baseline.publish_rate
    console.print(
        f"publish msg/s slow-sub ({args.slow_ms:g} ms/msg) / no-sub: "
        f"{slow.publish_rate:,.0f} / {baseline.publish_rate:,.0f} = {ratio:.2f} (about 1: never waits)"
    )
    blocking = 1000.0 / args.slow_ms if args.slow_ms > 0 else float("inf")
    console.print(
        f"a publisher that waited for the slow subscriber would reach {blocking:,.0f} msg/s; "
        f"slow-sub published {slow.publish_rate / blocking:,.0f}x that"
    )
    console.print(
        f"recv msg/s png-64x64 / json-1KB: {results[1].receive_rate:,.0f} / {results[0].receive_rate:,.0f}"
        f" = {results[1].receive_rate / results[0].receive_rate:.2f}"
    )
    return 0


if __name__ == "__main__" and len(sys.argv) == 5 and sys.argv[1] == "--receiver":
    sys.exit(receiver_main(sys.argv[2], sys.argv[3], float(sys.argv[4])))
