"""Articulated fixtures on the table: a drawer cabinet (slide joint, handle), a laptop (hinged lid) and
a trash can (hinged lid). Each is built into a scene's MjSpec by ``add_fixture`` and returns a
``Fixture`` that names its joints and reads or sets a normalized openness (0 closed .. 1 open).

Fixtures stand in fixed slots outside the objects' area (x 0.35..0.7 m, y -0.28..0.28 m) so that
random objects never collide with them; each faces the robot and the front camera (-x)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from ela.sim.world import meshgen as mg

BOX, CYL, CAPSULE = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE

# kind -> (x, y) m of the fixture's origin on the table (the bottom centre), facing -x
SLOTS: dict[str, tuple[float, float]] = {
    "drawer": (0.84, -0.12),  # pulled fully out (0.15 m) its front reaches x = 0.58 m
    "laptop": (0.84, 0.24),
    "trash_can": (0.62, -0.42),
}


@dataclass(frozen=True)
class Fixture:
    """An articulated fixture in a compiled scene."""

    name: str  # instance name, the prefix of its bodies and joints ("drawer/slide")
    kind: str  # "drawer" | "laptop" | "trash_can"
    pos: tuple[float, float, float]  # m, world position of its bottom centre
    joints: tuple[str, ...]  # joint names in the model
    closed: tuple[float, ...]  # joint value (m or rad) when closed, one per joint
    open: tuple[float, ...]  # joint value (m or rad) when fully open, one per joint

    def _qadr(self, model: mujoco.MjModel) -> list[int]:
        return [int(model.jnt_qposadr[model.joint(j).id]) for j in self.joints]

    def openness(self, scene) -> float:
        """Mean normalized opening of the fixture's joints in ``scene`` (a Scene), 0 closed .. 1 open."""
        q = scene.data.qpos[self._qadr(scene.model)]
        lo, hi = np.asarray(self.closed), np.asarray(self.open)
        return float(np.clip((q - lo) / (hi - lo), 0.0, 1.0).mean())

    def set_openness(self, scene, value: float) -> None:
        """Put the joints at ``value`` (0..1) of their travel, zero their velocity, recompute kinematics."""
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"fixture {self.name!r}: openness must be in [0, 1], got {value}")
        lo, hi = np.asarray(self.closed), np.asarray(self.open)
        scene.data.qpos[self._qadr(scene.model)] = lo + value * (hi - lo)
        for j in self.joints:
            scene.data.qvel[scene.model.jnt_dofadr[scene.model.joint(j).id]] = 0.0
        mujoco.mj_forward(scene.model, scene.data)


