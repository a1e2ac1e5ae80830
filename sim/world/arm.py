"""The arm: a UR5-kinematics 6-DoF arm with a parallel gripper (sim/world/assets/arm.xml).

MuJoCo simulates the file; Pinocchio loads the *same* file for kinematics (FK, Jacobians, IK).
`attach_arm` puts the arm into a scene's MjSpec; `Arm` turns an end-effector command into joint
targets (damped least squares IK within joint limits) and steps MuJoCo's position actuators until
the arm settles.

Frames (the paper's Fig. 5.4): world x away from the viewer, y to the left, z up. The gripper starts
pointing down (tool z = -world z), its fingers opening along world y.

Command (`EECommand`): dx, dy, dz in metres (world axes); droll, dpitch, dyaw in degrees about the
world x, y, z axes; wrist in degrees about the tool's pointing axis (the last joint); gripper
1 = open, 0 = closed, None = keep. Positive rotation = clockwise (prompt rule 4), as seen looking
along +x for roll, along +y for pitch and from above (looking along -z) for yaw; the wrist is
clockwise seen from behind the gripper (looking along its pointing direction, i.e. from above at
home). So roll = +Rx, pitch = +Ry ("tilt up" is negative pitch: the fingers swing forward, towards
+x), yaw = -Rz. The rotation is applied to the current orientation in world axes:
R_new = R_delta @ R_now, with R_delta = Rz(-yaw) @ Ry(pitch) @ Rx(roll), then the wrist turn
R_new = R_new @ Rz(wrist) in the tool frame.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

ARM_XML = Path(__file__).parent / "assets" / "arm.xml"
ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
FINGER_JOINTS = ("finger_left", "finger_right")
FINGER_OPEN = 0.05  # m, travel of each finger when open (top of the gripper actuator's ctrlrange)
TCP_SITE = "tcp"
BASE_BODY = "base"
HOME_ROT = np.diag([1.0, -1.0, -1.0])  # tool pointing down, fingers opening along world y
MAX_STEP_M = 0.5  # m, the largest accepted translation per command
MAX_STEP_DEG = 180.0  # deg, the largest accepted rotation per command


@dataclass
class ArmConfig:
    """How commands are solved and executed; all positions relative to the arm's mount (m)."""

    home_pos: tuple[float, float, float] = (0.5, 0.0, 0.30)  # m, TCP above the table centre at home
    workspace_lo: tuple[float, float, float] = (0.22, -0.50, 0.02)  # m, lowest corner of the TCP box
    workspace_hi: tuple[float, float, float] = (0.88, 0.50, 0.60)  # m, highest corner of the TCP box
    ik_iters: int = 300  # iterations of damped least squares
    ik_damping: float = 1e-4  # DLS damping lambda^2
    ik_tol_m: float = 1e-5  # m, position tolerance that ends the IK early
    ik_tol_rad: float = 1e-4  # rad, orientation tolerance that ends the IK early
    joint_speed: float = 1.2  # rad/s, mean speed of the joint-space ramp (smoothstep) fed to the actuators
    settle_vel: float = 0.05  # rad/s (and m/s for fingers), below this the arm counts as settled
    settle_err: float = 3e-3  # rad, every arm joint this close to its target counts as arrived
    settle_max_steps: int = 1500  # physics steps allowed for settling after the ramp
    gripper_steps: int = 100  # physics steps at least given to a gripper change (the fingers' travel)


@dataclass(frozen=True)
class EECommand:
    """One end-effector command (units and signs in the module docstring)."""

    dx: float = 0.0  # m
    dy: float = 0.0  # m
    dz: float = 0.0  # m
    droll: float = 0.0  # deg
    dpitch: float = 0.0  # deg
    dyaw: float = 0.0  # deg
    wrist: float = 0.0  # deg
    gripper: float | None = None  # 1 open, 0 closed, None keep

    @classmethod
    def from_sequence(cls, values: Sequence[float | None]) -> EECommand:
        """7 values (dx, dy, dz, droll, dpitch, dyaw, gripper) — the vocabulary layout — or 8 values
        (dx, dy, dz, droll, dpitch, dyaw, wrist, gripper). The gripper may be None (keep)."""
        vals = list(values)
        if len(vals) == 7:
            vals = vals[:6] + [0.0] + vals[6:]
        if len(vals) != 8:
            raise ValueError(f"EE command: expected 7 or 8 values, got {len(vals)}: {vals!r}")
        return cls(*vals).validated()

    def validated(self) -> EECommand:
        """Return self, or raise ValueError naming the first bad element (NaN, inf, absurd size)."""
        names = ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "wrist")
        for name in names:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ValueError(f"EE command {name}={v!r}: expected a number")
            if not math.isfinite(v):
                raise ValueError(f"EE command {name}={v!r}: expected a finite number")
            limit, unit = (MAX_STEP_M, "m") if name in ("dx", "dy", "dz") else (MAX_STEP_DEG, "deg")
            if abs(v) > limit:
                raise ValueError(f"EE command {name}={v!r}: expected |{name}| <= {limit} {unit}")
        g = self.gripper
        if g is not None and (not isinstance(g, (int, float, np.floating, np.integer)) or not 0 <= g <= 1):
            raise ValueError(f"EE command gripper={g!r}: expected 1 (open), 0 (closed) or None (keep)")
        return self


