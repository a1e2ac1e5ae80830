"""MCAP recordings: round trips, schemas Foxglove needs, the bus recorder, and files cut short by a crash."""

from __future__ import annotations

import io
import json
import socket
import subprocess
import sys
import warnings

import numpy as np
import pytest
from mcap.reader import make_reader
from PIL import Image

from ela.platform.bus import Bus, BusConfig
from ela.platform.recorder import (
    IMAGE_SCHEMA_NAME,
    McapRecorder,
    Recorder,
    RecorderConfig,
    TruncatedRecording,
    read_messages,
    topics,
)

T0 = 1_700_000_000 * 10**9  # a fixed epoch for log times, ns


def png_bytes(seed: int, size: int = 32) -> tuple[bytes, np.ndarray]:
    pixels = np.random.default_rng(seed).integers(0, 256, (size, size, 3), dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG")
    return buffer.getvalue(), pixels


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def test_round_trip_json_and_png_frame(tmp_path):
    frame, pixels = png_bytes(seed=0)
    path = tmp_path / "deep" / "er" / "run.mcap"
    with McapRecorder(path) as rec:
        rec.write_json("ela/r/sim/w0/state", {"step": 0, "q": [0.5, -1.0], "done": False}, log_time_ns=T0)
        rec.write_image("ela/r/sim/w0/frame", frame, format="png", log_time_ns=T0 + 5, frame_id="wrist")
        rec.write_json("ela/r/sim/w0/state", {"step": 1, "q": [0.6, -1.1], "done": True}, log_time_ns=T0 + 10)
        assert rec.count == 3

    messages = list(read_messages(path))
    assert [(m.topic, m.log_time_ns) for m in messages] == [
        ("ela/r/sim/w0/state", T0),
        ("ela/r/sim/w0/frame", T0 + 5),
        ("ela/r/sim/w0/state", T0 + 10),
    ]
    assert messages[2].data == {"step": 1, "q": [0.6, -1.1], "done": True}
    assert messages[0].image_bytes is None
    image = messages[1]
    assert image.schema_name == IMAGE_SCHEMA_NAME
    assert image.data["timestamp"] == {"sec": T0 // 10**9, "nsec": 5}
    assert (image.data["frame_id"], image.data["format"]) == ("wrist", "png")
    decoded = np.asarray(Image.open(io.BytesIO(image.image_bytes)))
    np.testing.assert_array_equal(decoded, pixels)
    assert topics(path) == {"ela/r/sim/w0/state": 2, "ela/r/sim/w0/frame": 1}
    assert list(read_messages(path, topics=["ela/r/sim/w0/frame"]))[0].log_time_ns == T0 + 5


def test_schemas_are_jsonschema_registered_once_per_topic(tmp_path):
    frame, _ = png_bytes(seed=1)
    path = tmp_path / "run.mcap"
    custom = {"title": "ela.JointState", "type": "object", "properties": {"q": {"type": "array"}}}
    with McapRecorder(path) as rec:
        for i in range(5):
            rec.write_json("a/state", {"step": i, "name": "w0"}, log_time_ns=T0 + i)
            rec.write_image("a/frame", frame, format="jpg", log_time_ns=T0 + i)
            rec.write_json("a/joints", {"q": [i]}, log_time_ns=T0 + i, schema=custom)

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.schemas) == 3 and len(summary.channels) == 3
    by_topic = {ch.topic: (ch, summary.schemas[ch.schema_id]) for ch in summary.channels.values()}
    channel, schema = by_topic["a/frame"]
    assert schema.name == IMAGE_SCHEMA_NAME and schema.encoding == "jsonschema"
    assert channel.message_encoding == "json"
    assert json.loads(schema.data)["properties"]["data"]["contentEncoding"] == "base64"
    _, state_schema = by_topic["a/state"]
    assert json.loads(state_schema.data)["properties"] == {
        "step": {"type": "number"},
        "name": {"type": "string"},
    }
    assert by_topic["a/joints"][1].name == "ela.JointState"
    assert {m.data["format"] for m in read_messages(path, topics=["a/frame"])} == {"jpeg"}
    assert summary.statistics.message_count == 15


def test_bad_inputs_are_errors_naming_them(tmp_path):
    with pytest.raises(ValueError, match="compression"):
        McapRecorder(tmp_path / "x.mcap", RecorderConfig(compression="bz2"))
    for seconds in (-1, float("nan")):
        with pytest.raises(ValueError, match="flush_every_s"):
            McapRecorder(tmp_path / "x.mcap", RecorderConfig(flush_every_s=seconds))
    (tmp_path / "not.mcap").write_bytes(b"PK\x03\x04 a zip file, not a recording")
    with pytest.raises(ValueError, match=r"not\.mcap is not an MCAP file"):
        list(read_messages(tmp_path / "not.mcap"))
    with McapRecorder(tmp_path / "y.mcap") as rec:
        with pytest.raises(ValueError, match="bmp"):
            rec.write_image("t", b"", format="bmp")
        with pytest.raises(TypeError, match="'t'"):
            rec.write_json("t", [1, 2])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="closed"):
        rec.write_json("t", {"x": 1})


