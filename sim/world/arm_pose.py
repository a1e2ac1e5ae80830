"""Arm poses for pretraining scenes: the gripper put beside a table object, and where it then is.

CLIP-RT's language actions move the gripper left, right, forward and backward in the paper's frame
(left = +y, behind = +x), so the CLIP backbone should see the gripper at many places around objects
and learn which way each object lies from it. ``sample_gripper_pose`` draws such a pose from a seed
(pure geometry: Pinocchio IK, no MuJoCo); ``gripper_facts`` says what a caption may state about the
posed gripper. Directions are on ``perception.view_axes`` (the viewer's right and forward snapped to
world axes): "front" is towards the viewer, as in ``spatial_relations``' "in front of".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ela.sim.world.arm import HOME_ROT, ArmConfig, home_q, solve_ik
from ela.sim.world.perception import project, view_axes

DIRECTIONS = ("left", "right", "front", "behind")
OFFSET_M = (0.06, 0.18)  # m, in-plane distance of the TCP from the reference object's centre
HEIGHT_M = (0.06, 0.20)  # m, height of the TCP above the reference object's top
IK_TOL_M = 0.01  # m, a draw whose IK misses its target by more is drawn again
IK_TOL_RAD = 0.05  # rad, the same for the pointing-down orientation
MAX_TRIES = 16  # draws before giving up (the caller leaves the arm at home)
_SIGNS = {"left": (-1.0, 0.0), "right": (1.0, 0.0), "front": (0.0, -1.0), "behind": (0.0, 1.0)}


@dataclass(frozen=True)
class GripperPose:
    """A drawn arm pose, in world coordinates."""

    q: tuple[float, ...]  # rad, the 6 arm joints (ARM_JOINTS order)
    tcp: tuple[float, float, float]  # m, where the IK puts the TCP
    open: bool  # fingers at FINGER_OPEN (True) or closed at 0 (False)
    reference: int  # id of the object the pose was drawn beside
    side: str  # where the TCP lies from the reference object (one of DIRECTIONS)
    ik_error: float  # m, the IK solution's position error


def direction_axis(direction: str, right: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """World unit vector [3] of ``direction`` (one of DIRECTIONS) on the view axes ``right``, ``forward``."""
    if direction not in _SIGNS:
        raise ValueError(f"direction {direction!r} unknown; known: {DIRECTIONS}")
    a, b = _SIGNS[direction]
    return a * np.asarray(right, float) + b * np.asarray(forward, float)


def direction_of(displacement: np.ndarray, right: np.ndarray, forward: np.ndarray) -> str:
    """The direction (one of DIRECTIONS) of ``displacement`` [3] m in the table plane: the view axis
    along which its component is larger in magnitude ("behind" = away from the viewer)."""
    d = np.asarray(displacement, float)
    side, depth = float(d @ right), float(d @ forward)
    if abs(side) >= abs(depth):
        return "right" if side > 0 else "left"
    return "behind" if depth > 0 else "front"


def nearest_object(point: np.ndarray, objects: Sequence[dict]) -> dict | None:
    """The object (``{"position": [x, y, z] m, ...}``) nearest to ``point`` [3] m in the table plane."""
    if not objects:
        return None
    xy = np.asarray(point, float)[:2]
    return min(objects, key=lambda o: float(np.linalg.norm(np.asarray(o["position"], float)[:2] - xy)))


def sample_gripper_pose(
    objects: Sequence[dict],
    cam_pose: np.ndarray,
    mount_pos: np.ndarray,
    mount_rot: np.ndarray,
    seed: int,
    closed_fraction: float = 0.5,
    cfg: ArmConfig | None = None,
) -> GripperPose | None:
    """Draw a pointing-down gripper pose beside one of ``objects`` (``{"id", "position" [3] m, "top"
    m}``, the objects in view) from ``seed``.

    Uniformly: a direction (DIRECTIONS on ``cam_pose``'s view axes), a reference object, an in-plane
    offset OFFSET_M from the object's centre that way, a height HEIGHT_M above its top; closed with
    probability ``closed_fraction``. A draw outside the arm's workspace or beyond IK_TOL_M is drawn
    again (same direction and state, new object, offset and height); so, once one reachable draw is
    kept, is a draw where another object is nearer the TCP than the reference (then a caption's
    "nearest" object is the one drawn). ``mount_pos`` [3] m and
    ``mount_rot`` 3x3 place the arm's mount in the world. Returns None after MAX_TRIES failed draws."""
    if not objects:
        return None
    cfg = cfg or ArmConfig()
    right, forward = view_axes(cam_pose)
    lo, hi = np.array(cfg.workspace_lo), np.array(cfg.workspace_hi)
    rng = np.random.default_rng([seed, 11])
    # the direction and the gripper state are drawn once, so that redraws cannot skew them
    is_open = bool(rng.random() >= closed_fraction)
    side = DIRECTIONS[int(rng.integers(len(DIRECTIONS)))]
    fallback = None
    for _ in range(MAX_TRIES):
        ref = objects[int(rng.integers(len(objects)))]
        offset, height = rng.uniform(*OFFSET_M), rng.uniform(*HEIGHT_M)
        tcp = np.asarray(ref["position"], float) + offset * direction_axis(side, right, forward)
        tcp[2] = float(ref["top"]) + height
        local = np.asarray(mount_rot).T @ (tcp - np.asarray(mount_pos, float))
        if np.any(local < lo) or np.any(local > hi):
            continue
        preferred = nearest_object(tcp, objects)["id"] == ref["id"]
        if not preferred and fallback is not None:
            continue  # no IK for a draw that could only replace the kept one
        q, ep, er = solve_ik(local, HOME_ROT, np.array(home_q()), cfg)
        if ep > IK_TOL_M or er > IK_TOL_RAD:
            continue
        pose = GripperPose(
            q=tuple(float(v) for v in q),
            tcp=tuple(float(v) for v in tcp),
            open=is_open,
            reference=int(ref["id"]),
            side=side,
            ik_error=float(ep),
        )
        if preferred:
            return pose
        fallback = pose
    return fallback


def gripper_facts(
    tcp: np.ndarray,
    is_open: bool,
    objects: Sequence[dict],
    cam_pose: np.ndarray,
    K: np.ndarray,
    image_size: tuple[int, int],
) -> dict:
    """What a caption may say about the gripper with its TCP at ``tcp`` [3] m (world) among the
    visible graph ``objects`` (``{"id", "position" [3] m}``), seen by a camera at ``cam_pose`` (4x4)
    with intrinsics ``K`` rendering ``image_size`` (width, height) px.

    Returns ``{"position": [x, y, z] m, "open": bool, "pixel": [u, v] px or None (out of view),
    "nearest": id of the object nearest in the table plane or None, "dir": where that object lies
    FROM the gripper, one of DIRECTIONS, or None}`` (JSON-safe)."""
    tcp = np.asarray(tcp, float)
    uv, z = project(tcp[None], K, cam_pose)
    u, v = float(uv[0, 0]), float(uv[0, 1])
    in_view = z[0] > 0 and 0.0 <= u < image_size[0] and 0.0 <= v < image_size[1]
    near = nearest_object(tcp, objects)
    right, forward = view_axes(cam_pose)
    return {
        "position": [round(float(x), 4) for x in tcp],
        "open": bool(is_open),
        "pixel": [round(u, 1), round(v, 1)] if in_view else None,
        "nearest": None if near is None else int(near["id"]),
        "dir": None if near is None else direction_of(np.asarray(near["position"]) - tcp, right, forward),
    }
