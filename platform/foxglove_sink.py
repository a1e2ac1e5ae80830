"""Telemetry through the Foxglove SDK: a ``foxglove.Context`` per sink and one channel per topic.

A ``FoxgloveSink`` takes three kinds of message, each on its own topic:

- ``write_json``: ela's own messages, JSON with a JSON Schema named after the stream (the topic's last
  part: ``ela.joint_state``), given or inferred from the topic's first message;
- ``write_image``: encoded camera frames as ``foxglove.CompressedImage`` (JSON, Foxglove's JSON Schema);
- ``write_message``: the SDK's well-known messages (``foxglove.messages``: ``FrameTransforms``,
  ``SceneUpdate``, ``CameraCalibration``, ``JointStates``, ...), protobuf with the SDK's schemas.

What the sink's context feeds decides where they go: an MCAP file (``ela.platform.recorder``'s
``McapRecorder``) or the SDK's WebSocket server (``LiveServer``, what the Foxglove app opens live): the
same channels either way.
"""

from __future__ import annotations

import base64
import json
import threading
import time
from typing import Any

import foxglove
import foxglove.channel
import foxglove.channels
from foxglove.websocket import ServerListener

IMAGE_SCHEMA_NAME = "foxglove.CompressedImage"
# The foxglove.CompressedImage JSON Schema (github.com/foxglove/schemas, schemas/jsonschema).
IMAGE_SCHEMA: dict[str, Any] = {
    "title": IMAGE_SCHEMA_NAME,
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
            "description": "Timestamp of image",
        },
        "frame_id": {"type": "string", "description": "Frame of reference for the image."},
        "data": {"type": "string", "contentEncoding": "base64", "description": "Compressed image data"},
        "format": {"type": "string", "description": "Image format: jpeg, png or webp"},
    },
}
IMAGE_FORMATS = ("png", "jpeg", "webp")
LIVE_HOST = "127.0.0.1"  # the live server listens on this machine only unless told otherwise


def schema_title(topic: str) -> str:
    """The stable schema name of an ela stream: ``ela.<last part of the topic>`` (no run id in it)."""
    return f"ela.{topic.rsplit('/', 1)[-1]}"


def infer_schema(title: str, message: dict) -> dict[str, Any]:
    """A permissive JSON Schema from the keys and value types of ``message`` (numbers stay numbers)."""
    return {
        "title": title,
        "type": "object",
        "properties": {key: {"type": _json_type(value)} for key, value in message.items()},
        "additionalProperties": True,
    }


def _json_type(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int | float):
        return "number"  # an int key may carry a float later; "number" accepts both
    if isinstance(value, str):
        return "string"
    if isinstance(value, list | tuple):
        return "array"
    if isinstance(value, dict):
        return "object"
    return "null" if value is None else "string"


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