def chunk_ends(path) -> list[tuple[int, int]]:
    """(end offset in bytes, last message log time) of each chunk, from the complete file's index."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sorted((c.chunk_start_offset + c.chunk_length, c.message_end_time) for c in summary.chunk_indexes)


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_truncated_file_reads_exactly_the_complete_chunks(tmp_path, compression):
    path = tmp_path / "full.mcap"
    n = 400
    with McapRecorder(path, RecorderConfig(chunk_size=2048, compression=compression)) as rec:
        for i in range(n):
            rec.write_json("s", {"i": i, "pad": "x" * (i % 50)}, log_time_ns=T0 + i)
    ends = chunk_ends(path)
    assert len(ends) > 10
    data = path.read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a whole file reads without a word
        assert len(list(read_messages(path))) == n

    for fraction in (0.05, 0.3, 0.5, 0.7, 0.71, 0.9, 0.999):
        cut = int(len(data) * fraction)
        cut_path = tmp_path / f"cut-{fraction}.mcap"
        cut_path.write_bytes(data[:cut])
        complete = [last for end, last in ends if end <= cut]
        expected = (complete[-1] - T0 + 1) if complete else 0
        with pytest.warns(TruncatedRecording, match=rf"cut-{fraction}\.mcap ends at byte \d+ of {cut}\b"):
            got = [m.data["i"] for m in read_messages(cut_path)]
        assert got == list(range(expected)), f"cut at {cut} of {len(data)} bytes"
    with pytest.warns(TruncatedRecording, match=rf"read {expected} messages from {len(complete)} complete"):
        assert topics(cut_path) == {"s": expected}
    # A cut at a chunk's exact end keeps that chunk; one byte less loses it.
    end, last = ends[3]
    (tmp_path / "edge.mcap").write_bytes(data[:end])
    with pytest.warns(TruncatedRecording, match=rf"ends at byte {end} of {end}\b"):
        assert len(list(read_messages(tmp_path / "edge.mcap"))) == last - T0 + 1
    (tmp_path / "edge1.mcap").write_bytes(data[: end - 1])
    with pytest.warns(TruncatedRecording, match=rf"ends at byte \d+ of {end - 1}\b"):
        assert len(list(read_messages(tmp_path / "edge1.mcap"))) == ends[2][1] - T0 + 1
    for cut in (0, 3, 8, 20):
        (tmp_path / "tiny.mcap").write_bytes(data[:cut])
        with pytest.warns(TruncatedRecording, match="read 0 messages"):
            assert list(read_messages(tmp_path / "tiny.mcap")) == []
    # Damage in the middle (a flipped byte in the sixth chunk) reads the chunks before it and says so.
    with open(path, "rb") as f:
        fifth = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)[5]
    damaged = bytearray(data)
    damaged[fifth.chunk_start_offset + fifth.chunk_length // 2] ^= 0xFF
    (tmp_path / "damaged.mcap").write_bytes(bytes(damaged))
    with pytest.warns(
        TruncatedRecording, match=rf"damaged.mcap is damaged .* at byte {fifth.chunk_start_offset} "
    ):
        assert len(list(read_messages(tmp_path / "damaged.mcap"))) == ends[4][1] - T0 + 1


CRASHER = r"""
import os, sys
from ela.platform.recorder import McapRecorder, RecorderConfig
rec = McapRecorder(sys.argv[1], RecorderConfig(chunk_size=1024))
for i in range(500):
    rec.write_json("s", {"i": i, "pad": "y" * 40})
