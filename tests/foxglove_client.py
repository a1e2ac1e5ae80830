"""A minimal client of the Foxglove WebSocket protocol (``foxglove.sdk.v1``) for tests of the live server."""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager


class FoxgloveClient:
    """Subscribes to every channel the server advertises and collects (topic, log time ns, payload) of
    the message frames it receives."""

    def __init__(self, ws):
        self.ws = ws
        self.channels: dict[int, dict] = {}  # subscription id -> the advertised channel
        self.messages: list[tuple[str, int, bytes]] = []

    def receive_until(self, done: Callable[[], bool], timeout: float = 10.0) -> None:
        """Read frames until ``done()`` or ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            try:
                frame = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    new = {len(self.channels) + i: c for i, c in enumerate(op["channels"])}
                    self.channels.update(new)
                    subs = [{"id": i, "channelId": c["id"]} for i, c in new.items()]
                    self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif frame[0] == 0x01:  # message data: opcode u8, subscription id u32, log time u64, payload
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                self.messages.append((self.channels[sub]["topic"], log_time, frame[13:]))

    def topics(self) -> set[str]:
        return {topic for topic, _, _ in self.messages}

    def schema_names(self) -> dict[str, str]:
        """Topic -> schema name of every advertised channel."""
        return {c["topic"]: c["schemaName"] for c in self.channels.values()}


@contextmanager
def foxglove_client(port: int, host: str = "127.0.0.1") -> Iterator[FoxgloveClient]:
    """A ``FoxgloveClient`` connected to ``ws://host:port`` (needs the websockets package)."""
    from websockets.sync.client import connect

    with connect(f"ws://{host}:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
        yield FoxgloveClient(ws)