@dataclass
class MoveResult:
    """What a command achieved, in world coordinates."""

    pos: np.ndarray  # m, reached TCP position
    rot: np.ndarray  # 3x3, reached TCP orientation
    target_pos: np.ndarray  # m, the (possibly clamped) target position
    pos_error: float  # m, |reached - target| after settling
    rot_error_deg: float  # deg, angle between reached and target orientation after settling
    ik_pos_error: float  # m, the IK solution's own error
    ik_rot_error_deg: float  # deg
    clamped: bool = False  # True when the target was changed or not fully reachable
    reasons: list[str] = field(default_factory=list)  # why it was clamped
    steps: int = 0  # physics steps taken


def load_arm_spec() -> mujoco.MjSpec:
    """The arm's MjSpec from sim/world/assets/arm.xml; a load failure names the file and MuJoCo's message."""
    try:
        return mujoco.MjSpec.from_file(str(ARM_XML))
    except Exception as e:  # mujoco raises ValueError with its parser message
        raise ValueError(f"{ARM_XML}: MuJoCo could not load the arm MJCF: {e}") from e


def load_arm_model() -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The arm alone (mounted at the origin), compiled, for tests and kinematics checks."""
    spec = load_arm_spec()
    try:
        model = spec.compile()
    except Exception as e:
        raise ValueError(f"{ARM_XML}: MuJoCo could not compile the arm MJCF: {e}") from e
    return model, mujoco.MjData(model)


def attach_arm(spec: mujoco.MjSpec, pos: Sequence[float] = (0.0, 0.0, 0.0), prefix: str = "arm/") -> None:
    """Attach the arm into `spec`'s worldbody with its mount at `pos` (m, world; pass the table top
    height as z). Every name of the arm gets `prefix` (joints "arm/shoulder_pan", site "arm/tcp",
    actuators "arm/gripper", ...)."""
    arm = load_arm_spec()
    frame = spec.worldbody.add_frame(pos=[float(p) for p in pos])
    frame.attach_body(arm.body(BASE_BODY), prefix, "")


@functools.cache
def _pin_model() -> pin.Model:
    try:
        return pin.buildModelFromMJCF(str(ARM_XML))
    except Exception as e:
        raise ValueError(f"{ARM_XML}: Pinocchio could not load the arm MJCF: {e}") from e


def pinocchio_q(model: mujoco.MjModel, qpos: np.ndarray, prefix: str = "arm/") -> np.ndarray:
    """Pinocchio's configuration vector of the arm (6 arm joints and the 2 finger slides, matched by
    joint name) from a MuJoCo qpos of `model` (standalone or attached with `prefix`); rad and m."""
    pm = _pin_model()
    q = pin.neutral(pm)
    for name in ARM_JOINTS + FINGER_JOINTS:
        q[pm.joints[pm.getJointId(name)].idx_q] = qpos[model.joint(prefix + name).qposadr[0]]
    return q


def rpy_delta_matrix(droll: float, dpitch: float, dyaw: float) -> np.ndarray:
    """World-frame rotation of a (roll, pitch, yaw) delta in degrees, clockwise positive."""
    r, p, y = np.radians([droll, dpitch, -dyaw])
    return (
        pin.rpy.rpyToMatrix(0.0, 0.0, y) @ pin.rpy.rpyToMatrix(0.0, p, 0.0) @ pin.rpy.rpyToMatrix(r, 0.0, 0.0)
    )


def rot_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (deg) of the rotation between two 3x3 orientations."""
    return float(np.degrees(np.linalg.norm(pin.log3(a.T @ b))))


