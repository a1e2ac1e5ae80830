"""TabletopEnv: seeded determinism, exact replay through get_state/reset_to, vocabulary ids and raw
commands, bad actions, and telemetry on a real zenoh bus and into a real MCAP file."""

import json
import socket
import threading
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from ela.sim.env import PROPRIO, TabletopEnv


@pytest.fixture
def env():
    e = TabletopEnv(task="pick_up", image_size=64)
    yield e
    e.close()


def _rollout(env, seed, n=4):
    obs, info = env.reset(seed=seed)
    frames, proprios = [obs["rgb"]], [obs["proprio"]]
    for _ in range(n):
        obs, *_ = env.step(env.teleop_action().id)
        frames.append(obs["rgb"])
        proprios.append(obs["proprio"])
    return info, np.stack(frames), np.stack(proprios)


def test_reset_and_step_are_deterministic_by_seed(env):
    info_a, frames_a, prop_a = _rollout(env, seed=11)
    info_b, frames_b, prop_b = _rollout(env, seed=11)
    assert info_a["instruction"] == info_b["instruction"].strip() and "pick up the" in info_a["instruction"]
    np.testing.assert_array_equal(frames_a, frames_b)
    np.testing.assert_array_equal(prop_a, prop_b)
    _, frames_c, _ = _rollout(env, seed=12, n=0)
    assert not np.array_equal(frames_a[0], frames_c[0])


def test_an_episode_never_starts_solved():
    """slide_to's scene for seed 100001 puts the two objects within reach of each other: the reset
    redraws it from a seed derived from 100001, the same one every time."""
    env = TabletopEnv(task="slide_to", image_size=32)
    try:
        env._build(100001)  # the scene drawn from the seed itself
        env.task.setup(env.scene, env.arm)
        assert env.task.success(env.scene)
        env.reset(seed=100001)
        drawn = env.seed_used
        assert drawn != 100001 and not env.task.success(env.scene)
        env.reset(seed=100001)
        assert env.seed_used == drawn
        env.reset(seed=100000)
        assert env.seed_used == 100000  # a scene with work to do keeps its seed
        state = env.get_state()
        env.reset(seed=100001)
        env.reset_to(state)
        assert env.seed_used == 100000
    finally:
        env.close()


def test_observation_layout(env):
    obs, _ = env.reset(seed=1)
    assert obs["rgb"].shape == (64, 64, 3) and obs["rgb"].dtype == np.uint8
    assert obs["proprio"].shape == (PROPRIO,)
    np.testing.assert_allclose(obs["proprio"][6:9], [0.5, 0.0, 0.3], atol=1e-4)  # TCP at home
    assert obs["proprio"][12] == pytest.approx(1.0)  # gripper open
    assert env.observation_space["rgb"].contains(obs["rgb"])


def test_wrist_camera_moves_with_the_gripper_and_unknown_cameras_are_named():
    e = TabletopEnv(task="pick_up", image_size=48, camera="wrist")
    try:
        obs, _ = e.reset(seed=2)
        front = e.scene.render("front")[0]
        assert obs["rgb"].shape == (48, 48, 3) and not np.array_equal(obs["rgb"], front)
        cam = e.scene.model.camera("arm/wrist").id
        before = e.scene.data.cam_xpos[cam].copy()
        moved, *_ = e.step(e.vocab.find("z", -0.05).id)  # 5 cm down
        assert np.linalg.norm(e.scene.data.cam_xpos[cam] - before) > 0.02  # it rides on the gripper
        assert not np.array_equal(moved["rgb"], obs["rgb"])
    finally:
        e.close()
    with pytest.raises(
        ValueError, match=r"camera='hand': expected one of \['front', 'top', 'side', 'wrist'\]"
    ):
        TabletopEnv(task="pick_up", camera="hand")


def test_depth_observation():
    e = TabletopEnv(task="point_to", image_size=48, depth=True)
    obs, _ = e.reset(seed=2)
    assert obs["depth"].shape == (48, 48) and 0.3 < float(np.median(obs["depth"])) < 2.0
    e.close()


