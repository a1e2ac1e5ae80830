"""MCAP recordings of telemetry that Foxglove opens: JSON channels with JSON Schemas, frames as
``foxglove.CompressedImage``.

``McapRecorder`` writes a chunked MCAP file directly at its path; every finished chunk goes to the OS
at once, and the chunk in progress is ended at every episode end (an ``.../episode`` message with
``"event": "end"``) and at least every ``flush_every_s`` seconds, so a crash loses at most those last
seconds. ``Recorder`` records a key expression of the bus. ``read_messages`` reads a file cut short by a
crash up to its last complete chunk and warns (:class:`TruncatedRecording`) that it was cut.
"""

from __future__ import annotations

import base64
import json
import math
import os
import threading
import time
import warnings
import weakref
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import EndOfFile, InvalidMagic
from mcap.records import Channel, Chunk, Footer, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from ela.platform.bus import Bus, Message, Subscription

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
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


@dataclass
class RecorderConfig:
    """How MCAP recordings are written."""

    # Bytes of messages per chunk before it is compressed and written; a crash loses at most one chunk.
    chunk_size: int = 256 * 1024
    # Chunk compression: "zstd", "lz4" or "none" (Foxglove reads all three).
    compression: str = "zstd"
    # Seconds between writes of the chunk in progress, so a crash loses at most this much of a slow
    # stream (and a stream that stops is on disk this long after); 0 turns the timer off.
    flush_every_s: float = 2.0


class TruncatedRecording(UserWarning):
    """An MCAP file that ends before its footer (a crash, or still being written), or is damaged."""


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


