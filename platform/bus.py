"""The telemetry bus: one zenoh session per process, publishing JSON and frames that never block the work.

Keys follow ``ela/<run_id>/<role>/<worker>/<stream>`` (``telemetry_key``). Publishers use congestion
control DROP, so a slow or absent subscriber costs the publisher nothing: zenoh drops what it cannot
send. A transport error while publishing is logged once and swallowed; telemetry never fails the work.
When the bus cannot open (most often: another job's driver holds the hub port), ``open_bus`` says so in
one line on stderr and the work goes on without telemetry.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

log = logging.getLogger(__name__)

KEY_PREFIX = "ela"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"  # where a job's driver listens and `ela monitor` connects
# Characters that zenoh reserves in key expressions (wildcards, verbatim chunks, selectors).
_FORBIDDEN = ("/", "*", "$", "#", "?")


@dataclass
class BusConfig:
    """How this process's zenoh session meets the others."""

    # Endpoints this session listens on; loopback only by default (DESIGN.md, secure by default).
    listen: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    # Endpoints of other peers or routers to connect to (multi-host: their listen endpoints).
    connect: list[str] = field(default_factory=list)
    # Multicast scouting finds peers on the LAN by itself; off so nothing leaves loopback unasked.
    scouting: bool = False
    # zenoh session mode: "peer" (default, no router needed) or "client" (through a router).
    mode: str = "peer"

    @classmethod
    def join(cls, hub: str = DEFAULT_ENDPOINT, host: str = "127.0.0.1") -> BusConfig:
        """A worker's config: listen on a free port of ``host`` and connect to ``hub`` (the driver's bus).

        Only one process can listen on the hub endpoint; the others join it. The hub need not be up
        yet (zenoh keeps trying), and a monitor connected to the hub reaches the workers through it
        (gossip). For workers on other hosts, ``host`` is an address the others can reach.
        """
        return cls(listen=[f"tcp/{host}:0"], connect=[hub])


@dataclass
class Message:
    """One received sample: ``timestamp_ns`` is the local log time (ns since the Unix epoch)."""

    key: str
    payload: bytes
    encoding: str
    timestamp_ns: int

    def json(self) -> Any:
        """The payload decoded as JSON; a ValueError names the key when it is not JSON."""
        try:
            return json.loads(self.payload)
        except ValueError as err:
            raise ValueError(f"bus message on {self.key!r} ({self.encoding}) is not JSON: {err}") from err


def telemetry_key(run_id: str, role: str, worker: str, stream: str) -> str:
    """Build ``ela/<run_id>/<role>/<worker>/<stream>``; a ValueError names the bad part."""
    parts = {"run_id": run_id, "role": role, "worker": worker, "stream": stream}
    for name, value in parts.items():
        if not isinstance(value, str) or not value:
            raise ValueError(f"telemetry key part {name}={value!r}: expected a non-empty string")
        bad = [c for c in _FORBIDDEN if c in value]
        if bad or value != value.strip():
            raise ValueError(
                f"telemetry key part {name}={value!r} contains {bad or 'surrounding whitespace'}; "
                f"expected no {' '.join(_FORBIDDEN)} and no surrounding whitespace"
            )
    return "/".join([KEY_PREFIX, run_id, role, worker, stream])


def zenoh_config(config: BusConfig) -> zenoh.Config:
    """The ``zenoh.Config`` for ``config``: mode, listen and connect endpoints, scouting."""
    if config.mode not in ("peer", "client"):
        raise ValueError(f"BusConfig.mode={config.mode!r}: expected 'peer' or 'client'")
    for name in ("listen", "connect"):
        endpoints = getattr(config, name)
        if not isinstance(endpoints, list) or not all(isinstance(e, str) and "/" in e for e in endpoints):
            raise ValueError(f"BusConfig.{name}={endpoints!r}: expected a list like ['tcp/127.0.0.1:7447']")
    zconf = zenoh.Config()
    zconf.insert_json5("mode", json.dumps(config.mode))
    zconf.insert_json5("listen/endpoints", json.dumps(config.listen))
    zconf.insert_json5("connect/endpoints", json.dumps(config.connect))
    zconf.insert_json5("scouting/multicast/enabled", json.dumps(config.scouting))
    return zconf


class Subscription:
    """A live subscription; ``close()`` stops the callbacks."""

    def __init__(self, subscriber: Any, keyexpr: str):
        self._subscriber = subscriber
        self.keyexpr = keyexpr

    def close(self) -> None:
        if self._subscriber is not None:
            try:
                self._subscriber.undeclare()
            except Exception as err:  # the session may be closed already
                log.debug("undeclare %s: %s", self.keyexpr, err)
            self._subscriber = None