def test_get_state_reset_to_replays_exactly(env):
    env.reset(seed=5)
    env.step(env.teleop_action().id)
    state = env.get_state()
    after = [env.step(env.teleop_action().id)[0] for _ in range(3)]
    obs, info = env.reset_to(state)
    assert info["steps"] == 1
    replay = [env.step(env.teleop_action().id)[0] for _ in range(3)]
    for a, b in zip(after, replay, strict=True):
        np.testing.assert_array_equal(a["rgb"], b["rgb"])
        np.testing.assert_array_equal(a["proprio"], b["proprio"])
    other = TabletopEnv(task="pick_up", image_size=64)  # a fresh env rebuilds the scene from the state
    obs2, _ = other.reset_to(state)
    np.testing.assert_array_equal(obs2["rgb"], obs["rgb"])
    other.close()


def test_vocabulary_id_and_raw_command_agree(env):
    env.reset(seed=3)
    state = env.get_state()
    obs_id, _, _, _, info_id = env.step(5)  # "move arm forward by 5cm"
    assert info_id["supervision_text"] == "move arm forward by 5cm"
    env.reset_to(state)
    obs_raw, _, _, _, info_raw = env.step([0.05, 0.0, 0.0, 0.0, 0.0, 0.0, None])
    assert info_raw["supervision"] == 5
    np.testing.assert_allclose(obs_raw["proprio"], obs_id["proprio"], atol=1e-6)
    assert obs_id["proprio"][6] == pytest.approx(0.55, abs=5e-3)
    _, _, _, _, info = env.step(np.array([0.0, 0.0, -0.02, 0.0, 0.0, 0.0, 0.0]))  # numpy, gripper closed
    assert info["supervision_text"] == "close gripper"


@pytest.mark.parametrize(
    "action, match",
    [
        (50, "vocabulary id"),
        (-1, "vocabulary id"),
        ("left", "expected a vocabulary id"),
        ([0.1, 0, 0], "7 or 8"),
        ([np.nan, 0, 0, 0, 0, 0, None], "dx"),
        ([0, 0, 0, 0, 0, 400.0, None], "dyaw"),
    ],
)
def test_bad_actions_raise_and_change_nothing(env, action, match):
    env.reset(seed=4)
    before = env.get_state()
    with pytest.raises(ValueError, match=match):
        env.step(action)
    np.testing.assert_array_equal(env.get_state()["physics"], before["physics"])


def test_success_terminates_a_teleoperated_episode(env):
    env.reset(seed=0)
    for _ in range(env.max_steps):
        _, reward, terminated, truncated, info = env.step(env.teleop_action().id)
        if terminated or truncated:
            break
    assert terminated and info["success"] and reward == 1.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_telemetry_on_the_bus_and_in_mcap(tmp_path, monkeypatch):
    monkeypatch.setenv("ELA_HOME", str(tmp_path))
    from ela.platform.bus import Bus, BusConfig
    from ela.platform.recorder import McapRecorder

    got: dict[str, list] = {}
    lock = threading.Lock()

    def on_msg(msg):
        with lock:
            got.setdefault(msg.key.rsplit("/", 1)[-1], []).append(msg)

    bus = Bus(BusConfig(listen=[f"tcp/127.0.0.1:{_free_port()}"]))
    sub = bus.subscribe("ela/run7/**", on_msg)
    path = tmp_path / "episode.mcap"
    recorder = McapRecorder(path)
    e = TabletopEnv(task="pick_up", image_size=32, bus=bus, run_id="run7", worker="w0", recorder=recorder)
    e.reset(seed=0)
    e.step(5)
    e.step(49)
    deadline = time.time() + 10
    while time.time() < deadline and len(got.get("action", [])) < 2:
        time.sleep(0.05)
    e.close()
    recorder.close()
    sub.close()
    bus.close()
    with lock:
        assert {"joint_state", "ee_pose", "action", "frame", "episode"} <= set(got)
        actions = [m.json() for m in got["action"]]
    assert [a["text"] for a in actions] == ["move arm forward by 5cm", "open gripper"]
    assert actions[0]["delta"][:3] == [0.05, 0.0, 0.0]
    assert got["frame"][0].payload[:8] == b"\x89PNG\r\n\x1a\n" and got["frame"][0].encoding.startswith(
        "image/png"
    )
    topics: dict[str, int] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if channel.topic.endswith("/action"):
                assert json.loads(message.data)["id"] in (5, 49)
    assert topics["ela/run7/sim/w0/frame"] == 3 and topics["ela/run7/sim/w0/action"] == 2