class _FlushingFile:
    """A file that hands each write to the OS at once (mcap buffers a whole chunk per write)."""

    def __init__(self, path: Path):
        self._file = open(path, "wb")  # noqa: SIM115 - closed by McapRecorder.close

    def write(self, data: bytes) -> int:
        n = self._file.write(data)
        self._file.flush()
        return n

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class McapRecorder:
    """Write JSON messages and compressed frames to the MCAP file at ``path`` (parents created).

    Thread-safe. Each topic gets one channel and one schema, registered at its first message.
    """

    def __init__(self, path: str | os.PathLike, config: RecorderConfig | None = None):
        self.config = config or RecorderConfig()
        if self.config.compression not in _COMPRESSION:
            raise ValueError(
                f"RecorderConfig.compression={self.config.compression!r}: "
                f"expected one of {sorted(_COMPRESSION)}"
            )
        every = self.config.flush_every_s
        if (
            isinstance(every, bool)
            or not isinstance(every, int | float)
            or not math.isfinite(every)
            or every < 0
        ):
            raise ValueError(f"RecorderConfig.flush_every_s={every!r}: expected seconds >= 0 (0: no timer)")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _FlushingFile(self.path)
        self._writer = Writer(
            self._file, chunk_size=self.config.chunk_size, compression=_COMPRESSION[self.config.compression]
        )
        self._writer.start(profile="", library="ela")
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._unflushed = 0  # messages written since the last flush (maybe in the chunk in progress)
        self.count = 0  # messages written
        self.flushes = 0  # chunks ended early: by an episode end, the timer or flush()
        self._stop = threading.Event()
        if every > 0:  # the thread holds only a weak reference: a recorder nobody closes still goes away
            thread = threading.Thread(
                target=_flush_every, args=(weakref.ref(self), self._stop, every), daemon=True
            )
            thread.start()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _channel(self, topic: str, schema: dict[str, Any]) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is None:
            name = str(schema.get("title") or topic)
            schema_id = self._writer.register_schema(name, "jsonschema", json.dumps(schema).encode())
            channel_id = self._writer.register_channel(topic, "json", schema_id)
            self._channels[topic] = channel_id
        return channel_id

    def _write(self, topic: str, message: dict, log_time_ns: int | None, schema: dict | None) -> None:
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        data = json.dumps(message, default=_json_default).encode()
        with self._lock:
            if self._closed:
                raise ValueError(f"McapRecorder {self.path} is closed; cannot write topic {topic!r}")
            channel_id = self._channel(topic, schema or infer_schema(topic, message))
            self._writer.add_message(channel_id, log_time=log_time, data=data, publish_time=log_time)
            self.count += 1
            self._unflushed += 1
            if topic.endswith("/episode") and message.get("event") == "end":
                self._flush_locked()  # an episode on disk whole, however long the next one runs

    def write_json(
        self, topic: str, message: dict, log_time_ns: int | None = None, schema: dict | None = None
    ) -> None:
        """Write ``message`` on ``topic``; log time in ns since the Unix epoch (default: now).

        ``schema`` (a JSON Schema dict) is used at the topic's first message; by default one is inferred.
        """
        if not isinstance(message, dict):
            raise TypeError(
                f"McapRecorder.write_json on {topic!r}: expected a dict, got {type(message).__name__}"
            )
        self._write(topic, message, log_time_ns, schema)

    def write_image(
        self,
        topic: str,
        data: bytes,
        format: str = "png",
        log_time_ns: int | None = None,
        frame_id: str = "camera",
    ) -> None:
        """Write an encoded frame (``format`` png, jpeg or webp) as a ``foxglove.CompressedImage``."""
        fmt = "jpeg" if format == "jpg" else format
        if fmt not in IMAGE_FORMATS:
            raise ValueError(
                f"McapRecorder.write_image on {topic!r}: format={format!r}, expected {IMAGE_FORMATS}"
            )
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        message = {
            "timestamp": {"sec": log_time // 10**9, "nsec": log_time % 10**9},
            "frame_id": frame_id,
            "data": base64.b64encode(data).decode("ascii"),
            "format": fmt,
        }
        self._write(topic, message, log_time, IMAGE_SCHEMA)

    def flush(self) -> None:
        """End the chunk in progress and hand it to the OS (nothing when no message is waiting)."""
        with self._lock:
            self._flush_locked()

    def _flush_locked(self) -> None:
        if not self._closed and self._unflushed:
            self._writer.flush()
            self._unflushed = 0
            self.flushes += 1

    def close(self) -> None:
        """Write the summary (index, statistics) and close the file; safe to call twice."""
        self._stop.set()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            self._file.close()


def _flush_every(ref: weakref.ref, stop: threading.Event, seconds: float) -> None:
    """The timer thread of a McapRecorder: flush it every ``seconds`` until it is closed or gone."""
    while not stop.wait(seconds):
        recorder = ref()
        if recorder is None:
            return
        recorder.flush()
        del recorder


class Recorder:
    """Record every bus message matching ``keyexpr`` into the MCAP file at ``path``.

    Topic = the message's key; ``image/png`` and ``image/jpeg`` become ``foxglove.CompressedImage``,
    everything else JSON (non-JSON bytes as ``{"encoding", "data_base64"}``). Log time = receive time.
    """

    def __init__(self, bus: Bus, keyexpr: str, path: str | os.PathLike, config: RecorderConfig | None = None):
        self.bus = bus
        self.keyexpr = keyexpr
        self.path = Path(path)
        self.config = config or RecorderConfig()
        self._mcap: McapRecorder | None = None
        self._subscription: Subscription | None = None
        self.count = 0  # messages recorded
        self.counts: dict[str, int] = {}  # messages recorded per topic

    def __enter__(self) -> Recorder:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Open the file and subscribe."""
        if self._mcap is not None:
            raise RuntimeError(f"Recorder for {self.keyexpr!r} into {self.path} is already started")
        self._mcap = McapRecorder(self.path, self.config)
        self._subscription = self.bus.subscribe(self.keyexpr, self._on_message)

    def _on_message(self, message: Message) -> None:
        mcap = self._mcap
        if mcap is None:
            return
        encoding = message.encoding.split(";")[0]
        try:
            if encoding.startswith("image/"):
                mcap.write_image(message.key, message.payload, encoding[6:], message.timestamp_ns)
            else:
                try:
                    value = message.json()
                except ValueError:
                    value = None
                if not isinstance(value, dict):
                    value = {"encoding": encoding, "data_base64": base64.b64encode(message.payload).decode()}
                mcap.write_json(message.key, value, message.timestamp_ns)
        except ValueError:
            return  # closed while a late sample was in flight, or an unknown image format
        self.count += 1
        self.counts[message.key] = self.counts.get(message.key, 0) + 1

    def stop(self) -> None:
        """Unsubscribe and close the file (its summary written); safe to call twice."""
        if self._subscription is not None:
            self._subscription.close()
            self._subscription = None
        if self._mcap is not None:
            self._mcap.close()
            self._mcap = None


@dataclass
class RecordedMessage:
    """One message read back: ``data`` is the decoded JSON; ``image_bytes`` the frame for images."""

    topic: str
    log_time_ns: int
    schema_name: str
    data: dict

    @property
    def image_bytes(self) -> bytes | None:
        if self.schema_name != IMAGE_SCHEMA_NAME:
            return None
        return base64.b64decode(self.data["data"])


class _StrictFile:
    """A reader that raises EndOfFile on a short read, so a cut record ends the stream cleanly; ``count``
    is the bytes read so far."""

    def __init__(self, file: IO[bytes]):
        self._file = file
        self.count = 0

    def read(self, n: int) -> bytes:
        data = self._file.read(n)
        self.count += len(data)
        if len(data) < n:
            raise EndOfFile()
        return data


def read_messages(path: str | os.PathLike, topics: list[str] | None = None) -> Iterator[RecordedMessage]:
    """The messages of the MCAP file at ``path`` in file order, optionally only ``topics``.

    A file cut short (a crash, or still being written) or damaged yields the messages of its complete
    chunks up to the cut, then warns :class:`TruncatedRecording` naming the file, the byte where its
    readable part ends and the messages read. ValueError naming the file when it is not MCAP at all.
    """
    wanted = set(topics) if topics is not None else None
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    good, chunks, n = 0, 0, 0  # the end of the last whole record (bytes), chunks and messages read
    with open(path, "rb") as file:
        strict = _StrictFile(file)
        records = StreamReader(strict, emit_chunks=True).records
        while True:
            try:
                record = next(records)
                inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            except StopIteration:
                return  # the footer and the closing magic: the file is whole
            except InvalidMagic as err:
                raise ValueError(f"{path} is not an MCAP file: {err}") from None
            except Exception as err:  # EndOfFile: cut; CRC, zstd, struct errors: damaged bytes
                size = os.fstat(file.fileno()).st_size
                why = "ends" if isinstance(err, EndOfFile) else f"is damaged ({err or type(err).__name__})"
                warnings.warn(
                    TruncatedRecording(
                        f"MCAP file {path} {why} at byte {good} of {size}, before its footer (a crash, or "
                        f"still being written): read {n} messages from {chunks} complete chunks"
                    ),
                    stacklevel=2,
                )
                return
            good = strict.count
            chunks += isinstance(record, Chunk)
            if isinstance(record, Footer):
                continue
            for rec in inner:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, rec.schema_id)
                elif isinstance(rec, McapMessage):
                    topic, schema_id = channels[rec.channel_id]
                    n += 1
                    if wanted is None or topic in wanted:
                        yield RecordedMessage(
                            topic, rec.log_time, schemas.get(schema_id, ""), json.loads(rec.data)
                        )


def topics(path: str | os.PathLike) -> dict[str, int]:
    """Message count per topic of the MCAP file at ``path`` (complete chunks of a truncated file)."""
    counts: dict[str, int] = {}
    for message in read_messages(path):
        counts[message.topic] = counts.get(message.topic, 0) + 1
    return counts


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)