def _geom(body: mujoco.MjsBody, kind, size, pos, rgba, name: str = "", quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    body.add_geom(name=name, type=kind, size=list(size), pos=list(pos), quat=list(quat), rgba=list(rgba))


def _set_inertia(body: mujoco.MjsBody, mass: float, half: tuple[float, float, float]) -> None:
    """Give a moving body an explicit box inertia (kg, half extents in m)."""
    hx, hy, hz = half
    body.mass = mass
    body.inertia = [mass / 3 * (hy**2 + hz**2), mass / 3 * (hx**2 + hz**2), mass / 3 * (hx**2 + hy**2)]
    body.explicitinertial = True


def _angle(spec: mujoco.MjSpec, radians: float) -> float:
    """A joint range value in the spec's angle unit (MjSpec's compiler defaults to degrees)."""
    return math.degrees(radians) if spec.compiler.degree else radians


def _drawer(spec: mujoco.MjSpec, name: str, root: mujoco.MjsBody) -> Fixture:
    wood, dark = (0.62, 0.45, 0.28, 1.0), (0.25, 0.25, 0.27, 1.0)
    hx, hy, hz, t = 0.11, 0.14, 0.08, 0.01  # m, cabinet half extents and wall thickness
    for i, (size, pos) in enumerate(
        [
            ((hx, hy, t / 2), (0, 0, t / 2)),  # bottom
            ((hx, hy, t / 2), (0, 0, 2 * hz - t / 2)),  # top
            ((hx, t / 2, hz), (0, hy - t / 2, hz)),  # left side
            ((hx, t / 2, hz), (0, -hy + t / 2, hz)),  # right side
            ((t / 2, hy, hz), (hx - t / 2, 0, hz)),  # back
        ]
    ):
        _geom(root, BOX, size, pos, wood, f"{name}/cabinet_{i}")
    drawer = root.add_body(name=f"{name}/drawer", pos=[-0.005, 0, t + 0.003])
    dx, dy, dz = hx - 0.02, hy - t - 0.004, hz - t - 0.008  # drawer box half extents
    for i, (size, pos) in enumerate(
        [
            ((dx, dy, t / 2), (0, 0, t / 2)),
            ((t / 2, dy, dz), (dx - t / 2, 0, dz)),
            ((dx, t / 2, dz), (0, dy - t / 2, dz)),
            ((dx, t / 2, dz), (0, -dy + t / 2, dz)),
            ((t / 2, hy - 0.002, hz - t), (-hx + 0.01, 0, hz - t)),  # front panel, flush with the cabinet
        ]
    ):
        _geom(drawer, BOX, size, pos, wood, f"{name}/drawer_{i}")
    _geom(
        drawer,
        CAPSULE,
        (0.008, 0.04),
        (-hx - 0.012, 0, hz - t),
        dark,
        f"{name}/handle",
        mg.quat_axis((0, 1, 0)),
    )
    _set_inertia(drawer, 0.5, (dx, dy, dz))
    travel = 0.15  # m, how far the drawer slides out towards the robot
    drawer.add_joint(
        name=f"{name}/slide",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[-1, 0, 0],
        range=[0, travel],
        damping=5.0,
    )
    spec.add_exclude(bodyname1=root.name, bodyname2=drawer.name)
    return Fixture(name, "drawer", tuple(root.pos), (f"{name}/slide",), (0.0,), (travel,))


def _laptop(spec: mujoco.MjSpec, name: str, root: mujoco.MjsBody) -> Fixture:
    grey, black = (0.72, 0.73, 0.76, 1.0), (0.05, 0.05, 0.07, 1.0)
    hx, hy, hz = 0.11, 0.16, 0.008  # m, half extents of the base
    _geom(root, BOX, (hx, hy, hz), (0, 0, hz), grey, f"{name}/base")
    _geom(root, BOX, (hx * 0.6, hy * 0.85, 0.001), (-0.01, 0, 2 * hz), black, f"{name}/keys")
    lid = root.add_body(name=f"{name}/lid", pos=[hx, 0, 2 * hz + 0.003])
    _geom(lid, BOX, (hx, hy, 0.003), (-hx, 0, 0.003), grey, f"{name}/lid")
    _geom(lid, BOX, (hx * 0.9, hy * 0.9, 0.0005), (-hx, 0, -0.0005), black, f"{name}/screen")
    _set_inertia(lid, 0.3, (hx, hy, 0.003))
    opened = math.radians(110)
    lid.add_joint(
        name=f"{name}/hinge",
        axis=[0, 1, 0],
        range=[0, _angle(spec, opened)],
        damping=0.5,
        frictionloss=1.0,
        armature=0.01,
    )
    spec.add_exclude(bodyname1=root.name, bodyname2=lid.name)
    return Fixture(name, "laptop", tuple(root.pos), (f"{name}/hinge",), (0.0,), (opened,))


def _trash_can(spec: mujoco.MjSpec, name: str, root: mujoco.MjsBody) -> Fixture:
    grey, dark = (0.45, 0.47, 0.50, 1.0), (0.2, 0.2, 0.22, 1.0)
    r, h = 0.08, 0.2  # m, radius and height of the bin
    _geom(root, CYL, (r, h / 2), (0, 0, h / 2), grey, f"{name}/bin")
    lid = root.add_body(name=f"{name}/lid", pos=[r, 0, h])
    _geom(lid, CYL, (r + 0.004, 0.006), (-r, 0, 0.006), dark, f"{name}/lid")
    _geom(lid, BOX, (0.012, 0.03, 0.008), (-2 * r - 0.01, 0, 0.008), dark, f"{name}/tab")
    _set_inertia(lid, 0.15, (r, r, 0.006))
    opened = math.radians(100)
    lid.add_joint(
        name=f"{name}/lid_hinge",
        axis=[0, 1, 0],
        range=[0, _angle(spec, opened)],
        damping=0.3,
        frictionloss=1.0,
        armature=0.01,
    )
    spec.add_exclude(bodyname1=root.name, bodyname2=lid.name)
    return Fixture(name, "trash_can", tuple(root.pos), (f"{name}/lid_hinge",), (0.0,), (opened,))


FIXTURE_KINDS: dict[str, Callable[[mujoco.MjSpec, str, mujoco.MjsBody], Fixture]] = {
    "drawer": _drawer,
    "laptop": _laptop,
    "trash_can": _trash_can,
}


def add_fixture(spec: mujoco.MjSpec, kind: str, name: str, table_z: float) -> Fixture:
    """Build fixture ``kind`` named ``name`` into ``spec`` at its slot on the table (top at ``table_z`` m)."""
    if kind not in FIXTURE_KINDS:
        raise KeyError(f"unknown fixture {kind!r}; known fixtures: {', '.join(FIXTURE_KINDS)}")
    x, y = SLOTS[kind]
    root = spec.worldbody.add_body(name=f"{name}/root", pos=[x, y, table_z])
    return FIXTURE_KINDS[kind](spec, name, root)