def test_teleop_episode_gives_image_instruction_supervision_delta(env):
    from ela.sim.env import teleop_episode

    steps, success = teleop_episode(env, seed=2)
    assert success and 3 <= len(steps) <= env.max_steps
    first = steps[0]
    assert first["image"].shape == (64, 64, 3) and first["instruction"].startswith("pick up the")
    assert env.vocab[first["supervision"]].text == first["text"] and len(first["delta"]) == 7
    assert steps[-1]["text"].startswith("raise arm") or steps[-1]["text"] == "close gripper"


# what check_env only warns about: the proprio Box is unbounded, and the command Box is in metres and
# degrees (what step accepts) rather than normalized to [-1, 1]
KNOWN_WARNINGS = ("minimum value is -infinity", "maximum value is infinity", "symmetric and normalized")


@pytest.mark.parametrize(
    "env_id, action_space",
    [("ela/Tabletop-v0", "Discrete"), ("ela/Tabletop-continuous-v0", "Box"), ("ela/PointTo-v0", "Discrete")],
)
def test_gymnasium_env_checker_passes_for_each_id_family(env_id, action_space):
    """gym.make finds the id after importing ela.sim.env; check_env steps it and renders every
    declared render mode (it remakes the env from its spec with render_mode="rgb_array")."""
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, image_size=32)
    try:
        assert type(env.action_space).__name__ == action_space
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        unexpected = [str(w.message) for w in caught if not any(k in str(w.message) for k in KNOWN_WARNINGS)]
        assert unexpected == []
    finally:
        env.close()


def test_every_task_has_a_gymnasium_id():
    import gymnasium as gym

    from ela.sim.tasks import TASKS

    ids = {f"ela/{cls.__name__}-v0": name for name, cls in TASKS.items()}
    assert "ela/PickUp-v0" in ids and "ela/OpenDrawer-v0" in ids
    for env_id, task in ids.items():
        spec = gym.spec(env_id)
        assert spec.entry_point == "ela.sim.env:TabletopEnv" and spec.kwargs == {"task": task}
    assert gym.spec("ela/Tabletop-v0").kwargs == {}
    assert gym.spec("ela/Tabletop-continuous-v0").kwargs == {"continuous": True}


def test_gym_make_imports_the_module_itself():
    """``module:id`` makes an id in a fresh interpreter that never imported ela."""
    import subprocess
    import sys

    code = (
        "import gymnasium as gym; e = gym.make('ela.sim.env:ela/PickUp-v0', image_size=16); "
        "o, i = e.reset(seed=0); print(i['task'], o['rgb'].shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[0] == "pick_up (16, 16, 3)"


def test_render_mode_rgb_array_returns_the_observed_frame():
    import gymnasium as gym

    env = gym.make("ela/OpenDrawer-v0", render_mode="rgb_array", image_size=32)
    obs, _ = env.reset(seed=3)
    frame = env.render()
    assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, obs["rgb"])
    env.close()
    plain = TabletopEnv(task="pick_up", image_size=32)
    plain.reset(seed=0)
    assert plain.render() is None  # no render mode: Gymnasium's contract is no frame
    plain.close()
    with pytest.raises(ValueError, match="render_mode='human'"):
        TabletopEnv(render_mode="human")


def test_continuous_space_holds_what_step_accepts():
    """The Box is the 8-value command (m, deg, gripper 0..1): a sample steps, and a value in it moves
    the arm by its metres."""
    env = TabletopEnv(task="pick_up", image_size=32, continuous=True)
    try:
        assert env.action_space.shape == (8,) and env.action_space.dtype == np.float32
        np.testing.assert_allclose(env.action_space.high, [0.5, 0.5, 0.5, 180, 180, 180, 180, 1.0])
        env.action_space.seed(0)
        env.reset(seed=3)
        env.step(env.action_space.sample())  # clamped by IK when out of reach, never refused
        env.reset(seed=3)
        forward = np.array([0.05, 0, 0, 0, 0, 0, 0, 1.0], np.float32)  # 5 cm forward, gripper open
        obs, *_ = env.step(forward)
        assert env.action_space.contains(forward)
        assert obs["proprio"][6] == pytest.approx(0.55, abs=5e-3)  # TCP x, m
        assert obs["proprio"][12] == pytest.approx(1.0, abs=1e-3)  # gripper open
    finally:
        env.close()