def solve_ik(
    target_pos: np.ndarray, target_rot: np.ndarray, q0: np.ndarray, cfg: ArmConfig | None = None
) -> tuple[np.ndarray, float, float]:
    """Damped least squares IK on the 6 arm joints, in the arm's mount frame (Pinocchio model).

    target_pos: [3] m; target_rot: 3x3; q0: [6] rad start. Returns (q [6] rad within joint limits,
    position error m, orientation error rad) of the best iterate."""
    cfg = cfg or ArmConfig()
    model = _pin_model()
    data = model.createData()
    fid = model.getFrameId(TCP_SITE)
    lo, hi = model.lowerPositionLimit[:6], model.upperPositionLimit[:6]
    q = pin.neutral(model)
    q[:6] = np.clip(q0, lo, hi)
    target = pin.SE3(np.asarray(target_rot, float), np.asarray(target_pos, float))
    best = (q[:6].copy(), math.inf, math.inf)
    for _ in range(cfg.ik_iters):
        pin.forwardKinematics(model, data, q)
        pose = pin.updateFramePlacement(model, data, fid)
        err_p = target.translation - pose.translation
        err_r = pin.log3(target.rotation @ pose.rotation.T)  # world-frame rotation error
        ep, er = float(np.linalg.norm(err_p)), float(np.linalg.norm(err_r))
        if ep + 0.1 * er < best[1] + 0.1 * best[2]:
            best = (q[:6].copy(), ep, er)
        if ep < cfg.ik_tol_m and er < cfg.ik_tol_rad:
            break
        jac = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:, :6]
        err = np.concatenate([err_p, err_r])
        dq = jac.T @ np.linalg.solve(jac @ jac.T + cfg.ik_damping * np.eye(6), err)
        q[:6] = np.clip(q[:6] + np.clip(dq, -0.5, 0.5), lo, hi)
    return best


