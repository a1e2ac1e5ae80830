"""What a TabletopEnv publishes on the bus and writes to its sinks, and the clock it stamps them with.

Under ``ela/<run_id>/<role>/<worker>/<stream>``, on the bus (JSON) and in every sink (the env's
``recorder``, an MCAP file, and ``live``, the Foxglove SDK's WebSocket server):

- ``episode``: reset / end events (task, seed, instruction, steps, success);
- ``joint_state`` (q, qd, fingers and their joint names), ``ee_pose``, ``action`` (text and delta);
- ``frame``: the observation's PNG (``foxglove.CompressedImage`` in the sinks, in ``camera/<name>``).

Only in the sinks, the Foxglove view of the scene (sim/world/foxglove_scene.py): ``scene`` (a
``foxglove.SceneUpdate`` of the arm, the objects and the fixtures, at every reset), ``tf``
(``foxglove.FrameTransforms`` of every body and camera, every step), ``joints`` (``foxglove.JointStates``),
``calibration_<camera>`` (``foxglove.CameraCalibration``, with every frame), and an
``ela.episode`` metadata record per reset. Log time is sim time plus an offset carried over resets and
restored states, so it never goes back within one env: each new episode starts ``EPISODE_GAP_NS`` after
the last time stamped.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
from PIL import Image

from ela.sim.world.arm import ARM_JOINTS, FINGER_JOINTS

EPISODE_GAP_NS = 100_000_000  # ns between the last message of an episode and the first of the next


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of an [H, W, 3] uint8 image."""
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


class EnvTelemetry:
    """The telemetry of one ``TabletopEnv`` (it reads ``env.bus``, ``env.recorder`` and ``env.live`` at
    every message, so they may be swapped between episodes)."""

    def __init__(self, env: Any):
        self.env = env
        self._base_ns = 0  # added to the sim time (ns) of the current scene
        self._last_ns: int | None = None  # the latest log time handed out

    # --- the clock ------------------------------------------------------------------------------
    def now_ns(self) -> int:
        """The log time (ns) of the env's current state."""
        t = self._base_ns + int(round(self.env.scene.data.time * 1e9))
        self._last_ns = t if self._last_ns is None else max(self._last_ns, t)
        return t

    def continue_clock(self) -> None:
        """After a new scene or a restored state: carry on EPISODE_GAP_NS after the last log time."""
        if self._last_ns is not None:
            self._base_ns = self._last_ns + EPISODE_GAP_NS - int(round(self.env.scene.data.time * 1e9))

    # --- where messages go ----------------------------------------------------------------------
    def sinks(self) -> list:
        return [s for s in (self.env.recorder, self.env.live) if s is not None]

    @property
    def active(self) -> bool:
        return self.env.bus is not None or bool(self.sinks())

    def key(self, stream: str) -> str:
        from ela.platform.bus import telemetry_key

        env = self.env
        return telemetry_key(env.run_id, env.cfg.role, env.worker, stream)

    def emit(self, stream: str, message: dict) -> None:
        """``message`` on the bus and in every sink under ``stream``."""
        if self.env.bus is not None:
            self.env.bus.publish_json(self.key(stream), message)
        t = self.now_ns()
        for sink in self.sinks():
            sink.write_json(self.key(stream), message, log_time_ns=t)

    def _scene_sinks(self) -> list:
        """The sinks that take Foxglove's well-known messages (the bus and plain JSON sinks do not)."""
        return [s for s in self.sinks() if hasattr(s, "write_message")]

    def _foxglove(self, stream: str, message: Any, t: int) -> None:
        for sink in self._scene_sinks():
            sink.write_message(self.key(stream), message, log_time_ns=t)

    # --- what the env reports -------------------------------------------------------------------
    def episode_start(self, obs: dict) -> None:
        """At reset: the episode's metadata record, its reset event, the scene and the first step."""
        if not self.active:
            return
        env = self.env
        record = {"task": env.task.name, "seed": env.seed_used, "instruction": env.instruction}
        record.update(run_id=env.run_id, worker=env.worker, camera=env.cfg.camera)
        for sink in self.sinks():
            if hasattr(sink, "write_metadata"):
                sink.write_metadata("ela.episode", record)
        self.event("reset", success=False)
        if self._scene_sinks():
            from ela.sim.world.foxglove_scene import scene_update

            t, labels = self.now_ns(), {o.body: o.name for o in env.scene.objects}
            self._foxglove("scene", scene_update(env.scene.model, t, labels), t)
        self.step(obs, None, None)

    def event(self, event: str, success: bool) -> None:
        """An ``episode`` event (``reset``, ``end``) with the task, seed, instruction and steps."""
        if not self.active:
            return
        env = self.env
        self.emit(
            "episode",
            {
                "event": event,
                "task": env.task.name,
                "seed": env.seed_used,
                "instruction": env.instruction,
                "steps": env.steps,
                "success": success,
            },
        )

    def step(self, obs: dict, act: Any, delta) -> None:
        """The state after a step (or at reset, with ``act`` None): joints, TCP, action, poses, frame."""
        if not self.active:
            return
        env = self.env
        js = env.arm.joint_state()
        pos, rot = env.arm.ee_pose()
        t = env.scene.data.time
        self.emit(
            "joint_state",
            {
                "t": t,
                "step": env.steps,
                "q": js["q"].tolist(),
                "qd": js["qd"].tolist(),
                "fingers": js["fingers"].tolist(),
                "names": list(ARM_JOINTS),
                "finger_names": list(FINGER_JOINTS),
            },
        )
        self.emit(
            "ee_pose",
            {
                "t": t,
                "step": env.steps,
                "pos": pos.tolist(),
                "rot": rot.ravel().tolist(),
                "rpy_deg": env.arm.rpy_from_home().tolist(),
                "gripper": env.arm.gripper_opening(),
            },
        )
        if act is not None:
            self.emit(
                "action", {"t": t, "step": env.steps, "id": act.id, "text": act.text, "delta": list(delta)}
            )
        now = self.now_ns()
        if self._scene_sinks():
            from ela.sim.world import foxglove_scene as fs

            model, data = env.scene.model, env.scene.data
            self._foxglove("tf", fs.frame_transforms(model, data, now), now)
            self._foxglove("joints", fs.joint_states(model, data, now), now)
        every = env.cfg.frame_every
        if every and env.steps % every == 0:
            self._frame(obs, now)

    def _frame(self, obs: dict, t: int) -> None:
        """The observation's PNG, and with it every camera's calibration (so a panel opened mid-file
        finds one)."""
        from ela.sim.world import foxglove_scene as fs

        png = encode_png(obs["rgb"])
        if self.env.bus is not None:
            self.env.bus.publish_bytes(self.key("frame"), png, encoding="image/png")
        for sink in self.sinks():
            sink.write_image(
                self.key("frame"),
                png,
                format="png",
                log_time_ns=t,
                frame_id=fs.camera_frame(self.env.camera),
            )
        if self._scene_sinks():
            n = self.env.cfg.image_size
            for name, calibration in fs.camera_calibrations(self.env.scene.model, n, n, t).items():
                self._foxglove(f"calibration_{name.replace('/', '_')}", calibration, t)  # arm/wrist
