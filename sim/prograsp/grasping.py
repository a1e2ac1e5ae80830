"""PROGrasp's object grasping (§4.3.4): from the chosen box and the depth image to a lifted object.

The target point comes from sim/prograsp/grasp_target.py (points in the box, RANSAC away the table plane,
average the
rest). The off-plane points also give the object's top height and its long axis seen from above,
which set how deep the fingers go and how the wrist turns. The motion is a top grasp:

    pre-grasp above the object (gripper open, pointing down, fingers across the object's short side)
    -> descend -> close (slowly, squeezing past closed: Arm.close) -> lift -> hold still -> judge.

Success: an object is lifted (its lowest point ``min_lift`` m above the table) and held (both finger
pads touch it after the hold); with ``target_id`` given, that object must be the target. A wrong box
lifts the wrong object or nothing, and fails.

Frames: world x away from the viewer, y left, z up, the table top at z = 0 (sim/world/scene.py); boxes are
``[x1, y1, x2, y2]`` pixels of ``camera``'s image (sim/prograsp/grasp_target.py's conventions).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from scipy import ndimage

from ela.platform.checks import above, at_least, fraction
from ela.sim.prograsp.grasp_target import (
    GraspTargetConfig,
    depth_points,
    points_in_box,
    ransac_plane,
)
from ela.sim.tasks.base import PALM_RISE, held, object_bottom
from ela.sim.world.arm import Arm, EECommand
from ela.sim.world.scene import TABLE_TOP_Z


@dataclass
class GraspConfig:
    """How a box becomes a grasp and how the grasp is judged."""

    approach_height: float = above(0, default=0.08)  # m, the pre-grasp TCP is this far above the object's top
    lift_height: float = above(0, default=0.15)  # m, the TCP rises this far after closing
    # m, the object's lowest point must end this far above the table
    min_lift: float = at_least(0, default=0.03)
    # physics steps (2 ms each) held still after the lift before judging
    hold_steps: int = at_least(1, default=250)
    # m, points this close below the top give the object's centre seen from above
    top_band: float = above(0, default=0.015)
    # quantile of the off-plane heights taken as the object's top (robust)
    top_quantile: float = fraction(default=0.98)
    # m, the palm stays this far above the object's top at closing
    palm_clearance: float = at_least(0, default=0.006)
    # m, the TCP never goes lower (world z; the fingertips are 1.5 cm below it: 1 mm above the table,
    # so that the pads close below the middle of a lying pen and on most of a phone's 6-10 mm edge).
    # The grasp lowers the arm's workspace floor (ArmConfig.workspace_lo, 0.02) to it while it runs.
    min_grasp_z: float = 0.016
    # m, grid of the seen-from-above grouping that keeps the box's main object (at 128 px neighbouring
    # points on the table lie about a cell apart: a finer grid cuts a pen into pieces)
    cluster_cell: float = above(0, default=0.01)
    # m, points this high above the table plane are the object's (the plane is RANSAC's, with
    # target.plane_threshold as its inlier band); the lower half of a lying 8 mm pen lies below 5 mm
    min_height: float = above(0, default=0.002)
    squeeze: float = at_least(0, default=0.03)  # m, the fingers aim this far past closed (Arm.close)
    close_speed: float = above(0, default=0.1)  # m/s of finger travel while closing (Arm.close)
    align_wrist: bool = True  # turn the wrist so the fingers close across the object's short side
    target: GraspTargetConfig = field(
        default_factory=GraspTargetConfig
    )  # sim/prograsp/grasp_target.py's settings


@dataclass
class GraspResult:
    """What a grasp attempt achieved."""

    success: bool  # an object (the target when given) is lifted and held
    lifted_object_id: int | None  # the object lifted and held, None when nothing is
    target_xyz: (
        list[float] | None
    )  # m, world, sim/prograsp/grasp_target.py's target (None when the box gave none)
    reasons: list[str] = field(default_factory=list)  # why it failed, or notes on the motion
    grasp_xyz: list[float] | None = None  # m, world, where the TCP closed
    wrist_deg: float = 0.0  # deg, the wrist turn used (sim/world/arm.py's sign)


@dataclass
class GraspPlan:
    """A top grasp in world coordinates."""

    target_xyz: np.ndarray  # m, the mean of the object's points (the largest cluster above the table)
    centre_xy: np.ndarray  # m, where the fingers close, seen from above
    top_z: float  # m, the object's top height
    grasp_z: float  # m, TCP height at closing
    wrist_deg: float  # deg, wrist turn that puts the fingers across the short side


def plan_grasp(
    depth: np.ndarray, box: Any, K: np.ndarray, pose: np.ndarray, config: GraspConfig | None = None
) -> GraspPlan:
    """A top grasp for the object in ``box`` of a depth image (metres, [H, W]) with intrinsics ``K``
    ([3, 3] px) and camera-to-world ``pose`` ([4, 4]); ValueError (naming the box) when the box holds
    no object points."""
    cfg = config or GraspConfig()
    points = depth_points(depth, K, pose)
    rest = above_table(points_in_box(points, box), cfg.target, cfg.min_height)
    rest = largest_cluster(rest, cfg.cluster_cell)  # a neighbour's corner in the box is not the object
    if rest.shape[0] < cfg.target.min_object_points:
        raise ValueError(
            f"box {np.asarray(box).tolist()}: {rest.shape[0]} object points above the table, "
            f"need {cfg.target.min_object_points}"
        )
    # grasp_target.py's target (the mean of the points off the table plane) with the table plane found
    # as above: its single RANSAC takes the top of an object that fills a small box (a dice) for the plane
    target = rest.mean(axis=0)
    top = float(np.quantile(rest[:, 2], cfg.top_quantile))
    upper = rest[rest[:, 2] >= top - cfg.top_band]
    wrist = _wrist_for(rest[:, :2]) if cfg.align_wrist else 0.0
    centre = _mid_extent(upper[:, :2], 90.0 - wrist) if upper.shape[0] >= 3 else target[:2]
    grasp_z = max(top - PALM_RISE + cfg.palm_clearance, (top + TABLE_TOP_Z) / 2.0, cfg.min_grasp_z)
    return GraspPlan(target, centre, top, float(grasp_z), wrist)


def above_table(points: np.ndarray, config: GraspTargetConfig, min_height: float | None = None) -> np.ndarray:
    """The points ``[K, 3]`` (m, world) more than ``min_height`` m (default: the plane threshold) above
    the table plane found by RANSAC. A flat object that fills most of the box wins RANSAC with its top;
    when many points lie more than the threshold below the plane found (a phone's top is 9 mm above
    the table), the plane is fitted again to those below, until the lowest plane (the table) is found
    (3 tries). When RANSAC finds no level plane, the table is the known table top (z = TABLE_TOP_Z)."""
    thr, below = config.plane_threshold, points
    cut = thr if min_height is None else min_height
    for _ in range(3):
        if below.shape[0] < 3:
            break
        normal, d, _ = ransac_plane(below, thr, config.ransac_iterations, config.seed)
        if abs(normal[2]) < 0.9:  # a wall of the object (a carton's side), not a table: tilted > 25 deg
            break
        up = normal if normal[2] >= 0 else -normal
        height = points @ up + (d if normal[2] >= 0 else -d)  # m above the plane
        lower = points[height < -thr]
        if lower.shape[0] < config.min_object_points:
            return points[height > cut]
        below = lower
    return points[points[:, 2] > TABLE_TOP_Z + cut]  # no clear plane: the table top's known height


def largest_cluster(points: np.ndarray, cell: float = 0.006) -> np.ndarray:
    """The points ``[K, 3]`` (m) of the largest group that touches itself seen from above: points binned
    into ``cell`` m squares, 8-connected squares form one group."""
    if points.shape[0] == 0:
        return points
    ij = np.floor(points[:, :2] / cell).astype(np.int64)
    ij -= ij.min(axis=0)
    grid = np.zeros(tuple(ij.max(axis=0) + 1), bool)
    grid[ij[:, 0], ij[:, 1]] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3), bool))
    if n <= 1:
        return points
    of_point = labels[ij[:, 0], ij[:, 1]]
    return points[of_point == np.argmax(np.bincount(of_point)[1:]) + 1]


def _wrist_for(xy: np.ndarray, step_deg: float = 5.0) -> float:
    """Wrist turn (deg, in -90..90) that makes the fingers close across the object's narrowest width
    seen from above: the finger axis goes where the points ``xy`` [N, 2] (m) are thinnest.

    At home the fingers open along world y (90 deg from +x); a wrist turn of w deg (clockwise seen
    from above, as sim/world/arm.py says) turns that axis to 90 - w deg."""
    if xy.shape[0] < 3:
        return 0.0
    angles = np.radians(np.arange(-90.0, 90.0, step_deg))
    axes = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # [A, 2] candidate finger axes
    proj = xy @ axes.T
    widths = np.quantile(proj, 0.98, axis=0) - np.quantile(proj, 0.02, axis=0)
    finger_deg = math.degrees(angles[int(np.argmin(widths))])
    return float((90.0 - finger_deg + 90.0) % 180.0 - 90.0)


def _mid_extent(xy: np.ndarray, finger_deg: float) -> np.ndarray:
    """The middle (m) of the points ``xy`` [N, 2] along the finger axis (``finger_deg`` from +x) and
    across it: the middle of their 2..98 % range on each axis, not their mean, which the side of the
    object the camera sees more of would pull towards the camera."""
    a = math.radians(finger_deg)
    axes = np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
    proj = xy @ axes.T
    mid = (np.quantile(proj, 0.02, axis=0) + np.quantile(proj, 0.98, axis=0)) / 2.0
    return axes.T @ mid


def _finger_axis_deg(arm: Arm) -> float:
    """Direction (deg from +x, a line: folded into -90..90) of the finger axis (tool y) seen from above."""
    y = arm.ee_pose()[1][:, 1]
    return float((math.degrees(math.atan2(y[1], y[0])) + 90.0) % 180.0 - 90.0)


def _move_to(arm: Arm, xyz: np.ndarray, gripper: float | None = None, wrist: float = 0.0) -> list[str]:
    """Move the TCP to world ``xyz`` (m) in steps of at most 0.4 m; the clamp reasons of each step."""
    reasons: list[str] = []
    delta = np.asarray(xyz, float) - arm.ee_pose()[0]
    n = max(1, int(math.ceil(np.max(np.abs(delta)) / 0.4)))
    for k in range(n):
        d = delta / n
        res = arm.apply(EECommand(*map(float, d), wrist=wrist if k == 0 else 0.0, gripper=gripper))
        reasons += res.reasons
    return reasons


def lifted_objects(scene, prefix: str = "arm/", min_lift: float = 0.03) -> list[int]:
    """Ids of the objects held by both finger pads with their lowest point ``min_lift`` m above the table."""
    return [
        o.id
        for o in scene.objects
        if object_bottom(scene, o.id) > TABLE_TOP_Z + min_lift and held(scene, o.id, prefix)
    ]


def grasp_box(
    scene,
    arm: Arm,
    box: Any,
    camera: str = "front",
    target_id: int | None = None,
    config: GraspConfig | None = None,
    depth: np.ndarray | None = None,
) -> GraspResult:
    """Grasp the object in ``box`` ([x1, y1, x2, y2] px of ``camera``) and judge the result.

    Renders the depth image (unless ``depth`` [H, W] m is given), plans a top grasp (:func:`plan_grasp`),
    executes it with ``arm`` and holds still ``config.hold_steps`` steps. Success: an object is lifted
    ``config.min_lift`` m and held by both fingers, and it is ``target_id`` when that is given.
    """
    cfg = config or GraspConfig()
    if depth is None:
        depth = scene.render(camera, depth=True)[1]
    try:
        plan = plan_grasp(depth, box, scene.intrinsics(camera), scene.camera_pose(camera), cfg)
    except ValueError as e:
        return GraspResult(False, None, None, [f"no grasp target: {e}"])
    with _floor_at(arm, cfg.min_grasp_z):
        reasons = _execute(scene, arm, plan, cfg)
    lifted = lifted_objects(scene, arm.prefix, cfg.min_lift)
    lifted_id = None
    if lifted:  # more than one held is unusual; report the highest
        lifted_id = max(lifted, key=lambda i: object_bottom(scene, i))
    if lifted_id is None:
        reasons.append("nothing lifted and held after the hold")
    elif target_id is not None and lifted_id != target_id:
        reasons.append(f"lifted object {lifted_id}, not the target {target_id}")
    success = lifted_id is not None and (target_id is None or lifted_id == target_id)
    grasp_xyz = [float(plan.centre_xy[0]), float(plan.centre_xy[1]), plan.grasp_z]
    return GraspResult(success, lifted_id, plan.target_xyz.tolist(), reasons, grasp_xyz, plan.wrist_deg)


@contextlib.contextmanager
def _floor_at(arm: Arm, z: float):
    """Let the TCP go down to world height ``z`` m while the block runs (the arm's workspace floor is
    restored after it, whatever happens)."""
    saved = arm.cfg
    lo = list(saved.workspace_lo)
    lo[2] = min(lo[2], z - float(arm.mount_pose()[0][2]))  # the workspace box is in the mount's frame
    arm.cfg = dataclasses.replace(saved, workspace_lo=tuple(lo))
    try:
        yield
    finally:
        arm.cfg = saved


def _execute(scene, arm: Arm, plan: GraspPlan, cfg: GraspConfig) -> list[str]:
    """Open, pre-grasp (turning the wrist), descend, close, lift, hold; clamp reasons of the moves."""
    x, y = plan.centre_xy
    wrist = 0.0
    if cfg.align_wrist:  # the turn from the current finger axis to the planned one, the short way
        want = 90.0 - plan.wrist_deg
        wrist = float((_finger_axis_deg(arm) - want + 90.0) % 180.0 - 90.0)
    reasons = _move_to(arm, np.array([x, y, plan.top_z + cfg.approach_height]), gripper=1.0, wrist=wrist)
    reasons += _move_to(arm, np.array([x, y, plan.grasp_z]))
    arm.close(cfg.squeeze, cfg.close_speed)
    reasons += _move_to(arm, np.array([x, y, plan.grasp_z + cfg.lift_height]))
    for _ in range(cfg.hold_steps):
        mujoco.mj_step(scene.model, scene.data)
    return [f"motion: {r}" for r in reasons]
