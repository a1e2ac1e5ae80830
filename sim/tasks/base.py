"""What every task shares: the `Task` contract and the scripted language teleoperator's moves.

A task builds a seeded scene (`scene_spec`), says what to do (`instruction`), knows when it is done
(`success`, a named predicate on the physics state) and has a scripted teleoperator (`teleop`) that
looks at the state and says the next supervision from the vocabulary, coarse steps first and then
fine ones, the way a person would ("move arm forward by 20cm", ..., "move arm forward by 1cm").
The teleoperator keeps no memory: it reads the phase from the state (is the object held? is the
gripper closed?), so it also works from any state reached by replay or by trajectory diversification.

Object ids are the indices of `scene_spec(...).objects`; by convention object 0 is the one acted on.
"""

from __future__ import annotations

import math

import numpy as np

from ela.sim.cliprt.actions import Action, Vocabulary
from ela.sim.cliprt.std import StdConstraints
from ela.sim.world.arm import HOME_ROT, Arm, rot_angle_deg, rpy_delta_matrix
from ela.sim.world.objects import get_category

POS_STEPS = (0.20, 0.10, 0.05, 0.01)  # m, the vocabulary's translation steps, largest first
ROT_STEPS = (90.0, 45.0, 15.0, 5.0)  # deg
POS_TOL = 0.006  # m, a position error below this needs no further supervision (1 cm steps land inside)
ROT_TOL = 2.5  # deg
LEVEL_TOL = 0.012  # m, "lined up with" for the decisions of the teleoperators (looser than POS_TOL)
PAD_DROP = 0.015  # m, the fingertips reach this far below the TCP (pointing down)
PALM_RISE = 0.045  # m, the palm starts this far above the TCP


