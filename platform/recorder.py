"""MCAP recordings of telemetry that Foxglove opens, written through the Foxglove SDK.

``McapRecorder`` is a ``FoxgloveSink`` (ela.platform.foxglove_sink) whose context writes a chunked MCAP
file directly at its path: ela's JSON streams with JSON Schemas named ``ela.<stream>``, frames as
``foxglove.CompressedImage``, the SDK's well-known messages (frame transforms, scene entities, camera
calibrations, joint states) in protobuf, and metadata records (``write_metadata``; an ``ela`` record with
the version and git commit opens every file). Every finished chunk goes to the OS at once, and the chunk
in progress is ended at every episode end (an ``.../episode`` message with ``"event": "end"``) and at
least every ``flush_every_s`` seconds, so a crash loses at most those last seconds. ``Recorder`` records
a key expression of the bus. ``read_messages`` reads a file cut short by a crash up to its last complete
chunk and warns (:class:`TruncatedRecording`) that it was cut; protobuf messages come back as dicts.
"""

from __future__ import annotations

import base64
import functools
import json
import math
import os
import threading
import warnings
import weakref
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.exceptions import EndOfFile, InvalidMagic
from mcap.records import Channel, Chunk, Footer, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk

from ela.platform.bus import Bus, Message, Subscription
from ela.platform.foxglove_sink import (  # noqa: F401 - the schema names and helpers callers import from here
    IMAGE_FORMATS,
    IMAGE_SCHEMA,
    IMAGE_SCHEMA_NAME,
    FoxgloveSink,
    infer_schema,
)
from ela.platform.provenance import provenance

_COMPRESSION = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}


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


class _FlushingFile:
    """A file that hands each write to the OS at once (the writer hands over a whole chunk per write)."""

    def __init__(self, path: Path):
        self._file = open(path, "wb")  # noqa: SIM115 - closed by McapRecorder.close

    def write(self, data: bytes) -> int:
        n = self._file.write(data)
        self._file.flush()
        return n

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._file.seek(offset, whence)

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class McapRecorder(FoxgloveSink):
    """Write JSON messages, compressed frames and Foxglove messages to the MCAP file at ``path`` (parents
    created). Thread-safe. Each topic gets one channel and one schema, registered at its first message.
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
        super().__init__()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _FlushingFile(self.path)
        options = MCAPWriteOptions(
            compression=_COMPRESSION[self.config.compression],
            chunk_size=self.config.chunk_size,
            profile="",
            compression_threads=0,  # compress in the writing thread: no thread pool per recording
            disable_seeking=True,  # build each chunk in memory and write it whole: no half chunk on disk
        )
        self._writer = foxglove.open_mcap(self._file, context=self._context, writer_options=options)
        self._writer.write_metadata("ela", provenance())
        self._unflushed = 0  # messages written since the last flush (maybe in the chunk in progress)
        self.flushes = 0  # chunks ended early: by an episode end, the timer or flush()
        self._stop = threading.Event()
        if every > 0:  # the thread holds only a weak reference: a recorder nobody closes still goes away
            thread = threading.Thread(
                target=_flush_every, args=(weakref.ref(self), self._stop, every), daemon=True
            )
            thread.start()

    def __repr__(self) -> str:
        return f"McapRecorder {self.path}"

    def _logged(self, topic: str, payload: Any, log_time_ns: int, message: dict | None) -> None:
        self._unflushed += 1
        if message is not None and topic.endswith("/episode") and message.get("event") == "end":
            self._flush_locked()  # an episode on disk whole, however long the next one runs

    def write_metadata(self, name: str, metadata: dict[str, Any]) -> None:
        """Write an MCAP metadata record ``name`` (values written as strings; None values left out).
        It ends the chunk in progress, as any record outside a chunk does."""
        values = {str(k): str(v) for k, v in metadata.items() if v is not None}
        with self._lock:
            if self._closed:
                raise ValueError(f"{self} is closed; cannot write metadata {name!r}")
            self._writer.write_metadata(name, values)
            self._unflushed = 0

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
        super().close()

    def _close_sinks(self) -> None:
        self._writer.close()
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
    """One message read back: ``data`` is the decoded JSON, or a protobuf message as a dict (its fields by
    name, times as ``{"sec", "nsec"}``); ``image_bytes`` the frame for images."""

    topic: str
    log_time_ns: int
    schema_name: str
    data: dict

    @property
    def image_bytes(self) -> bytes | None:
        if self.schema_name != IMAGE_SCHEMA_NAME:
            return None
        data = self.data["data"]
        return data if isinstance(data, bytes) else base64.b64decode(data)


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
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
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
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, McapMessage):
                    channel = channels[rec.channel_id]
                    schema = schemas.get(channel.schema_id)
                    n += 1
                    if wanted is None or channel.topic in wanted:
                        data = _decode(channel.message_encoding, schema, rec.data)
                        yield RecordedMessage(
                            channel.topic, rec.log_time, schema.name if schema else "", data
                        )


def topics(path: str | os.PathLike) -> dict[str, int]:
    """Message count per topic of the MCAP file at ``path`` (complete chunks of a truncated file)."""
    counts: dict[str, int] = {}
    for message in read_messages(path):
        counts[message.topic] = counts.get(message.topic, 0) + 1
    return counts


def _decode(encoding: str, schema: Schema | None, data: bytes) -> dict:
    """A message's dict: JSON parsed, protobuf decoded with the schema's descriptors."""
    if encoding != "protobuf":
        return json.loads(data)
    if schema is None or schema.encoding != "protobuf":
        raise ValueError(f"a protobuf message without a protobuf schema ({schema and schema.encoding!r})")
    message = _protobuf_class(schema.name, schema.data)()
    message.ParseFromString(data)
    return _protobuf_dict(message)


@functools.cache
def _protobuf_class(name: str, descriptor_set: bytes) -> type:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(descriptor_set).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


_TIMES = ("google.protobuf.Timestamp", "google.protobuf.Duration")


def _protobuf_dict(message: Any) -> Any:
    """Every field of ``message`` by name (defaults too), times as Foxglove's ``{"sec", "nsec"}``."""
    if message.DESCRIPTOR.full_name in _TIMES:
        return {"sec": message.seconds, "nsec": message.nanos}
    out = {}
    for field in message.DESCRIPTOR.fields:
        value = getattr(message, field.name)
        is_message = field.message_type is not None
        # is_repeated replaced label in protobuf 6
        repeated = field.is_repeated if hasattr(field, "is_repeated") else field.label == field.LABEL_REPEATED
        if repeated:
            out[field.name] = [_protobuf_dict(v) if is_message else v for v in value]
        else:
            out[field.name] = _protobuf_dict(value) if is_message else value
    return out
