"""Foxglove through its SDK: well-known messages in MCAP, metadata, and the live WebSocket server."""

from __future__ import annotations

import json

import pytest
from foxglove import messages as fm
from foxglove_client import foxglove_client
from mcap.reader import make_reader

from ela.platform.foxglove_sink import LiveServer
from ela.platform.provenance import ela_version
from ela.platform.recorder import McapRecorder, read_messages

T0 = 1_700_000_000 * 10**9  # ns


def transforms(x: float) -> fm.FrameTransforms:
    return fm.FrameTransforms(
        transforms=[
            fm.FrameTransform(
                timestamp=fm.Timestamp(5, 7),
                parent_frame_id="world",
                child_frame_id="arm/base",
                translation=fm.Vector3(x=x, y=-0.5, z=0.25),
                rotation=fm.Quaternion(x=0.0, y=0.0, z=0.6, w=0.8),
            )
        ]
    )


def test_well_known_messages_are_protobuf_with_the_sdk_schemas_and_read_back(tmp_path):
    path = tmp_path / "run.mcap"
    cube = fm.CubePrimitive(size=fm.Vector3(x=0.1, y=0.2, z=0.3), color=fm.Color(r=1.0, g=0.5, b=0.0, a=1.0))
    scene = fm.SceneUpdate(
        entities=[fm.SceneEntity(frame_id="obj0", id="obj0", frame_locked=True, cubes=[cube])]
    )
    with McapRecorder(path) as rec:
        rec.write_metadata("ela.episode", {"task": "pick_up", "seed": 3, "missing": None})
        rec.write_message("ela/r/sim/w0/tf", transforms(1.5), log_time_ns=T0)
        rec.write_message("ela/r/sim/w0/scene", scene, log_time_ns=T0 + 1)
        rec.write_json("ela/r/sim/w0/joint_state", {"q": [0.1]}, log_time_ns=T0 + 2)
        with pytest.raises(TypeError, match="not a foxglove.messages type"):
            rec.write_message("ela/r/sim/w0/tf", {"transforms": []})
        assert rec.count == 3

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    by_topic = {ch.topic: (ch, summary.schemas[ch.schema_id]) for ch in summary.channels.values()}
    channel, schema = by_topic["ela/r/sim/w0/tf"]
    assert (schema.name, schema.encoding, channel.message_encoding) == (
        "foxglove.FrameTransforms",
        "protobuf",
        "protobuf",
    )
    assert schema.data == fm.FrameTransforms.get_schema().data  # the SDK's own descriptors
    assert by_topic["ela/r/sim/w0/scene"][1].name == "foxglove.SceneUpdate"
    assert by_topic["ela/r/sim/w0/joint_state"][1].name == "ela.joint_state"  # no run id in the name
    assert metadata["ela"]["ela_version"] == ela_version()
    assert metadata["ela.episode"] == {"task": "pick_up", "seed": "3"}

    tf, update, _ = read_messages(path)
    assert (tf.schema_name, tf.log_time_ns) == ("foxglove.FrameTransforms", T0)
    assert tf.data["transforms"] == [
        {
            "timestamp": {"sec": 5, "nsec": 7},
            "parent_frame_id": "world",
            "child_frame_id": "arm/base",
            "translation": {"x": 1.5, "y": -0.5, "z": 0.25},
            "rotation": {"x": 0.0, "y": 0.0, "z": 0.6, "w": 0.8},
        }
    ]
    entity = update.data["entities"][0]
    assert (entity["id"], entity["frame_locked"]) == ("obj0", True)
    assert entity["cubes"][0]["size"] == {"x": 0.1, "y": 0.2, "z": 0.3}
    assert entity["cubes"][0]["color"] == {"r": 1.0, "g": 0.5, "b": 0.0, "a": 1.0}


def test_live_server_serves_latched_and_new_messages_to_a_websocket_client():
    pytest.importorskip("websockets")
    with LiveServer(port=0) as live:
        assert live.host == "127.0.0.1" and live.port > 0
        # written before anyone listens: a client that subscribes later still gets the last of each
        live.write_image("ela/r/sim/w0/frame", b"\x89PNG fake", format="png", log_time_ns=T0, frame_id="cam")
        live.write_message("ela/r/sim/w0/tf", transforms(1.0), log_time_ns=T0)
        live.write_metadata("ela.episode", {"task": "pick_up"})  # a live view keeps no records
        with foxglove_client(live.port) as client:
            client.receive_until(lambda: {"ela/r/sim/w0/frame", "ela/r/sim/w0/tf"} <= client.topics())
            schemas = client.schema_names()
            assert schemas["ela/r/sim/w0/tf"] == "foxglove.FrameTransforms"
            assert schemas["ela/r/sim/w0/frame"] == "foxglove.CompressedImage"
            frame = next(json.loads(p) for t, _, p in client.messages if t.endswith("/frame"))
            assert (frame["format"], frame["frame_id"]) == ("png", "cam")
            live.write_message("ela/r/sim/w0/tf", transforms(2.0), log_time_ns=T0 + 100)
            client.receive_until(lambda: any(lt == T0 + 100 for _, lt, _ in client.messages))
            tf = [(lt, p) for t, lt, p in client.messages if t.endswith("/tf")]
            assert tf[0] == (T0, transforms(1.0).encode()) and tf[-1] == (T0 + 100, transforms(2.0).encode())
    with pytest.raises(ValueError, match="closed"):
        live.write_message("ela/r/sim/w0/tf", transforms(3.0))
