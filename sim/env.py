"""The tabletop environment of CLIP-RT (Sec. 5.3-5.4) as a Gymnasium env.

An episode: a task (sim/tasks/) draws a scene from the seed, the arm starts at home, and each step
takes a language action (a vocabulary id 0-49, Fig. 5.3) or a raw end-effector command (7 values in
the vocabulary layout dx, dy, dz m; droll, dpitch, dyaw deg; gripper 1 open / 0 closed / None keep,
or 8 values with the wrist rotation before the gripper), solves IK, steps MuJoCo until the arm
settles and observes the result. `get_state`/`reset_to` replay any state exactly.

Gymnasium: importing this module registers `ela/Tabletop-v0` (any task: `task=...`, pick_up by
default), `ela/Tabletop-continuous-v0` (the same with the command as its action space) and one id per
task, `ela/<TaskClass>-v0` (`ela/PickUp-v0`, `ela/OpenDrawer-v0`, ...). Every id takes the keyword
arguments of `TabletopEnv`: `gym.make("ela/PickUp-v0", render_mode="rgb_array", continuous=True)`;
`gym.make("ela.sim.env:ela/PickUp-v0")` imports this module first. The action space is the vocabulary's
ids (Discrete(50)), or with `continuous=True` the 8-value command as a Box (`COMMAND_LOW`/`COMMAND_HIGH`);
`step` accepts both, and 7-value commands, whichever space is declared.

With a bus (ela.platform.bus.Bus) it publishes under ela/<run_id>/<role>/<worker>/<stream>:
joint_state, ee_pose, action (text and delta), frame (PNG) and episode (reset / end events).
With a recorder (ela.platform.recorder.McapRecorder) the same messages go to an MCAP file, and with a
live sink (``env.live``, or ``EnvConfig.foxglove_port``: the Foxglove SDK's WebSocket server on
127.0.0.1) to the Foxglove app as they happen; both also get the scene for Foxglove's 3D panel (frame
transforms, the arm and objects as scene entities, camera calibrations: sim/telemetry.py).
Telemetry never fails the step: the bus drops what it cannot send.
"""

from __future__ import annotations

import string
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from ela.sim.cliprt.actions import Action, Vocabulary
from ela.sim.tasks import TASKS, make_task
from ela.sim.tasks.episode import names_graph
from ela.sim.telemetry import EnvTelemetry, encode_png  # noqa: F401 - encode_png: callers import it here
from ela.sim.world.arm import MAX_STEP_DEG, MAX_STEP_M, Arm, EECommand, MoveResult
from ela.sim.world.scene import build_scene
from ela.sim.world.scene_spec import OBSERVATION_CAMERAS

START_DRAWS = 20  # scenes a reset draws (the seed, then seeds derived from it) for one that is not solved yet
PROPRIO = (
    13  # 6 joint angles (rad), TCP position (3, m), TCP roll/pitch/yaw from home (3, deg), gripper (0..1)
)
_STATE = (
    mujoco.mjtState.mjSTATE_INTEGRATION
)  # everything mj_step reads: time, qpos, qvel, act, warmstart, ctrl...
# the continuous action space: dx, dy, dz (m), droll, dpitch, dyaw, wrist (deg), gripper (0 closed .. 1 open),
# bounded by what EECommand accepts (sim/world/arm.py)
COMMAND_LOW = np.array([-MAX_STEP_M] * 3 + [-MAX_STEP_DEG] * 4 + [0.0], np.float32)
COMMAND_HIGH = np.array([MAX_STEP_M] * 3 + [MAX_STEP_DEG] * 4 + [1.0], np.float32)
RENDER_MODES = ["rgb_array"]
GYM_ENTRY_POINT = "ela.sim.env:TabletopEnv"


@dataclass
class EnvConfig:
    """How the env observes and reports; laptop defaults."""

    task: str = "pick_up"  # a name in ela.sim.tasks.TASKS
    image_size: int = 128  # px, square RGB (and depth) observations
    depth: bool = False  # add a depth image (m) to the observation
    camera: str = (
        "front"  # camera the observation is rendered from (sim/world/scene_spec.py OBSERVATION_CAMERAS)
    )
    max_steps: int | None = None  # supervisions per episode; None = the task's max_steps
    role: str = "sim"  # telemetry role in the key ela/<run_id>/<role>/<worker>/<stream>
    frame_every: int = 1  # publish / record every n-th frame (0 = no frames)
    continuous: bool = False  # action_space: the 8-value command Box instead of the vocabulary's ids
    # serve the telemetry live to the Foxglove app on ws://127.0.0.1:<port> (0: a free port); None: off
    foxglove_port: int | None = None