class Bus:
    """A zenoh session for telemetry: ``publish_json``, ``publish_bytes``, ``subscribe``.

    Safe to call from several threads. Use as a context manager, or call ``close()``.
    """

    def __init__(self, config: BusConfig | None = None):
        self.config = config or BusConfig()
        zconf = zenoh_config(self.config)
        try:
            self.session = zenoh.open(zconf)
        except Exception as err:
            raise RuntimeError(
                f"could not open the zenoh bus (listen={self.config.listen}, connect={self.config.connect}):"
                f" {err}; is the listen port taken (workers use BusConfig.join)"
                " or, in client mode, nothing there to connect to?"
            ) from err
        self._publishers: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._subscriptions: list[Subscription] = []
        self._warned = False
        self.published = 0  # messages handed to zenoh (sent or dropped by congestion control)
        self.failed = 0  # publishes that raised and were swallowed

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _publisher(self, key: str) -> Any:
        pub = self._publishers.get(key)  # the common case, without the lock (dict reads are atomic)
        if pub is not None:
            return pub
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
                self._publishers[key] = pub
            return pub

    def publish_bytes(self, key: str, data: bytes, encoding: str = "application/octet-stream") -> None:
        """Publish raw bytes (frames: ``image/png`` or ``image/jpeg``); never blocks, never raises."""
        try:
            self._publisher(key).put(data, encoding=encoding)
            self.published += 1
        except Exception as err:
            self.failed += 1
            if not self._warned:
                self._warned = True
                log.warning("telemetry publish on %r failed (further failures are silent): %s", key, err)

    def publish_json(self, key: str, message: dict) -> None:
        """Publish ``message`` as JSON (``application/json``); never blocks, never raises."""
        try:
            data = json.dumps(message, default=_json_default).encode()
        except (TypeError, ValueError) as err:
            self.failed += 1
            if not self._warned:
                self._warned = True
                log.warning("telemetry message on %r is not JSON-serialisable: %s", key, err)
            return
        self.publish_bytes(key, data, encoding="application/json")

    def wait_for_subscribers(self, key: str, timeout_s: float = 10.0) -> bool:
        """Wait until a subscriber matches ``key`` (seconds); True when one does. For tests and benches."""
        pub = self._publisher(key)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            status = pub.matching_status
            if getattr(status, "matching", status):
                return True
            time.sleep(0.02)
        return False

    def subscribe(self, keyexpr: str, callback: Callable[[Message], None]) -> Subscription:
        """Call ``callback(Message)`` for every sample matching ``keyexpr`` (e.g. ``ela/run1/**``).

        Callbacks run on a zenoh thread; an exception in one is logged and does not stop the others.
        """
        try:
            zenoh.KeyExpr(keyexpr)
        except Exception as err:
            raise ValueError(f"bus key expression {keyexpr!r} is not valid: {err}") from err

        def on_sample(sample: Any) -> None:
            ts = time.time_ns()
            try:
                message = Message(
                    key=str(sample.key_expr),
                    payload=sample.payload.to_bytes(),
                    encoding=str(sample.encoding),
                    timestamp_ns=ts,
                )
                callback(message)
            except Exception:
                log.exception("bus subscriber callback for %r failed", keyexpr)

        sub = Subscription(self.session.declare_subscriber(keyexpr, on_sample), keyexpr)
        self._subscriptions.append(sub)
        return sub

    def close(self) -> None:
        """Undeclare everything and close the session; safe to call twice."""
        for sub in self._subscriptions:
            sub.close()
        self._subscriptions.clear()
        with self._lock:
            for pub in self._publishers.values():
                try:
                    pub.undeclare()
                except Exception as err:
                    log.debug("undeclare publisher: %s", err)
            self._publishers.clear()
        if self.session is not None:
            try:
                self.session.close()
            except Exception as err:
                log.debug("close zenoh session: %s", err)
            self.session = None


class NullBus:
    """The API of ``Bus`` doing nothing, for code paths without telemetry.

    ``reason`` says why there is no bus: "" when telemetry was turned off, else the error.
    """

    published = 0
    failed = 0

    def __init__(self, reason: str = ""):
        self.reason = reason

    def __enter__(self) -> NullBus:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def publish_json(self, key: str, message: dict) -> None:
        pass

    def publish_bytes(self, key: str, data: bytes, encoding: str = "application/octet-stream") -> None:
        pass

    def wait_for_subscribers(self, key: str, timeout_s: float = 10.0) -> bool:
        return False

    def subscribe(self, keyexpr: str, callback: Callable[[Message], None]) -> Subscription:
        return Subscription(None, keyexpr)  # nothing arrives

    def close(self) -> None:
        pass


def open_bus(config: BusConfig | None = None, enabled: bool = True) -> Bus | NullBus:
    """A ``Bus`` for ``config``, or a ``NullBus`` when ``enabled`` is False or the bus cannot open.

    Telemetry never fails the work: when the bus cannot open (a taken port, a bad endpoint) one line
    on stderr says that telemetry is off, why, and what to change; the work goes on without it.
    """
    if not enabled:
        return NullBus()
    config = config or BusConfig()
    try:
        return Bus(config)
    except (RuntimeError, ValueError) as err:
        reason = _why_off(config, err)
        print(f"ela: telemetry OFF: {reason}", file=sys.stderr, flush=True)
        return NullBus(reason)


def _why_off(config: BusConfig, err: Exception) -> str:
    """One sentence: why the bus did not open, and what to change."""
    text = str(err)
    if "Address already in use" in text or "os error 98" in text:
        return (
            f"the bus cannot listen on {', '.join(config.listen)}: the port is taken (another job's driver, "
            "or another program); this process runs without telemetry. Give it a free port "
            "(bus.listen=[tcp/127.0.0.1:<port>]) or set telemetry=false"
        )
    fix = "check bus.listen and bus.connect, or set telemetry=false"
    return f"{text}; this process runs without telemetry ({fix})"


def _json_default(value: Any) -> Any:
    """numpy scalars and arrays, tuples in dataclasses, paths: whatever has ``tolist`` or ``__str__``."""
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)
