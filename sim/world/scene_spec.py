"""What a scene is made of, before MuJoCo: ``ObjectSpec`` and ``SceneSpec``, the table, lighting and
camera presets, and the seeded choices that fill a spec (colours, sizes, yaw, non-overlapping
positions). ``build_scene`` in sim/world/scene.py turns a spec into a model.

World frame (the paper's): x away from the viewer, y to the left, z up; the table top is z = 0 and
the arm's mount is the origin. Objects go in x 0.35..0.7 m, y -0.28..0.28 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ela.sim.world import fixtures as fx
from ela.sim.world.objects import CATEGORIES, COLORS, SIZE_SCALES, get_category

TABLE_TOP_Z = 0.0  # m, height of the table top
TABLE_AREA = ((0.35, 0.70), (-0.28, 0.28))  # m, (x range, y range) where objects are placed
TABLE_HALF = (0.45, 0.60, 0.02)  # m, half extents of the table top
TABLE_CENTRE = (0.55, 0.0)  # m, (x, y) of the table top's centre
ARM_BASE = (0.0, 0.0, TABLE_TOP_Z)  # m, the arm's mount
TABLE_COLORS = ("brown", "white", "grey", "beige", "black", "blue", "green")
TABLE_TEXTURES = ("wood", "checker", "plain")
# preset -> (headlight ambient, headlight diffuse, key light colour, key light direction)
LIGHTING: dict[str, tuple[float, float, tuple[float, float, float], tuple[float, float, float]]] = {
    "bright": (0.35, 0.35, (0.7, 0.7, 0.7), (0.3, -0.2, -1.0)),
    "dim": (0.15, 0.2, (0.35, 0.35, 0.35), (0.2, 0.3, -1.0)),
    "warm": (0.3, 0.25, (0.8, 0.6, 0.4), (0.4, 0.3, -1.0)),
    "cool": (0.3, 0.3, (0.5, 0.6, 0.8), (0.2, -0.4, -1.0)),
    "side": (0.25, 0.2, (0.8, 0.8, 0.75), (0.2, -1.0, -0.6)),
}
# The paper's camera (§5.4.5) stands "to the left and slightly behind the robot arm": looking over the
# arm's left shoulder (38 deg right of +x) keeps the arm at home out of the objects' area and out of
# the way of the drawer's handle and the trash can.
FRONT_CAMERA = ((-0.08, 0.48, 0.80), (0.56, -0.02, 0.0), 42.0)  # (position m, look-at m, fovy deg)
CAMERAS = {  # name -> (position m, look-at m, fovy deg); "front" is the viewer of the paper's frame
    "front": FRONT_CAMERA,
    "top": ((0.53, 0.0, 1.15), (0.53, 0.0, 0.0), 45.0),
    "side": ((0.53, 0.95, 0.55), (0.53, 0.0, 0.0), 50.0),
}
# the cameras an observation can come from: the scene's, and "wrist" on the gripper (the arm's
# "arm/wrist", sim/world/assets/arm.xml), which sees the target from the hand as LIBERO's wrist view does
OBSERVATION_CAMERAS = {**{name: name for name in CAMERAS}, "wrist": "arm/wrist"}  # name -> model camera
CAMERA_JITTER = (0.01, 1.0)  # (m of position, deg of look direction) standard deviations


@dataclass
class ObjectSpec:
    """One object; None fields are drawn from the scene's seed."""

    category: str  # a key of CATEGORIES
    color: str | None = None  # a name in COLORS (from the category's palette when None)
    size: str | None = None  # "small" | "medium" | "large"
    pos: tuple[float, float] | None = None  # (x, y) m on the table; on top of an object already there
    yaw: float | None = None  # deg about z


@dataclass
class SceneSpec:
    """A whole scene; ``build_scene`` resolves the None fields from ``seed``."""

    objects: list[ObjectSpec]  # the objects, their index is their id in the scene graph
    fixtures: list[str] = field(default_factory=list)  # kinds from fixtures.FIXTURE_KINDS, one each
    table: dict | None = None  # {"color": TABLE_COLORS, "texture": TABLE_TEXTURES}
    lighting: str | None = None  # a key of LIGHTING
    seed: int = 0  # drives every random choice of the scene
    camera_jitter: bool = True  # perturb the front camera slightly (seeded)