class TabletopEnv(gym.Env):
    """Language-action tabletop manipulation (see the module docstring)."""

    # one frame per step, and a step is one arm motion of about 0.07-0.25 s of sim time
    metadata = {"render_modes": RENDER_MODES, "render_fps": 10}

    def __init__(
        self,
        task: str = "pick_up",
        image_size: int = 128,
        depth: bool = False,
        bus: Any = None,
        run_id: str = "local",
        worker: str = "env0",
        recorder: Any = None,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        continuous: bool = False,
        camera: str = "front",
    ):
        """task: a name in ela.sim.tasks.TASKS; image_size: px of the square observations; depth: add
        a depth image (m); bus: an ela.platform.bus.Bus (or None) for telemetry under run_id/worker;
        recorder: an ela.platform.recorder.McapRecorder (or None); config: the observation settings
        at once (it wins over task, image_size, depth and continuous); render_mode: None or
        "rgb_array" (render() returns the frame); continuous: declare the 8-value command Box as the
        action space instead of the vocabulary's ids; camera: the camera of the observations (a name
        in sim/world/scene_spec.py's CAMERAS)."""
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"TabletopEnv render_mode={render_mode!r}: expected None or one of {RENDER_MODES}"
            )
        self.render_mode = render_mode
        self.cfg = config or EnvConfig(
            task=task, image_size=image_size, depth=depth, continuous=continuous, camera=camera
        )
        if self.cfg.camera not in OBSERVATION_CAMERAS:
            raise ValueError(
                f"TabletopEnv camera={self.cfg.camera!r}: expected one of {list(OBSERVATION_CAMERAS)}"
            )
        self.camera = OBSERVATION_CAMERAS[self.cfg.camera]  # the model's name of the camera
        self.task = make_task(self.cfg.task)
        self.vocab: Vocabulary = self.task.vocab
        self.bus, self.recorder, self.run_id, self.worker = bus, recorder, run_id, worker
        self.max_steps = self.cfg.max_steps or self.task.max_steps
        n = self.cfg.image_size
        spaces = {
            "rgb": gym.spaces.Box(0, 255, (n, n, 3), np.uint8),
            "proprio": gym.spaces.Box(-np.inf, np.inf, (PROPRIO,), np.float32),
            "instruction": gym.spaces.Text(max_length=256, charset=string.printable),
        }
        if self.cfg.depth:
            spaces["depth"] = gym.spaces.Box(0.0, np.inf, (n, n), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        if self.cfg.continuous:
            self.action_space = gym.spaces.Box(COMMAND_LOW, COMMAND_HIGH, dtype=np.float32)
        else:  # step accepts raw commands here too; only the declared space differs
            self.action_space = gym.spaces.Discrete(len(self.vocab))
        self.scene = None
        self.arm: Arm | None = None
        self.seed_used: int | None = None
        self.instruction = ""
        self.steps = 0
        self.live = None  # a sink served live (ela.platform.foxglove_sink.LiveServer), or None
        if self.cfg.foxglove_port is not None:
            from ela.platform.foxglove_sink import LiveServer

            self.live = LiveServer(port=self.cfg.foxglove_port)
        self._own_live = self.live
        self.telemetry = EnvTelemetry(self)

    # --- episode -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode drawn from `seed` (random when None); returns (observation, info)."""
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(1 << 31))
        draw = episode_seed
        for attempt in range(1, START_DRAWS + 1):
            self._build(draw)
            self.task.setup(self.scene, self.arm)
            if not self.task.success(self.scene):
                break  # an episode must not start solved: redraw from a seed derived from this one
            if attempt == START_DRAWS:
                raise RuntimeError(
                    f"task {self.task.name!r}: {START_DRAWS} scenes drawn from seed {episode_seed} all start "
                    "solved; its scene_spec must leave work to do"
                )
            draw = int(np.random.SeedSequence([episode_seed, attempt]).generate_state(1)[0] >> 1)
        self.steps = 0
        self.telemetry.continue_clock()
        obs = self._observe()
        self.telemetry.episode_start(obs)
        return obs, self._info(False, None, None)

    def _build(self, seed: int) -> None:
        if self.scene is not None:
            self.scene.close()
        spec = self.task.scene_spec(np.random.default_rng(seed))
        self.scene = build_scene(spec, with_arm=True, image_size=self.cfg.image_size)
        self.arm = Arm(self.scene.model, self.scene.data, prefix="arm/")
        self.seed_used = seed
        self.instruction = self.task.instruction(names_graph(self.scene))

    def step(self, action: int | Sequence[float | None] | np.ndarray):
        """Apply a vocabulary id or a raw command; returns (obs, reward, terminated, truncated, info).

        reward is 1 on success; the episode terminates on success and truncates at max_steps.
        Raises ValueError for an unknown id or a bad command (nothing is applied then)."""
        if self.scene is None:
            raise RuntimeError("TabletopEnv.step called before reset()")
        act, delta = self._parse(action)
        result = self.arm.apply(delta)
        self.steps += 1
        success = bool(self.task.success(self.scene))
        obs = self._observe()
        truncated = not success and self.steps >= self.max_steps
        self.telemetry.step(obs, act, delta)
        if success or truncated:
            self.telemetry.event("end", success=success)
        return obs, float(success), success, truncated, self._info(success, act, delta, result)

    def _parse(self, action) -> tuple[Action, tuple]:
        """(the vocabulary action the step counts as, the delta to execute)."""
        if isinstance(action, np.ndarray) and action.ndim == 0:  # e.g. a sampled Discrete action
            action = action.item()
        if isinstance(action, (int, np.integer)) and not isinstance(action, bool):
            if int(action) not in self.vocab.by_id:
                raise ValueError(f"action id {action!r}: expected a vocabulary id 0..{len(self.vocab) - 1}")
            act = self.vocab[int(action)]
            return act, act.delta
        if isinstance(action, Action):
            return action, action.delta
        if isinstance(action, (str, bytes, dict)) or not isinstance(action, (Sequence, np.ndarray)):
            raise ValueError(f"action {action!r}: expected a vocabulary id or a 7- or 8-value command")
        values = [None if v is None else float(v) for v in np.asarray(action, dtype=object).ravel()]
        cmd = EECommand.from_sequence(values)  # validates: NaN, inf, absurd sizes raise here
        vocab_delta = (cmd.dx, cmd.dy, cmd.dz, cmd.droll, cmd.dpitch, cmd.dyaw + cmd.wrist, cmd.gripper)
        return self.vocab.nearest(vocab_delta), tuple(values)

    def teleop_action(self) -> Action:
        """The scripted language teleoperator's supervision for the current state."""
        return self.task.teleop(self.scene, self.arm)

    # --- observation -------------------------------------------------------------------------
    def proprio(self) -> np.ndarray:
        """[13] float32: joint angles (rad), TCP position (m), roll/pitch/yaw from home (deg), gripper."""
        pos, _ = self.arm.ee_pose()
        q = self.arm.joint_state()["q"]
        extra = [*pos, *self.arm.rpy_from_home(), self.arm.gripper_opening()]
        return np.concatenate([q, extra]).astype(np.float32)

    def _observe(self) -> dict:
        rgb, depth = self.scene.render(self.camera, depth=self.cfg.depth)
        obs = {"rgb": rgb, "proprio": self.proprio(), "instruction": self.instruction}
        if self.cfg.depth:
            obs["depth"] = depth.astype(np.float32)
        return obs

    def render(self) -> np.ndarray | None:
        """The current RGB frame [H, W, 3] uint8 with render_mode="rgb_array"; None without a render
        mode (Gymnasium's contract)."""
        if self.render_mode is None:
            return None
        if self.scene is None:
            raise RuntimeError("TabletopEnv.render called before reset()")
        return self.scene.render(self.camera)[0]

    def _info(self, success: bool, act: Action | None, delta, result: MoveResult | None = None) -> dict:
        info = {
            "success": success,
            "task": self.task.name,
            "seed": self.seed_used,
            "instruction": self.instruction,
            "steps": self.steps,
            "supervision": None if act is None else act.id,
            "supervision_text": None if act is None else act.text,
            "delta": None if delta is None else list(delta),
        }
        if result is not None:
            info.update(
                pos_error=result.pos_error, rot_error_deg=result.rot_error_deg, clamped=result.clamped
            )
            info["clamp_reasons"] = list(result.reasons)
        return info

    # --- replay ------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything needed to come back to this exact state (a plain, picklable dict)."""
        model, data = self.scene.model, self.scene.data
        state = np.empty(mujoco.mj_stateSize(model, _STATE))
        mujoco.mj_getState(model, data, state, _STATE)
        ref = self.arm.get_reference()
        return {
            "task": self.task.name,
            "seed": self.seed_used,
            "steps": self.steps,
            "physics": state,
            "arm_reference": None if ref is None else (ref[0].tolist(), ref[1].tolist()),
        }

    def reset_to(self, state: dict):
        """Restore a `get_state` dict (rebuilding the scene if it came from another seed); returns
        (observation, info) of that state."""
        if state.get("task") != self.task.name:
            raise ValueError(
                f"reset_to: state of task {state.get('task')!r}, this env runs {self.task.name!r}"
            )
        if self.scene is None or state["seed"] != self.seed_used:
            self._build(int(state["seed"]))
        model, data = self.scene.model, self.scene.data
        physics = np.asarray(state["physics"], dtype=float)
        if physics.shape != (mujoco.mj_stateSize(model, _STATE),):
            raise ValueError(f"reset_to: physics state has {physics.shape}, the scene expects another size")
        mujoco.mj_setState(model, data, physics, _STATE)
        mujoco.mj_forward(model, data)
        self.telemetry.continue_clock()  # the restored sim time may lie in the past
        self.arm.set_reference(state["arm_reference"])
        self.steps = int(state["steps"])
        obs = self._observe()
        return obs, self._info(bool(self.task.success(self.scene)), None, None)

    def log_time_ns(self) -> int:
        """The telemetry's log time (ns) of the current state: sim time, never going back across resets."""
        return self.telemetry.now_ns()

    def close(self) -> None:
        if self.scene is not None:
            self.scene.close()
            self.scene = None
        if self._own_live is not None:  # a server this env started; one set from outside is its owner's
            self._own_live.close()
            self.live = self._own_live = None