def timestamp(log_time_ns: int) -> foxglove.messages.Timestamp:
    """A ``foxglove.messages.Timestamp`` of ``log_time_ns`` ns."""
    return foxglove.messages.Timestamp(int(log_time_ns) // 10**9, int(log_time_ns) % 10**9)


class FoxgloveSink:
    """Channels of a ``foxglove.Context``; what its sinks receive is decided by the subclass.

    Thread-safe. Each topic gets one channel and one schema, at its first message.
    """

    def __init__(self) -> None:
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._closed = False
        self.count = 0  # messages written

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _channel(self, topic: str, make) -> Any:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = make()
        return channel

    def _log(self, topic: str, make, payload: Any, log_time_ns: int | None, message: dict | None) -> None:
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        with self._lock:
            if self._closed:
                raise ValueError(f"{self} is closed; cannot write topic {topic!r}")
            self._channel(topic, make).log(payload, log_time=log_time)
            self.count += 1
            self._logged(topic, payload, log_time, message)

    def _logged(self, topic: str, payload: Any, log_time_ns: int, message: dict | None) -> None:
        """Called under the lock after each message (``message``: the dict of a JSON one, else None)."""

    def _json_channel(self, topic: str, schema: dict) -> foxglove.Channel:
        name = str(schema.get("title") or schema_title(topic))
        data = json.dumps(schema).encode()
        return foxglove.Channel(
            topic,
            schema=foxglove.Schema(name=name, encoding="jsonschema", data=data),
            message_encoding="json",
            context=self._context,
        )

    def write_json(
        self, topic: str, message: dict, log_time_ns: int | None = None, schema: dict | None = None
    ) -> None:
        """Write ``message`` on ``topic``; log time in ns (default: now, since the Unix epoch).

        ``schema`` (a JSON Schema dict) is used at the topic's first message; by default one is inferred
        and named ``schema_title(topic)``.
        """
        if not isinstance(message, dict):
            raise TypeError(
                f"write_json on {topic!r} to {self}: expected a dict, got {type(message).__name__}"
            )
        data = json.dumps(message, default=_json_default).encode()
        make = lambda: self._json_channel(topic, schema or infer_schema(schema_title(topic), message))  # noqa: E731
        self._log(topic, make, data, log_time_ns, message)

    def write_image(
        self,
        topic: str,
        data: bytes,
        format: str = "png",
        log_time_ns: int | None = None,
        frame_id: str = "camera",
    ) -> None:
        """Write an encoded frame (``format`` png, jpeg or webp) as a ``foxglove.CompressedImage`` in the
        camera frame ``frame_id``."""
        fmt = "jpeg" if format == "jpg" else format
        if fmt not in IMAGE_FORMATS:
            raise ValueError(
                f"write_image on {topic!r} to {self}: format={format!r}, expected {IMAGE_FORMATS}"
            )
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        message = {
            "timestamp": {"sec": log_time // 10**9, "nsec": log_time % 10**9},
            "frame_id": frame_id,
            "data": base64.b64encode(data).decode("ascii"),
            "format": fmt,
        }
        payload = json.dumps(message).encode()
        self._log(topic, lambda: self._json_channel(topic, IMAGE_SCHEMA), payload, log_time, message)

    def write_message(self, topic: str, message: Any, log_time_ns: int | None = None) -> None:
        """Write a well-known Foxglove message (an instance of a ``foxglove.messages`` class) on ``topic``
        through the SDK's typed channel for it (schema ``foxglove.<Class>``, protobuf)."""
        kind = type(message).__name__
        channel_class = getattr(foxglove.channels, f"{kind}Channel", None)
        if channel_class is None or type(message).__module__.split(".")[0] != "foxglove":
            raise TypeError(f"write_message on {topic!r} to {self}: {kind} is not a foxglove.messages type")
        self._log(topic, lambda: channel_class(topic, context=self._context), message, log_time_ns, None)

    def write_metadata(self, name: str, metadata: dict[str, Any]) -> None:
        """Record ``metadata`` (values as strings) under ``name`` where the sink keeps records (an MCAP
        file does, a live server does not)."""

    def close(self) -> None:
        """Close every channel; safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._close_sinks()
            for channel in self._channels.values():
                channel.close()
                # the SDK keeps every JSON Channel in a module-level table for foxglove.log: let go of ours
                foxglove.channel._channels_by_id.pop(channel.id(), None)
            self._channels.clear()

    def _close_sinks(self) -> None:
        """Finish what the context writes to (under the lock, before the channels close)."""


class _Latch(ServerListener):
    """The SDK server's listener: a client that subscribes to a topic gets its last message again, so a
    Foxglove app that connects mid-episode sees the scene, the calibrations and the latest pose at once."""

    def __init__(self, server: LiveServer):
        self._server = server

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._server._resend(channel.topic)


class LiveServer(FoxgloveSink):
    """Serve what is written to it through the Foxglove SDK's WebSocket server at ``host``:``port``
    (``port`` 0: a free one, see ``.port``); open ``ws://127.0.0.1:<port>`` in the Foxglove app.

    Never blocks the writer: a slow client loses its oldest messages (the SDK's backlog).
    """

    def __init__(self, port: int = 8765, host: str = LIVE_HOST, name: str = "ela"):
        super().__init__()
        self._last: dict[str, tuple[Any, int]] = {}  # topic -> (payload, log time ns) of its last message
        self._server = foxglove.start_server(
            name=name, host=host, port=int(port), context=self._context, server_listener=_Latch(self)
        )
        self.host, self.port = host, self._server.port  # the port it got, for port 0

    def __repr__(self) -> str:
        return f"LiveServer(ws://{self.host}:{self.port})"

    def _logged(self, topic: str, payload: Any, log_time_ns: int, message: dict | None) -> None:
        self._last[topic] = (payload, log_time_ns)

    def _resend(self, topic: str) -> None:
        with self._lock:  # the SDK calls this from its server thread
            last, channel = self._last.get(topic), self._channels.get(topic)
            closed = self._closed
        if last is not None and channel is not None and not closed:
            channel.log(last[0], log_time=last[1])

    def _close_sinks(self) -> None:
        self._server.stop()
