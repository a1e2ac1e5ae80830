"""``ela monitor [KEYEXPR]``: a live terminal table of the telemetry streams on the zenoh bus.

One row per key: message count, rate over a sliding window, the last value (JSON shortened, or
``<png 4.1 KB>`` for frames) and the age of the last message.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from rich.console import Console
from rich.live import Live
from rich.table import Table

from ela.platform.bus import Bus, BusConfig, Message

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"  # BusConfig's default listen endpoint: where a local job listens


@dataclass
class StreamStats:
    """What the monitor knows of one key."""

    count: int = 0  # messages seen
    last_value: str = ""  # the last message, shortened for the table
    last_time: float = 0.0  # monotonic seconds of the last message
    times: deque = field(default_factory=deque)  # monotonic arrival times inside the rate window


def human_size(n: int) -> str:
    """``512 B``, ``4.1 KB``, ``2.3 MB`` (1 KB = 1024 bytes)."""
    if n < 1024:
        return f"{n} B"
    if n < 1024 * 1024:
        return f"{n / 1024:.1f} KB"
    return f"{n / (1024 * 1024):.1f} MB"


def summarize(message: Message, width: int = 60) -> str:
    """The message as one short line: compact JSON cut to ``width`` characters, or ``<png 4.1 KB>``."""
    encoding = message.encoding.split(";")[0]
    if encoding == "application/json" or encoding.startswith("text/"):
        try:
            text = json.dumps(message.json(), separators=(",", ":"))
        except ValueError:
            text = message.payload.decode("utf-8", "replace")
        return text if len(text) <= width else text[: width - 1] + "…"
    kind = encoding.split("/")[-1] or "bytes"
    return f"<{kind} {human_size(len(message.payload))}>"


class StreamTable:
    """Thread-safe per-key statistics fed by bus callbacks, rendered as a rich table."""

    def __init__(self, window_s: float = 5.0):
        self.window_s = window_s  # seconds of history for the rate
        self.streams: dict[str, StreamStats] = {}
        self._lock = threading.Lock()

    def add(self, message: Message) -> None:
        now = time.monotonic()
        value = summarize(message)
        with self._lock:
            stats = self.streams.setdefault(message.key, StreamStats())
            stats.count += 1
            stats.last_value = value
            stats.last_time = now
            stats.times.append(now)

    def render(self, title: str) -> Table:
        now = time.monotonic()
        table = Table(title=title, expand=False)
        table.add_column("key", overflow="fold")
        table.add_column("count", justify="right")
        table.add_column("rate msg/s", justify="right")
        table.add_column("last value", overflow="ellipsis", max_width=64)
        table.add_column("age s", justify="right")
        with self._lock:
            for key in sorted(self.streams):
                stats = self.streams[key]
                while stats.times and stats.times[0] < now - self.window_s:
                    stats.times.popleft()
                span = min(self.window_s, max(now - stats.times[0], 1e-3)) if stats.times else self.window_s
                rate = len(stats.times) / span if len(stats.times) > 1 else 0.0
                age = now - stats.last_time
                table.add_row(key, str(stats.count), f"{rate:.1f}", stats.last_value, f"{age:.1f}")
        return table


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("keyexpr", nargs="?", default="ela/**", help="key expression (default ela/**)")
    parser.add_argument(
        "--listen", action="append", default=None, help="endpoint to listen on (repeatable; default none)"
    )
    parser.add_argument(
        "--connect",
        action="append",
        default=None,
        help=f"endpoint of a running job's bus (repeatable; default {DEFAULT_CONNECT})",
    )
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--once", action="store_true", help="print one table after --duration and exit")
    parser.add_argument("--window", type=float, default=5.0, help="sliding window for the rate, seconds")


def run(args: argparse.Namespace) -> int:
    if args.once and args.duration is None:
        args.duration = 2.0
    if args.duration is not None and args.duration < 0:
        raise SystemExit(f"ela monitor: --duration={args.duration}: expected seconds >= 0")
    config = BusConfig(listen=args.listen or [], connect=args.connect or [DEFAULT_CONNECT])
    table = StreamTable(window_s=args.window)
    title = f"ela monitor {args.keyexpr}  (connect {', '.join(config.connect)})"
    console = Console()
    with Bus(config) as bus:
        bus.subscribe(args.keyexpr, table.add)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        if args.once:
            time.sleep(args.duration)
            console.print(table.render(title))
            return 0
        try:
            with Live(table.render(title), console=console, refresh_per_second=4) as live:
                while deadline is None or time.monotonic() < deadline:
                    time.sleep(0.25)
                    live.update(table.render(title))
        except KeyboardInterrupt:
            pass
    return 0