os._exit(3)  # a crash: no close, no summary, the chunk in progress is lost
"""


def test_a_crashed_writer_loses_at_most_the_last_chunk(tmp_path):
    path = tmp_path / "crash.mcap"
    assert subprocess.run([sys.executable, "-c", CRASHER, str(path)]).returncode == 3
    with pytest.warns(TruncatedRecording, match="crash.mcap ends"):
        got = [m.data["i"] for m in read_messages(path)]
    per_chunk = 1024 // 60 + 2  # messages of ~60 bytes each that fit one chunk, with slack
    assert got == list(range(len(got))) and 500 - per_chunk <= len(got) < 500


# Two slow streams that never fill a chunk (256 KiB by default), then a crash. Episode ends alone
# (timer off): the first episode and its end survive, the 5 steps of the next are lost. With a 0.3 s
# timer: everything written 1.5 s before the crash survives.
SLOW_CRASHER = r"""
import os, sys, time
from ela.platform.recorder import McapRecorder, RecorderConfig
by_episode = McapRecorder(sys.argv[1], RecorderConfig(flush_every_s=0))
by_timer = McapRecorder(sys.argv[2], RecorderConfig(flush_every_s=0.3))
for i in range(10):
    by_episode.write_json("ela/r/sim/w0/joint_state", {"step": i})
by_episode.write_json("ela/r/sim/w0/episode", {"event": "end", "steps": 10, "success": True})
for i in range(5):
    by_episode.write_json("ela/r/sim/w0/joint_state", {"step": i})
    by_timer.write_json("ela/r/sim/w0/joint_state", {"step": i})
time.sleep(1.5)
os._exit(3)
"""


def test_slow_streams_survive_a_crash_up_to_the_last_episode_end_or_timer_flush(tmp_path):
    by_episode, by_timer = tmp_path / "episode.mcap", tmp_path / "timer.mcap"
    assert (
        subprocess.run([sys.executable, "-c", SLOW_CRASHER, str(by_episode), str(by_timer)]).returncode == 3
    )
    with pytest.warns(TruncatedRecording, match="read 11 messages from 1 complete chunks"):
        got = [(m.topic.rsplit("/", 1)[1], m.data) for m in read_messages(by_episode)]
    assert got[-1] == ("episode", {"event": "end", "steps": 10, "success": True})
    assert got[:-1] == [("joint_state", {"step": i}) for i in range(10)]
    with pytest.warns(TruncatedRecording, match="timer.mcap ends"):
        assert [m.data["step"] for m in read_messages(by_timer)] == list(range(5))


PUBLISHER = r"""
import sys, time
from ela.platform.bus import Bus, BusConfig
endpoint, n, png_path = sys.argv[1], int(sys.argv[2]), sys.argv[3]
frame = open(png_path, "rb").read()
with Bus(BusConfig(listen=[], connect=[endpoint])) as bus:
    for key in ("ela/run1/sim/w0/state", "ela/run1/sim/w0/frame", "ela/run1/sim/w0/raw"):
        assert bus.wait_for_subscribers(key, 30), key
    for i in range(n):
        bus.publish_json("ela/run1/sim/w0/state", {"step": i})
        if i % 10 == 0:
            bus.publish_bytes("ela/run1/sim/w0/frame", frame, encoding="image/png")
            time.sleep(0.005)  # the bus drops under congestion: a steady stream, not a burst
    bus.publish_bytes("ela/run1/sim/w0/raw", b"\x00\x01")
    bus.publish_json("ela/other/sim/w0/state", {"step": -1})
    time.sleep(1.0)
"""


def test_recorder_over_a_real_bus_gets_every_message_in_order(tmp_path, monkeypatch):
    monkeypatch.setenv("ELA_HOME", str(tmp_path / "home"))
    frame, pixels = png_bytes(seed=2)
    (tmp_path / "frame.png").write_bytes(frame)
    endpoint, n = free_endpoint(), 200
    path = tmp_path / "home" / "recordings" / "run1.mcap"
    with Bus(BusConfig(listen=[endpoint])) as bus:
        recorder = Recorder(bus, "ela/run1/**", path)
        with recorder:
            args = [sys.executable, "-c", PUBLISHER, endpoint, str(n), str(tmp_path / "frame.png")]
            assert subprocess.run(args, timeout=90).returncode == 0
        assert recorder.count == n + n // 10 + 1
    assert topics(path) == {
        "ela/run1/sim/w0/state": n,
        "ela/run1/sim/w0/frame": n // 10,
        "ela/run1/sim/w0/raw": 1,
    }
    messages = list(read_messages(path))
    assert [m.data["step"] for m in messages if m.topic.endswith("/state")] == list(range(n))
    stamps = [m.log_time_ns for m in messages]
    assert stamps == sorted(stamps)
    images = [m for m in messages if m.image_bytes is not None]
    assert len(images) == n // 10 and images[0].data["format"] == "png"
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(images[-1].image_bytes))), pixels)
    raw = [m.data for m in messages if m.topic.endswith("/raw")]
    assert raw == [{"encoding": "application/octet-stream", "data_base64": "AAE="}]
