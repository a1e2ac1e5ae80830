"""The env's Foxglove view: what an episode's MCAP holds for the 3D and Image panels, and the live server."""

from __future__ import annotations

import numpy as np
import pytest
from foxglove_client import foxglove_client
from mcap.reader import make_reader

from ela.platform.recorder import McapRecorder, read_messages
from ela.sim.env import EnvConfig, TabletopEnv
from ela.sim.telemetry import EPISODE_GAP_NS
from ela.sim.world import foxglove_scene as fs
from ela.sim.world.objects import color_rgba
from ela.sim.world.scene import build_scene
from ela.sim.world.scene_spec import ObjectSpec, SceneSpec

ARM_LINKS = ("arm/base", "arm/shoulder_link", "arm/upper_arm_link", "arm/forearm_link", "arm/wrist_3_link")


def poses(env: TabletopEnv) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Body frame -> (xpos m, xquat w x y z) from MuJoCo now."""
    model, data = env.scene.model, env.scene.data
    return {fs.frame_id(model, b): (data.xpos[b].copy(), data.xquat[b].copy()) for b in range(1, model.nbody)}


def test_an_episode_mcap_has_the_arm_objects_poses_calibrations_and_metadata(tmp_path):
    path = tmp_path / "episode.mcap"
    with McapRecorder(path) as recorder:
        env = TabletopEnv(task="pick_up", image_size=32, run_id="run7", worker="w0", recorder=recorder)
        env.reset(seed=0)
        colors = [o.color for o in env.scene.objects]
        K = env.scene.intrinsics("front")
        env.step(5)
        after_step = poses(env)
        q = env.arm.joint_state()["q"]
        state = env.get_state()
        env.step(49)
        env.reset_to(state)  # back in sim time: the log time still goes on
        env.step(2)
        env.reset(seed=1)
        env.step(5)
        env.close()

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = [(m.name, m.metadata) for m in reader.iter_metadata()]
    schemas = {ch.topic.rsplit("/", 1)[1]: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
    assert {k: (s.name, s.encoding) for k, s in schemas.items() if k in ("tf", "scene", "joints")} == {
        "tf": ("foxglove.FrameTransforms", "protobuf"),
        "scene": ("foxglove.SceneUpdate", "protobuf"),
        "joints": ("foxglove.JointStates", "protobuf"),
    }
    for camera in ("front", "top", "side", "arm_wrist"):  # the wrist camera rides on the gripper
        assert schemas[f"calibration_{camera}"].name == "foxglove.CameraCalibration"
    assert (schemas["frame"].name, schemas["frame"].encoding) == ("foxglove.CompressedImage", "jsonschema")
    assert schemas["joint_state"].name == "ela.joint_state" and schemas["episode"].name == "ela.episode"
    assert not any("run7" in s.name for s in summary.schemas.values())  # stable across runs
    assert metadata[0][0] == "ela" and "ela_version" in metadata[0][1]
    episodes = [m for name, m in metadata if name == "ela.episode"]
    assert [(m["task"], m["seed"]) for m in episodes] == [("pick_up", "0"), ("pick_up", "1")]
    assert episodes[0]["instruction"].startswith("pick up the") and episodes[0]["run_id"] == "run7"

    messages = list(read_messages(path))
    stamps = [m.log_time_ns for m in messages]
    assert stamps == sorted(stamps)  # never back: not at the restored state, not at the second reset
    by = {}
    for m in messages:
        by.setdefault(m.topic.rsplit("/", 1)[1], []).append(m)
    states = [m.log_time_ns for m in by["tf"]]  # reset, 2 steps, 1 after the restore, reset, 1 step
    assert len(states) == 6 and all(a < b for a, b in zip(states, states[1:], strict=False))
    resets = [m.log_time_ns for m in by["episode"] if m.data["event"] == "reset"]
    assert resets == [states[0], states[4]] and states[4] == states[3] + EPISODE_GAP_NS
    # the transforms of step 1 are MuJoCo's body poses then
    tf = {t["child_frame_id"]: t for t in by["tf"][1].data["transforms"]}
    for link in ARM_LINKS:
        pos, quat = after_step[link]
        got = tf[link]
        assert got["parent_frame_id"] == "world"
        np.testing.assert_allclose([got["translation"][k] for k in "xyz"], pos, atol=1e-12)
        np.testing.assert_allclose([got["rotation"][k] for k in "wxyz"], quat, atol=1e-12)
    assert {"camera/front", "obj0"} <= set(tf)
    joints = {j["name"]: j["position"] for j in by["joints"][1].data["joints"]}
    np.testing.assert_allclose([joints[f"arm/{n}"] for n in by["joint_state"][1].data["names"]], q)
    # the scene: one entity per arm link and object, in its colours, frame-locked to its body
    entities = {e["id"]: e for e in by["scene"][0].data["entities"]}
    assert set(ARM_LINKS) <= set(entities) and entities["arm/wrist_3_link"]["frame_locked"]
    for i, color in enumerate(colors):
        entity = entities[f"obj{i}"]
        prims = [p for kind in ("cubes", "spheres", "cylinders", "triangles") for p in entity[kind]]
        assert any(np.allclose([p["color"][c] for c in "rgba"], color_rgba(color), atol=1e-6) for p in prims)
    calibration = by["calibration_front"][0].data
    assert (calibration["frame_id"], calibration["width"], calibration["height"]) == ("camera/front", 32, 32)
    np.testing.assert_allclose(calibration["K"], K.ravel())
    assert by["frame"][0].data["frame_id"] == "camera/front"


def test_mesh_parts_become_triangle_lists_in_their_colour(tmp_path):
    scene = build_scene(SceneSpec([ObjectSpec("mug", color="red", pos=(0.55, 0.0), yaw=0.0)]), with_arm=False)
    model, body = scene.model, scene.objects[0].body
    with McapRecorder(tmp_path / "scene.mcap") as recorder:
        recorder.write_message("scene", fs.scene_update(model, 7, labels={body: "red mug"}), log_time_ns=7)
    scene.close()
    (update,) = read_messages(tmp_path / "scene.mcap")
    assert update.data["deletions"][0]["type"] == 1  # everything before goes: a new scene
    mug = next(e for e in update.data["entities"] if e["id"] == "obj0")
    assert {"key": "label", "value": "red mug"} in mug["metadata"]
    (shell,) = mug["triangles"]
    mesh = int(model.geom_dataid[[g for g in range(model.ngeom) if model.geom_type[g] == 7][0]])
    assert len(shell["points"]) == model.mesh_vertnum[mesh]
    assert len(shell["indices"]) == 3 * model.mesh_facenum[mesh] and max(shell["indices"]) < len(
        shell["points"]
    )
    np.testing.assert_allclose([shell["color"][c] for c in "rgba"], color_rgba("red"), atol=1e-6)
    assert len(mug["spheres"]) == 2 * len(mug["cylinders"]) == 6  # the handle: three capsules


def test_the_env_serves_its_telemetry_live_to_a_foxglove_client():
    pytest.importorskip("websockets")
    env = TabletopEnv(config=EnvConfig(task="pick_up", image_size=32, foxglove_port=0), worker="live")
    try:
        env.reset(seed=0)  # before the client connects: the server latches the last of each topic
        with foxglove_client(env.live.port) as client:
            wanted = {f"ela/local/sim/live/{s}" for s in ("tf", "frame", "scene", "calibration_front")}
            client.receive_until(lambda: wanted <= client.topics())
            assert wanted <= client.topics()
            assert client.schema_names()["ela/local/sim/live/scene"] == "foxglove.SceneUpdate"
            before = len(client.messages)
            env.step(5)
            client.receive_until(lambda: any(t.endswith("/tf") for t, _, _ in client.messages[before:]))
            frames = [lt for t, lt, _ in client.messages if t.endswith("/frame")]
            assert any(t.endswith("/tf") for t, _, _ in client.messages[before:]) and frames
    finally:
        env.close()
    assert env.live is None