class Task:
    """Base class of the tasks; subclasses set the class attributes and override the methods."""

    name: str = ""  # registry key
    family: str = "common"  # "common" (Sec. 5.4.1) or "novel" (Sec. 5.4.2)
    max_steps: int = 40  # supervisions allowed in one episode
    fixtures: tuple[str, ...] = ()  # fixture kinds the scene needs
    std: StdConstraints = StdConstraints()  # where STD must not diversify (default: free motion throughout)

    def __init__(self) -> None:
        self.vocab = Vocabulary.default()

    def scene_spec(self, rng: np.random.Generator):
        """A seeded, randomized SceneSpec (object 0 is acted on)."""
        raise NotImplementedError

    def setup(self, scene, arm: Arm) -> None:
        """Bring a freshly built scene into the task's initial state (default: arm at home)."""
        arm.home()

    def instruction(self, graph: dict) -> str:
        """The instruction, naming objects by colour and category from the scene graph."""
        raise NotImplementedError

    def success(self, scene) -> bool:
        """The task's success predicate on the physics state."""
        raise NotImplementedError

    def teleop(self, scene, arm: Arm) -> Action:
        """The next supervision a person would give in this state."""
        raise NotImplementedError

    # --- shared vocabulary moves -------------------------------------------------------------
    def say(self, axis: str, amount: float) -> Action:
        """The vocabulary action moving `axis` by `amount` (m or deg)."""
        return self.vocab.find(axis, amount)

    def open_gripper(self) -> Action:
        return self.vocab.find("gripper", 1.0)

    def close_gripper(self) -> Action:
        return self.vocab.find("gripper", 0.0)

    def step_toward(self, axis: str, error: float) -> Action | None:
        """The largest vocabulary step along `axis` that does not overshoot `error` by more than the
        tolerance (m for x, y, z; deg for roll, pitch, yaw); None when within tolerance."""
        steps, tol = (POS_STEPS, POS_TOL) if axis in ("x", "y", "z") else (ROT_STEPS, ROT_TOL)
        if abs(error) < tol:
            return None
        step = next((s for s in steps if s <= abs(error) + tol), steps[-1])
        return self.say(axis, math.copysign(step, error))

    def move_to(
        self, arm: Arm, target, safe_z: float | None = None, low_reach: float = 0.015, z_first: bool = False
    ) -> Action | None:
        """Move the TCP to `target` (x, y, z m, world): rise to `safe_z` before a horizontal move
        longer than `low_reach`, then x/y (the larger error first), then z (with `z_first`, a
        downward z move comes before x/y). None when there."""
        pos = arm.ee_pose()[0]
        err = np.asarray(target, float) - pos
        far = np.max(np.abs(err[:2])) > low_reach
        if far and safe_z is not None and pos[2] < safe_z - POS_TOL:
            return self.step_toward("z", safe_z - pos[2])
        if z_first and err[2] < -POS_TOL:
            return self.step_toward("z", err[2])
        for k in np.argsort(-np.abs(err[:2])):
            act = self.step_toward("xy"[k], err[k])
            if act is not None:
                return act
        return self.step_toward("z", err[2])

    def carry_to(
        self, scene, arm: Arm, obj: int, target_xy, bottom_z: float, clear_z: float
    ) -> Action | None:
        """While holding `obj`: bring it above `target_xy` (m) and lower it until its lowest point is
        at `bottom_z` (m), travelling with its lowest point at `clear_z` (m). None when there."""
        pos = arm.ee_pose()[0]
        offset = pos[2] - object_bottom(scene, obj)  # TCP height above the object's lowest point
        target = (target_xy[0], target_xy[1], bottom_z + offset)
        return self.move_to(arm, target, safe_z=clear_z + offset)

    def orient(self, arm: Arm, target_rot: np.ndarray | None = None) -> Action | None:
        """The rotation supervision that brings the gripper closest to `target_rot` (3x3, world;
        default: home, pointing down), tried over every roll/pitch/yaw step of the vocabulary (so
        coarse steps come first); None when within tolerance or when no step gets closer."""
        mrot = arm.mount_pose()[1]
        target = mrot @ HOME_ROT if target_rot is None else target_rot
        now = arm.ee_pose()[1]
        best, best_angle = None, rot_angle_deg(now, target)
        if best_angle < ROT_TOL:
            return None
        for axis in ("roll", "pitch", "yaw"):
            for step in ROT_STEPS:
                for amount in (step, -step):
                    d = [0.0, 0.0, 0.0]
                    d[("roll", "pitch", "yaw").index(axis)] = amount
                    angle = rot_angle_deg(rpy_delta_matrix(*d) @ now, target)
                    if angle < best_angle - 1.0:
                        best, best_angle = self.say(axis, amount), angle
        return best

    def rotate_to(self, arm: Arm, axis: str, target_deg: float) -> Action | None:
        """Turn about `axis` ('roll', 'pitch', 'yaw') until the orientation relative to home reads
        `target_deg` there; None when within tolerance."""
        now = arm.rpy_from_home()[("roll", "pitch", "yaw").index(axis)]
        return self.step_toward(axis, target_deg - now)

    # --- picking -----------------------------------------------------------------------------
    def pick(self, scene, arm: Arm, obj: int, lift_z: float) -> Action | None:
        """Supervisions that grasp object `obj` from above and lift the TCP to `lift_z` (m); None
        once it is held that high."""
        pos = arm.ee_pose()[0]
        if holding(scene, arm, obj):
            return self.step_toward("z", lift_z - pos[2]) if pos[2] < lift_z - POS_TOL else None
        if arm.gripper_target < 0.5:
            return self.open_gripper()
        level = self.orient(arm)
        if level is not None:
            return level
        centre = object_centre(scene, obj)
        top = object_top(scene, obj)
        grasp = np.array([centre[0], centre[1], grasp_height(scene, obj)])
        act = self.move_to(arm, grasp, safe_z=top + 0.06)
        return act if act is not None else self.close_gripper()


# --- reading the state -------------------------------------------------------------------------
def object_centre(scene, obj: int) -> np.ndarray:
    """Centre of the object's bounding box (m, world)."""
    return scene.object_pose(obj)[0]


def object_base(scene, obj: int) -> np.ndarray:
    """The object's body origin: its bottom centre when upright (m, world)."""
    return scene.data.xpos[scene.object_body(obj)].copy()


def object_up(scene, obj: int) -> np.ndarray:
    """The object's own z axis in the world (unit vector); z-component 1 = upright, -1 = upside down."""
    return scene.data.xmat[scene.object_body(obj)].reshape(3, 3)[:, 2].copy()


def object_extents(scene, obj: int) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) corners of the object's bounding box in its own frame (m)."""
    o = scene.objects[obj]
    return get_category(o.category).extents(o.size)