def random_scene_spec(
    seed: int, n_objects: tuple[int, int] = (3, 6), categories: list[str] | None = None
) -> SceneSpec:
    """A fully resolved random scene: between n_objects[0] and n_objects[1] objects (inclusive) of
    distinct ``categories`` (all when None), non-overlapping in TABLE_AREA."""
    names = list(categories) if categories else sorted(CATEGORIES)
    for name in names:
        get_category(name)
    rng = np.random.default_rng([seed, 1])
    for _ in range(50):  # a draw of large objects may not fit the table: draw again
        n = int(rng.integers(n_objects[0], n_objects[1] + 1))
        picks = rng.choice(len(names), size=n, replace=n > len(names))
        sizes = rng.choice(list(SIZE_SCALES), size=n)
        objects = [ObjectSpec(names[i], size=str(sz)) for i, sz in zip(picks, sizes, strict=True)]
        try:
            return resolve_spec(SceneSpec(objects=objects, seed=seed))
        except ValueError:
            continue
    raise ValueError(f"random_scene_spec(seed={seed}): {n_objects} objects of {names} do not fit the table")


def resolve_spec(spec: SceneSpec) -> SceneSpec:
    """``spec`` with every None field filled from its seed; explicit values are checked and kept."""
    rng = np.random.default_rng([spec.seed, 2])
    table = dict(spec.table or {})
    table.setdefault("color", str(rng.choice(TABLE_COLORS)))
    table.setdefault("texture", str(rng.choice(TABLE_TEXTURES)))
    _check("table.color", table["color"], TABLE_COLORS)
    _check("table.texture", table["texture"], TABLE_TEXTURES)
    lighting = spec.lighting or str(rng.choice(sorted(LIGHTING)))
    _check("lighting", lighting, LIGHTING)
    for kind in spec.fixtures:
        _check("fixtures", kind, fx.FIXTURE_KINDS)
    if len(set(spec.fixtures)) != len(spec.fixtures):
        raise ValueError(f"SceneSpec.fixtures={spec.fixtures}: each fixture kind may appear once")
    objects = []
    for i, o in enumerate(spec.objects):
        cat = get_category(o.category)
        color = o.color or str(rng.choice(cat.colors))
        size = o.size or str(rng.choice(list(SIZE_SCALES)))
        _check(f"objects[{i}].color", color, COLORS)
        _check(f"objects[{i}].size", size, SIZE_SCALES)
        yaw = float(o.yaw) if o.yaw is not None else float(rng.uniform(-180.0, 180.0))
        objects.append(ObjectSpec(o.category, color, size, o.pos, yaw))
    objects = _place(objects, rng)
    return replace(spec, objects=objects, table=table, lighting=lighting)


def _check(key: str, value: str, known) -> None:
    if value not in known:
        raise ValueError(f"SceneSpec.{key}={value!r}; expected one of {', '.join(known)}")


def _place(objects: list[ObjectSpec], rng: np.random.Generator, gap: float = 0.01) -> list[ObjectSpec]:
    """Give every object without a position a random (x, y) in TABLE_AREA whose footprint (the
    rectangle under the object at its yaw) keeps ``gap`` m from the others."""
    (x0, x1), (y0, y1) = TABLE_AREA
    placed = [_footprint(o, o.pos, gap) for o in objects if o.pos is not None]
    out = []
    for i, o in enumerate(objects):
        if o.pos is not None:
            out.append(replace(o, pos=(float(o.pos[0]), float(o.pos[1]))))
            continue
        for _ in range(200):
            p = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
            quad = _footprint(o, p, gap)
            inside = (
                quad[:, 0].min() >= x0
                and quad[:, 0].max() <= x1
                and quad[:, 1].min() >= y0
                and quad[:, 1].max() <= y1
            )
            if inside and not any(_overlap(quad, q) for q in placed):
                break
        else:
            raise ValueError(f"object {i} ({o.category}, {o.size}): no free place left in {TABLE_AREA} m")
        placed.append(quad)
        out.append(replace(o, pos=p))
    return out


def _footprint(o: ObjectSpec, pos, gap: float) -> np.ndarray:
    """Corners [4, 2] (m) of the object's rectangle on the table at ``pos``, grown by gap / 2."""
    lo, hi = get_category(o.category).extents(o.size)
    lo, hi = lo[:2] - gap / 2, hi[:2] + gap / 2
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    a = math.radians(o.yaw or 0.0)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return corners @ rot.T + np.asarray(pos, float)


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex polygons [K, 2] overlap (separating axis test)."""
    for poly in (a, b):
        for k in range(len(poly)):
            edge = poly[(k + 1) % len(poly)] - poly[k]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True
