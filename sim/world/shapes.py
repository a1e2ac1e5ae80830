"""The shapes of the object categories: each builder takes a scale and returns the object's parts
(primitive geoms and generated meshes) in its frame: origin at the bottom centre, resting on z = 0,
x forward. All dimensions are metres at scale 1 ("medium"), multiplied by the scale ``s``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ela.sim.world import meshgen as mg


@dataclass(frozen=True)
class Part:
    """One geom of an object, in the object frame (m). ``size`` follows MuJoCo's geom size
    (half-extents for boxes, radius [+ half-length] for spheres, cylinders and capsules)."""

    kind: str  # "box" | "sphere" | "cylinder" | "capsule" | "ellipsoid" | "mesh"
    size: tuple[float, ...] = (0.0,)  # m, MuJoCo geom size (unused for meshes)
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, in the object frame
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # w, x, y, z
    color: str | None = None  # named colour; None = the object's colour
    mesh: mg.Mesh | None = None  # (vertices, faces) for kind == "mesh"

    def corners(self) -> np.ndarray:
        """Points that bound this part in the object frame [K, 3] (m), for extents and footprints."""
        if self.kind == "mesh":
            return self.mesh[0]
        s = self.size
        if self.kind in ("box", "ellipsoid"):
            half = (s[0], s[1], s[2])
        elif self.kind == "sphere":
            half = (s[0], s[0], s[0])
        elif self.kind == "cylinder":
            half = (s[0], s[0], s[1])
        else:  # capsule: radius, half-length of the straight part
            half = (s[0], s[0], s[1] + s[0])
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        w, x, y, z = self.quat
        rot = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        return (signs * np.asarray(half)) @ rot.T + np.asarray(self.pos)


# --- building blocks (all dimensions in m at scale 1, multiplied by s) ---------------------------------
_LYING = mg.quat_axis((1.0, 0.0, 0.0))  # a cylinder/capsule along the object's x axis
_SIDEWAYS = mg.quat_axis((0.0, 1.0, 0.0))  # ... along its y axis


def _box(s: float, hx: float, hy: float, hz: float, x=0.0, y=0.0, z0=0.0, color=None) -> Part:
    return Part("box", (hx * s, hy * s, hz * s), (x * s, y * s, (z0 + hz) * s), color=color)


def _cyl(s: float, r: float, hh: float, x=0.0, y=0.0, z0=0.0, color=None) -> Part:
    return Part("cylinder", (r * s, hh * s), (x * s, y * s, (z0 + hh) * s), color=color)


def _mesh(s: float, mesh: mg.Mesh, color=None) -> Part:
    return Part("mesh", mesh=(mesh[0] * s, mesh[1]), color=color)


def _lying(s: float, kind: str, r: float, hl: float, x=0.0, y=0.0, axis=_LYING, color=None) -> Part:
    """A cylinder or capsule of radius r and half-length hl lying on the table along the axis."""
    return Part(kind, (r * s, hl * s), (x * s, y * s, r * s), axis, color=color)


def _stem(s: float, z0: float, color="brown") -> Part:
    return _cyl(s, 0.003, 0.006, z0=z0, color=color)


# --- kitchen ----------------------------------------------------------------------------------------------
def mug(s: float) -> list[Part]:
    handle = [
        Part("capsule", (0.006 * s, 0.018 * s), (0.048 * s, 0.0, 0.05 * s)),
        Part("capsule", (0.006 * s, 0.008 * s), (0.040 * s, 0.0, 0.074 * s), _LYING),
        Part("capsule", (0.006 * s, 0.008 * s), (0.040 * s, 0.0, 0.026 * s), _LYING),
    ]
    return [_mesh(s, mg.cup_shell(0.036, 0.038, 0.095, 0.005, 0.008)), *handle]


def cup(s: float) -> list[Part]:
    return [_mesh(s, mg.cup_shell(0.026, 0.038, 0.10, 0.003, 0.005))]


def bowl(s: float) -> list[Part]:
    prof = [
        (0, 0),
        (0.035, 0),
        (0.065, 0.035),
        (0.075, 0.06),
        (0.07, 0.06),
        (0.06, 0.036),
        (0.03, 0.008),
        (0, 0.008),
    ]
    return [_mesh(s, mg.revolve(prof, 20))]


def plate(s: float) -> list[Part]:
    prof = [(0, 0), (0.07, 0), (0.11, 0.018), (0.105, 0.02), (0.07, 0.006), (0, 0.006)]
    return [_mesh(s, mg.revolve(prof, 20))]


def bottle(s: float) -> list[Part]:
    prof = [(0, 0), (0.032, 0), (0.032, 0.15), (0.014, 0.19), (0.014, 0.205), (0, 0.205)]
    return [_mesh(s, mg.revolve(prof)), _cyl(s, 0.015, 0.008, z0=0.205, color="white")]


def can(s: float) -> list[Part]:
    return [_cyl(s, 0.033, 0.058), _cyl(s, 0.03, 0.002, z0=0.116, color="silver")]


def jar(s: float) -> list[Part]:
    return [_cyl(s, 0.04, 0.05), _cyl(s, 0.042, 0.01, z0=0.1, color="silver")]


def spoon(s: float) -> list[Part]:
    return [
        _lying(s, "capsule", 0.005, 0.05, x=-0.03),
        Part("ellipsoid", (0.025 * s, 0.016 * s, 0.006 * s), (0.045 * s, 0, 0.006 * s)),
    ]


def fork(s: float) -> list[Part]:
    tines = [_box(s, 0.015, 0.0015, 0.002, x=0.055, y=dy) for dy in (-0.009, -0.003, 0.003, 0.009)]
    return [_lying(s, "capsule", 0.005, 0.05, x=-0.03), _box(s, 0.006, 0.011, 0.002, x=0.035), *tines]


def sponge(s: float) -> list[Part]:
    return [_box(s, 0.045, 0.03, 0.012), _box(s, 0.045, 0.03, 0.004, z0=0.024, color="green")]


def tissue_box(s: float) -> list[Part]:
    return [_box(s, 0.11, 0.06, 0.045), _box(s, 0.03, 0.012, 0.015, z0=0.09, color="white")]


def milk_carton(s: float) -> list[Part]:
    roof = Part("box", (0.035 * s, 0.025 * s, 0.025 * s), (0, 0, 0.16 * s), mg.quat_axis((0, 1, 1)))
    return [_box(s, 0.035, 0.035, 0.08), roof]


def kettle(s: float) -> list[Part]:
    prof = [(0, 0), (0.07, 0), (0.075, 0.06), (0.06, 0.13), (0.03, 0.14), (0, 0.14)]
    spout = Part("capsule", (0.01 * s, 0.035 * s), (-0.085 * s, 0, 0.085 * s), mg.quat_axis((-1, 0, 1)))
    handle = Part("capsule", (0.008 * s, 0.05 * s), (0.0, 0.0, 0.165 * s), _LYING, color="black")
    return [_mesh(s, mg.revolve(prof)), spout, handle]


# --- food -------------------------------------------------------------------------------------------------
def apple(s: float) -> list[Part]:
    return [Part("ellipsoid", (0.04 * s, 0.04 * s, 0.036 * s), (0, 0, 0.036 * s)), _stem(s, 0.07)]


def orange(s: float) -> list[Part]:
    return [Part("sphere", (0.04 * s,), (0, 0, 0.04 * s)), _stem(s, 0.078, "green")]


def lemon(s: float) -> list[Part]:
    return [Part("ellipsoid", (0.042 * s, 0.03 * s, 0.03 * s), (0, 0, 0.03 * s))]


def kiwi(s: float) -> list[Part]:
    return [Part("ellipsoid", (0.035 * s, 0.027 * s, 0.027 * s), (0, 0, 0.027 * s))]


def pear(s: float) -> list[Part]:
    return [
        Part("sphere", (0.038 * s,), (0, 0, 0.038 * s)),
        Part("sphere", (0.024 * s,), (0, 0, 0.08 * s)),
        _stem(s, 0.1),
    ]


def peach(s: float) -> list[Part]:
    return [
        Part("sphere", (0.036 * s,), (0, 0, 0.036 * s)),
        Part("sphere", (0.006 * s,), (0, 0, 0.068 * s), color="green"),
    ]


def banana(s: float) -> list[Part]:
    parts, n, radius, r = [], 4, 0.09, 0.017  # an arc of capsules in the xy plane
    for i in range(n):
        a0, a1 = math.radians(-50 + 100 * i / n), math.radians(-50 + 100 * (i + 1) / n)
        p0 = np.array([radius * math.sin(a0), radius * (1 - math.cos(a0)) - 0.02, r])
        p1 = np.array([radius * math.sin(a1), radius * (1 - math.cos(a1)) - 0.02, r])
        parts.append(
            Part(
                "capsule",
                (r * s, np.linalg.norm(p1 - p0) * s / 2),
                tuple((p0 + p1) * s / 2),
                mg.quat_axis(p1 - p0),
            )
        )
    return parts


def strawberry(s: float) -> list[Part]:
    prof = [(0, 0), (0.012, 0.004), (0.022, 0.02), (0.02, 0.035), (0, 0.038)]
    return [_mesh(s, mg.revolve(prof, 12)), _cyl(s, 0.014, 0.002, z0=0.036, color="green")]


def carrot(s: float) -> list[Part]:
    prof = [(0, -0.07), (0.008, -0.05), (0.016, 0.05), (0, 0.055)]
    body = mg.rotate(mg.revolve(prof, 12), mg.rot_y(90), (0, 0, 0.016))
    return [_mesh(s, body), _lying(s, "capsule", 0.006, 0.012, x=0.07, color="green")]


def egg(s: float) -> list[Part]:
    return [Part("ellipsoid", (0.022 * s, 0.022 * s, 0.03 * s), (0, 0, 0.03 * s))]


def donut(s: float) -> list[Part]:
    return [_mesh(s, mg.rotate(mg.torus(0.035, 0.016), np.eye(3), (0, 0, 0.016)))]


def bread(s: float) -> list[Part]:
    return [_box(s, 0.09, 0.05, 0.035), Part("ellipsoid", (0.09 * s, 0.05 * s, 0.025 * s), (0, 0, 0.07 * s))]


# --- office -----------------------------------------------------------------------------------------------
def pen(s: float) -> list[Part]:
    return [_lying(s, "cylinder", 0.005, 0.07), _lying(s, "cylinder", 0.0055, 0.015, x=0.055, color="silver")]


def pencil(s: float) -> list[Part]:
    tip = mg.rotate(mg.revolve([(0, 0), (0.0045, 0), (0, 0.02)], 8), mg.rot_y(90), (0.07, 0, 0.0045))
    return [_lying(s, "cylinder", 0.0045, 0.07), _mesh(s, tip, color="beige")]


def marker(s: float) -> list[Part]:
    return [_lying(s, "cylinder", 0.009, 0.06), _lying(s, "cylinder", 0.0095, 0.02, x=0.06, color="black")]


def book(s: float) -> list[Part]:
    return [_box(s, 0.1, 0.075, 0.015), _box(s, 0.095, 0.072, 0.013, x=0.006, z0=0.002, color="white")]


def notebook(s: float) -> list[Part]:
    spiral = _lying(s, "cylinder", 0.004, 0.075, x=-0.075, axis=_SIDEWAYS, color="silver")
    return [_box(s, 0.075, 0.075, 0.005), spiral]


def stapler(s: float) -> list[Part]:
    return [_box(s, 0.07, 0.018, 0.01, color="black"), _box(s, 0.068, 0.016, 0.012, z0=0.02)]


def scissors(s: float) -> list[Part]:
    blades = [
        Part("box", (0.05 * s, 0.004 * s, 0.002 * s), (0.05 * s, 0, 0.004 * s), mg.quat_z(a), "silver")
        for a in (-6, 6)
    ]
    rings = [
        _mesh(s, mg.rotate(mg.torus(0.013, 0.004, 12, 6), np.eye(3), (-0.02, y, 0.004)))
        for y in (-0.016, 0.016)
    ]
    return [*blades, *rings]


def stamp(s: float) -> list[Part]:
    return [
        _box(s, 0.025, 0.025, 0.01, color="black"),
        _cyl(s, 0.008, 0.02, z0=0.02),
        Part("sphere", (0.014 * s,), (0, 0, 0.07 * s)),
    ]


def eraser(s: float) -> list[Part]:
    return [_box(s, 0.025, 0.012, 0.006), _box(s, 0.012, 0.0122, 0.0062, x=0.013)]


def ruler(s: float) -> list[Part]:
    return [_box(s, 0.15, 0.016, 0.002)]


def tape(s: float) -> list[Part]:
    return [_mesh(s, mg.revolve([(0.02, 0), (0.04, 0), (0.04, 0.025), (0.02, 0.025)], 16, closed=True))]


def calculator(s: float) -> list[Part]:
    keys = [
        _box(s, 0.045, 0.035, 0.002, x=-0.02, z0=0.012, color="grey"),
        _box(s, 0.02, 0.034, 0.002, x=0.045, z0=0.012, color="cyan"),
    ]
    return [_box(s, 0.075, 0.042, 0.006), *keys]


# --- electronics ------------------------------------------------------------------------------------------
def phone(s: float) -> list[Part]:
    return [_box(s, 0.072, 0.035, 0.004), _box(s, 0.066, 0.031, 0.0005, z0=0.008, color="black")]


def charger(s: float) -> list[Part]:
    prongs = [_box(s, 0.008, 0.002, 0.005, x=0.03, y=y, z0=0.012, color="silver") for y in (-0.007, 0.007)]
    return [_box(s, 0.022, 0.022, 0.016), *prongs, _lying(s, "capsule", 0.003, 0.04, x=-0.06)]


def remote(s: float) -> list[Part]:
    return [_box(s, 0.08, 0.022, 0.01), _cyl(s, 0.006, 0.002, x=0.055, z0=0.02, color="red")]


def keyboard(s: float) -> list[Part]:
    return [_box(s, 0.2, 0.07, 0.008), _box(s, 0.18, 0.055, 0.003, z0=0.016, color="grey")]


def mouse(s: float) -> list[Part]:
    return [
        Part("ellipsoid", (0.055 * s, 0.032 * s, 0.02 * s), (0, 0, 0.02 * s)),
        _cyl(s, 0.003, 0.001, x=0.03, z0=0.038, color="grey"),
    ]


def headphones(s: float) -> list[Part]:
    band = _mesh(s, mg.rotate(mg.torus(0.07, 0.008, 16, 6), np.eye(3), (0, 0, 0.008)))
    cups = [_cyl(s, 0.03, 0.015, y=y) for y in (-0.07, 0.07)]
    return [band, *cups]


def battery(s: float) -> list[Part]:
    return [_lying(s, "cylinder", 0.007, 0.025), _lying(s, "cylinder", 0.0072, 0.008, x=0.02, color="black")]


def game_controller(s: float) -> list[Part]:
    grips = [Part("sphere", (0.025 * s,), (-0.01 * s, y * s, 0.022 * s)) for y in (-0.045, 0.045)]
    return [_box(s, 0.035, 0.055, 0.015), *grips]


# --- toys -------------------------------------------------------------------------------------------------
def dice(s: float) -> list[Part]:
    return [_box(s, 0.015, 0.015, 0.015)]


def toy_car(s: float) -> list[Part]:
    wheels = [
        _lying(s, "cylinder", 0.012, 0.006, x=x, y=y, axis=_SIDEWAYS, color="black")
        for x in (-0.035, 0.035)
        for y in (-0.03, 0.03)
    ]
    return [
        _box(s, 0.055, 0.025, 0.014, z0=0.01),
        _box(s, 0.028, 0.022, 0.012, x=-0.005, z0=0.038, color="cyan"),
        *wheels,
    ]


def ball(s: float) -> list[Part]:
    return [Part("sphere", (0.035 * s,), (0, 0, 0.035 * s))]


def block(s: float) -> list[Part]:
    return [_box(s, 0.025, 0.025, 0.025)]


def star(s: float) -> list[Part]:
    arms = [  # five tapering arms out from a pentagonal core
        Part("box", (0.02 * s, 0.007 * s, 0.008 * s), (0.02 * s * c, 0.02 * s * n, 0.008 * s), mg.quat_z(a))
        for a, c, n in ((a, math.cos(math.radians(a)), math.sin(math.radians(a))) for a in range(0, 360, 72))
    ]
    return [_cyl(s, 0.014, 0.008), *arms]


def rubber_duck(s: float) -> list[Part]:
    head = Part("sphere", (0.02 * s,), (0.02 * s, 0, 0.055 * s))
    beak = Part("ellipsoid", (0.012 * s, 0.008 * s, 0.004 * s), (0.042 * s, 0, 0.052 * s), color="orange")
    return [Part("ellipsoid", (0.04 * s, 0.03 * s, 0.022 * s), (0, 0, 0.022 * s)), head, beak]


# --- misc -------------------------------------------------------------------------------------------------
def box(s: float) -> list[Part]:
    return [_box(s, 0.06, 0.06, 0.04)]


def toothbrush(s: float) -> list[Part]:
    return [_lying(s, "capsule", 0.005, 0.075), _box(s, 0.012, 0.005, 0.006, x=0.07, z0=0.008, color="white")]


def toothpaste(s: float) -> list[Part]:
    return [
        Part("ellipsoid", (0.08 * s, 0.022 * s, 0.014 * s), (0, 0, 0.014 * s)),
        _lying(s, "cylinder", 0.009, 0.008, x=0.085, color="white"),
    ]


def soap(s: float) -> list[Part]:
    return [Part("ellipsoid", (0.045 * s, 0.03 * s, 0.014 * s), (0, 0, 0.014 * s))]


def candle(s: float) -> list[Part]:
    return [_cyl(s, 0.025, 0.04), _cyl(s, 0.0015, 0.005, z0=0.08, color="black")]


def vase(s: float) -> list[Part]:
    prof = [
        (0, 0),
        (0.03, 0),
        (0.045, 0.06),
        (0.02, 0.14),
        (0.028, 0.17),
        (0.024, 0.17),
        (0.016, 0.14),
        (0, 0.14),
    ]
    return [_mesh(s, mg.revolve(prof))]


def wallet(s: float) -> list[Part]:
    return [_box(s, 0.055, 0.045, 0.008)]