def object_z_range(scene, obj: int) -> tuple[float, float]:
    """(lowest, highest) point of the object (m, world), from its geoms' bounding boxes."""
    geoms = list(scene.objects[obj].geoms)
    centres = scene.data.geom_xpos[geoms]
    aabb = scene.model.geom_aabb[geoms]  # local box centre [0:3], half sizes [3:6]
    zrow = scene.data.geom_xmat[geoms].reshape(-1, 3, 3)[:, 2, :]  # each local axis projected on world z
    mid = centres[:, 2] + np.einsum("nj,nj->n", zrow, aabb[:, :3])
    half = np.einsum("nj,nj->n", np.abs(zrow), aabb[:, 3:])
    return float((mid - half).min()), float((mid + half).max())


def object_top(scene, obj: int) -> float:
    """Highest point of the object (m, world)."""
    return object_z_range(scene, obj)[1]


def object_bottom(scene, obj: int) -> float:
    """Lowest point of the object (m, world)."""
    return object_z_range(scene, obj)[0]


def grasp_height(scene, obj: int) -> float:
    """TCP height (m) for a top grasp: the object's mid height, but high enough that the palm clears
    the top and the fingertips clear the table."""
    centre, top = object_centre(scene, obj)[2], object_top(scene, obj)
    return max(centre, top - PALM_RISE + 0.01, 0.02)


def contacts(scene, geoms_a, geoms_b) -> bool:
    """True if any geom of `geoms_a` touches any geom of `geoms_b`."""
    a, b = set(geoms_a), set(geoms_b)
    d = scene.data
    for i in range(d.ncon):
        g1, g2 = int(d.contact[i].geom1), int(d.contact[i].geom2)
        if (g1 in a and g2 in b) or (g1 in b and g2 in a):
            return True
    return False


def pad_ids(scene, arm: Arm) -> list[int]:
    """Geom ids of the two finger pads."""
    return [scene.model.geom(arm.prefix + "pad_left").id, scene.model.geom(arm.prefix + "pad_right").id]


def held(scene, obj: int, prefix: str = "arm/") -> bool:
    """Both finger pads touch object `obj` (a grasp, read from the contacts alone)."""
    left, right = scene.model.geom(prefix + "pad_left").id, scene.model.geom(prefix + "pad_right").id
    geoms = scene.objects[obj].geoms
    return contacts(scene, [left], geoms) and contacts(scene, [right], geoms)


def holding(scene, arm: Arm, obj: int) -> bool:
    """The gripper is commanded closed and both finger pads touch object `obj`."""
    return arm.gripper_target < 0.5 and held(scene, obj, arm.prefix)


def layout(
    rng: np.random.Generator, objects: list, area=((0.36, 0.70), (-0.27, 0.27)), gap: float = 0.03
) -> list:
    """Give every ObjectSpec without `pos` a seeded (x, y) in `area` (m) at least `gap` m clear of the
    others (objects need their `size` set); keeps given positions. Returns the list."""
    (x0, x1), (y0, y1) = area
    free = [o for o in objects if o.pos is None]
    fixed = [(o.pos, get_category(o.category).footprint(o.size)) for o in objects if o.pos is not None]
    for _ in range(50):  # restart the whole layout when an early object blocks the later ones
        placed = list(fixed)
        for o in free:
            r = get_category(o.category).footprint(o.size)
            for _ in range(200):
                p = (float(rng.uniform(x0 + r, x1 - r)), float(rng.uniform(y0 + r, y1 - r)))
                if all(math.dist(p, q) >= r + rq + gap for q, rq in placed):
                    placed.append((p, r))
                    break
            else:
                break
        if len(placed) == len(fixed) + len(free):
            for o, (p, _) in zip(free, placed[len(fixed) :], strict=True):
                o.pos = p
            return objects
    raise ValueError(f"layout: no room for {[(o.category, o.size) for o in free]} in {area} m")


def horizontal_distance(a, b) -> float:
    """Distance (m) between two points in the table plane."""
    return float(math.hypot(a[0] - b[0], a[1] - b[1]))


def names(graph: dict) -> list[str]:
    """Object names ("red block") in id order from a scene graph."""
    return [o["name"] for o in sorted(graph["objects"], key=lambda o: o["id"])]