def teleop_episode(env: TabletopEnv, seed: int) -> tuple[list[dict], bool]:
    """Language teleoperation of one episode (Sec. 5.3.3): the scripted teleoperator supervises from
    reset(seed) until success or max_steps. Returns ([{"image", "instruction", "supervision",
    "text", "delta"} per step, the image being the observation the supervision was given on], success)."""
    obs, info = env.reset(seed=seed)
    steps, success = [], False
    for _ in range(env.max_steps):
        action = env.teleop_action()
        steps.append(
            {
                "image": obs["rgb"],
                "instruction": obs["instruction"],
                "supervision": action.id,
                "text": action.text,
                "delta": list(action.delta),
            }
        )
        obs, _, terminated, truncated, info = env.step(action.id)
        if terminated or truncated:
            success = bool(info["success"])
            break
    return steps, success


# --- Gymnasium ids ---------------------------------------------------------------------------
def gym_ids() -> dict[str, dict]:
    """The Gymnasium ids of ela's envs -> the TabletopEnv keyword arguments each one fixes:
    ``ela/Tabletop-v0``, ``ela/Tabletop-continuous-v0`` and ``ela/<TaskClass>-v0`` per task in TASKS."""
    ids: dict[str, dict] = {"ela/Tabletop-v0": {}, "ela/Tabletop-continuous-v0": {"continuous": True}}
    ids.update({f"ela/{cls.__name__}-v0": {"task": name} for name, cls in TASKS.items()})
    return ids


def register_gym_envs() -> list[str]:
    """Register ``gym_ids()`` with Gymnasium (skipping ids already there); returns the ids."""
    ids = gym_ids()
    for env_id, kwargs in ids.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=GYM_ENTRY_POINT, kwargs=kwargs)
    return list(ids)


register_gym_envs()