def fk(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio FK of the TCP in the mount frame: q [6] rad -> (pos [3] m, rot 3x3)."""
    model = _pin_model()
    data = model.createData()
    qq = pin.neutral(model)
    qq[:6] = q
    pin.forwardKinematics(model, data, qq)
    pose = pin.updateFramePlacement(model, data, model.getFrameId(TCP_SITE))
    return pose.translation.copy(), pose.rotation.copy()


@functools.cache
def home_q() -> tuple[float, ...]:
    """Joint angles (rad) of the home pose: TCP at ArmConfig.home_pos, pointing down."""
    seed = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])  # the elbow-up, wrist-down branch
    q, ep, er = solve_ik(np.array(ArmConfig().home_pos), HOME_ROT, seed)
    assert ep < 1e-4 and er < 1e-3, f"home pose IK failed: {ep} m, {er} rad"
    return tuple(float(v) for v in q)


class Arm:
    """The arm inside a compiled MuJoCo model (standalone or attached with `prefix`)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        prefix: str = "arm/",
        config: ArmConfig | None = None,
    ):
        self.model, self.data, self.prefix = model, data, prefix
        self.cfg = config or ArmConfig()
        try:
            self._qadr = np.array([model.joint(prefix + j).qposadr[0] for j in ARM_JOINTS])
            self._vadr = np.array([model.joint(prefix + j).dofadr[0] for j in ARM_JOINTS])
            self._fqadr = np.array([model.joint(prefix + j).qposadr[0] for j in FINGER_JOINTS])
            self._fvadr = np.array([model.joint(prefix + j).dofadr[0] for j in FINGER_JOINTS])
            self._act = np.array([model.actuator(prefix + j).id for j in ARM_JOINTS])
            self._grip_act = model.actuator(prefix + "gripper").id
            self._site = model.site(prefix + TCP_SITE).id
            self._base = model.body(prefix + BASE_BODY).id
        except KeyError as e:
            raise ValueError(
                f"model has no arm element {e} with prefix {prefix!r}: was attach_arm used?"
            ) from e
        self._ref: tuple[np.ndarray, np.ndarray] | None = None  # last target (mount frame)

    # --- state -------------------------------------------------------------------------------
    def mount_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World pose of the arm.xml world frame (the mount): (pos [3] m, rot 3x3)."""
        return self.data.xpos[self._base].copy(), self.data.xmat[self._base].reshape(3, 3).copy()

    def home(self) -> None:
        """Put the arm at home (pointing down above the table centre), gripper open, at rest."""
        self.set_joints(np.array(home_q()), 1.0)

    def set_joints(self, q: np.ndarray, gripper: float) -> None:
        """Put the arm kinematically at joints ``q`` [6] rad, gripper ``gripper`` (1 open, 0 closed),
        at rest with the actuators' targets there too; runs mj_forward, steps no physics."""
        self.data.qpos[self._qadr] = q
        self.data.qpos[self._fqadr] = gripper * FINGER_OPEN
        self.data.qvel[self._vadr] = 0.0
        self.data.qvel[self._fvadr] = 0.0
        self.data.ctrl[self._act] = q
        self.data.ctrl[self._grip_act] = gripper * FINGER_OPEN
        mujoco.mj_forward(self.model, self.data)
        self._ref = None

    def joint_state(self) -> dict[str, np.ndarray]:
        """q [6] rad, qd [6] rad/s of the arm joints and the finger travel [2] m."""
        return {
            "q": self.data.qpos[self._qadr].copy(),
            "qd": self.data.qvel[self._vadr].copy(),
            "fingers": self.data.qpos[self._fqadr].copy(),
        }

    @property
    def gripper_target(self) -> float:
        """The commanded gripper state (1 open, 0 closed), read from the actuator's control; below 0
        (down to -0.6) while Arm.close squeezes past closed, so that a later command that keeps the
        gripper (``EECommand(gripper=None)``, the grasp's lift) keeps the squeeze."""
        return float(self.data.ctrl[self._grip_act] / FINGER_OPEN)

    def get_reference(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last commanded TCP pose in the mount frame (or None): part of the state to replay."""
        return None if self._ref is None else (self._ref[0].copy(), self._ref[1].copy())

    def set_reference(self, ref: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Restore what `get_reference` returned."""
        self._ref = None if ref is None else (np.array(ref[0], float), np.array(ref[1], float))

    def gripper_opening(self) -> float:
        """Gripper state in [0, 1]: 1 fully open, 0 closed (measured finger travel)."""
        return float(np.clip(self.data.qpos[self._fqadr].mean() / FINGER_OPEN, 0.0, 1.0))

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World pose of the TCP: (pos [3] m, rot 3x3; columns = tool x, y, z (pointing) axes)."""
        return self.data.site_xpos[self._site].copy(), self.data.site_xmat[self._site].reshape(3, 3).copy()

    def rpy_from_home(self) -> np.ndarray:
        """Current orientation as (roll, pitch, yaw) degrees relative to home, in this module's
        clockwise-positive convention (R = Rz(-yaw) Ry(pitch) Rx(roll) @ HOME_ROT)."""
        _, mrot = self.mount_pose()
        rel = self.ee_pose()[1] @ (mrot @ HOME_ROT).T
        r, p, y = pin.rpy.matrixToRpy(rel)
        return np.degrees([r, p, -y])

    # --- commands ----------------------------------------------------------------------------
    def apply(self, command: EECommand | Sequence[float | None]) -> MoveResult:
        """Execute one command: IK for the new TCP pose, ramp the position actuators there and
        step until settled. Raises ValueError on a bad command before anything reaches MuJoCo."""
        cmd = command.validated() if isinstance(command, EECommand) else EECommand.from_sequence(command)
        mpos, mrot = self.mount_pose()
        now_pos, now_rot = self._reference(mpos, mrot)
        local_pos = now_pos + mrot.T @ np.array([cmd.dx, cmd.dy, cmd.dz])
        delta = mrot.T @ rpy_delta_matrix(cmd.droll, cmd.dpitch, cmd.dyaw) @ mrot
        wrist = pin.rpy.rpyToMatrix(0.0, 0.0, math.radians(cmd.wrist))
        local_rot = delta @ now_rot @ wrist
        reasons = []
        lo, hi = np.array(self.cfg.workspace_lo), np.array(self.cfg.workspace_hi)
        clipped = np.clip(local_pos, lo, hi)
        if not np.allclose(clipped, local_pos):
            reasons.append(f"target {np.round(local_pos, 4).tolist()} m outside workspace box {lo}..{hi}")
        q, ik_ep, ik_er = solve_ik(clipped, local_rot, self.data.qpos[self._qadr], self.cfg)
        if ik_ep > 1e-3 or math.degrees(ik_er) > 0.5:
            reasons.append(
                f"IK reached only {ik_ep * 1000:.1f} mm / {math.degrees(ik_er):.1f} deg from target"
            )
        self._ref = (clipped, local_rot)
        steps = self._execute(q, self.gripper_target if cmd.gripper is None else float(cmd.gripper))
        reached_pos, reached_rot = self.ee_pose()
        target_pos = mpos + mrot @ clipped
        target_rot = mrot @ local_rot
        return MoveResult(
            pos=reached_pos,
            rot=reached_rot,
            target_pos=target_pos,
            pos_error=float(np.linalg.norm(reached_pos - target_pos)),
            rot_error_deg=rot_angle_deg(reached_rot, target_rot),
            ik_pos_error=ik_ep,
            ik_rot_error_deg=math.degrees(ik_er),
            clamped=bool(reasons),
            reasons=reasons,
            steps=steps,
        )

    def close(self, squeeze: float = 0.0, speed: float = 0.1) -> int:
        """Close the gripper gently and firmly: ramp the fingers' target at ``speed`` m/s of finger travel
        to ``squeeze`` m past closed (clipped to the actuator's ctrlrange), the arm's joint targets held,
        then step until settled. Returns the physics steps taken.

        ``EECommand(gripper=0)`` steps the target from open to closed: the fingers swing in at about
        1.5 m/s and a pad sinks, within a few 2 ms steps, deeper into a thin object (a phone's 6-10 mm
        edge) than the object is high; the contact then presses the object down instead of squeezing it.
        The actuator's force is kp (travel - target): aimed at closed (0), a 1 cm pen is squeezed with
        about 1 N and a bottle's 2.8 cm neck with 3.6 N (the bottle weighs 3.9 N); ``squeeze`` adds
        kp * squeeze (9 N at 0.03 m) whatever the width. With nothing between them the fingers stop at
        their joint limit (closed)."""
        if not speed > 0 or not squeeze >= 0:
            raise ValueError(f"close: expected speed > 0 m/s and squeeze >= 0 m, got {speed!r}, {squeeze!r}")
        m, d = self.model, self.data
        end = max(-float(squeeze), float(m.actuator_ctrlrange[self._grip_act, 0]))
        start = float(d.ctrl[self._grip_act])
        n = max(1, int(math.ceil(abs(start - end) / speed / m.opt.timestep)))
        for i in range(1, n + 1):
            d.ctrl[self._grip_act] = start + (end - start) * i / n
            mujoco.mj_step(m, d)
        return n + self._execute(d.ctrl[self._act].copy(), end / FINGER_OPEN)

    def _reference(self, mpos: np.ndarray, mrot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pose a command is relative to (mount frame): the last target while the arm sits
        within 1 cm / 3 deg of it (so small settling errors do not accumulate), else the measured pose."""
        pos, rot = self.ee_pose()
        pos, rot = mrot.T @ (pos - mpos), mrot.T @ rot
        if self._ref is not None:
            ref_pos, ref_rot = self._ref
            if np.linalg.norm(ref_pos - pos) < 0.01 and rot_angle_deg(ref_rot, rot) < 3.0:
                return ref_pos, ref_rot
        return pos, rot

    def _execute(self, q_target: np.ndarray, gripper: float) -> int:
        """Ramp the joint targets to q_target (smoothstep, mean speed cfg.joint_speed), set the gripper
        (1 open, 0 closed), then step until settled."""
        m, d, cfg = self.model, self.data, self.cfg
        dt = m.opt.timestep
        q_start = d.ctrl[self._act].copy()
        ramp = max(1, int(np.max(np.abs(q_target - q_start)) / cfg.joint_speed / dt))
        grip_change = abs(d.ctrl[self._grip_act] - gripper * FINGER_OPEN) > 1e-9
        d.ctrl[self._grip_act] = gripper * FINGER_OPEN
        min_steps = cfg.gripper_steps if grip_change else 0
        steps = 0
        lead = m.dof_damping[self._vadr] / m.actuator_gainprm[self._act, 0]  # s, damping lag per joint
        dq = q_target - q_start
        for i in range(1, ramp + 1):
            t = i / ramp
            vel = dq * 6.0 * t * (1.0 - t) / (ramp * dt)  # rad/s of the smoothstep reference
            # feed forward: the joint damper makes the arm trail the reference by damping/kp * velocity
            d.ctrl[self._act] = q_start + dq * (t * t * (3.0 - 2.0 * t)) + lead * vel
            mujoco.mj_step(m, d)
        steps += ramp
        d.ctrl[self._act] = q_target
        for _ in range(cfg.settle_max_steps):
            mujoco.mj_step(m, d)
            steps += 1
            if steps < min_steps:
                continue
            arm_still = np.max(np.abs(d.qvel[self._vadr])) < cfg.settle_vel
            fingers_still = np.max(np.abs(d.qvel[self._fvadr])) < cfg.settle_vel * 0.25
            near = np.max(np.abs(d.qpos[self._qadr] - q_target)) < cfg.settle_err
            if arm_still and fingers_still and near:
                break
        return steps
