"""Procedural tabletop scenes (§4.4.2 grasping scenes, §5.4 tabletop tasks, §3 dialogs about scenes).

A ``SceneSpec`` lists objects (category, colour, size, position, yaw), fixtures, the table's look,
the lighting and a seed; ``build_scene`` fills whatever the spec leaves open from the seed, builds
the MuJoCo model with ``mujoco.MjSpec``, lets the objects settle on the table and returns a
``Scene`` with its scene graph. The same spec and seed give the same model and the same pixels.

World frame (the paper's): x away from the viewer, y to the left, z up; the table top is z = 0 and
the arm's mount is the origin. Objects go in x 0.35..0.7 m, y -0.28..0.28 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ela.sim.world import fixtures as fx
from ela.sim.world import meshgen as mg
from ela.sim.world.objects import SIZE_SCALES, color_rgba, get_category
from ela.sim.world.perception import camera_intrinsics, camera_pose, scene_graph
from ela.sim.world.render import RenderConfig, Renderer
from ela.sim.world.scene_spec import (  # noqa: F401  (re-exported: the scene's public names live here too)
    ARM_BASE,
    CAMERA_JITTER,
    CAMERAS,
    LIGHTING,
    TABLE_AREA,
    TABLE_CENTRE,
    TABLE_COLORS,
    TABLE_HALF,
    TABLE_TEXTURES,
    TABLE_TOP_Z,
    ObjectSpec,
    SceneSpec,
    random_scene_spec,
    resolve_spec,
)


@dataclass(frozen=True)
class SceneObject:
    """An object in a compiled scene."""

    id: int  # index in SceneSpec.objects
    category: str
    color: str
    size: str
    body: int  # MuJoCo body id
    geoms: tuple[int, ...]  # MuJoCo geom ids

    @property
    def name(self) -> str:
        """``"red mug"``: colour and category in words."""
        return f"{self.color} {self.category.replace('_', ' ')}"


class Scene:
    """A compiled scene: model, data, its resolved spec, objects and fixtures, and a renderer."""

    def __init__(self, spec: SceneSpec, model, data, objects, fixtures, image_size: int, with_arm: bool):
        self.spec, self.model, self.data = spec, model, data
        self.objects: list[SceneObject] = objects
        self.fixtures: list[fx.Fixture] = fixtures
        self.image_size, self.with_arm = image_size, with_arm
        self.geom_object = np.full(model.ngeom, -1, np.int32)  # geom id -> object id (-1: not an object)
        for o in objects:
            self.geom_object[list(o.geoms)] = o.id
        object_bodies = {o.body for o in objects}
        held = [j for j in range(model.njnt) if model.jnt_bodyid[j] not in object_bodies]  # arm, fixtures
        self._held_qpos = np.array([a for j in held for a in _qpos_range(model, j)], int)
        self._held_qvel = np.array([a for j in held for a in _dof_range(model, j)], int)
        self._renderer: Renderer | None = None

    def object_body(self, obj_id: int) -> int:
        """MuJoCo body id of object ``obj_id``."""
        return self.objects[self._check_id(obj_id)].body

    def object_pose(self, obj_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(centre [3] m, quaternion [4] w x y z) of object ``obj_id`` in the world; the centre is
        that of its bounding box (the body's origin is its bottom centre, ``data.xpos``)."""
        body = self.object_body(obj_id)
        return self.data.xipos[body].copy(), self.data.xquat[body].copy()

    def _check_id(self, obj_id: int) -> int:
        if not 0 <= obj_id < len(self.objects):
            raise IndexError(f"object id {obj_id} out of range: the scene has {len(self.objects)} objects")
        return obj_id

    def fixture(self, name: str) -> fx.Fixture:
        """The fixture named ``name`` (its kind); an unknown name lists the scene's fixtures."""
        for f in self.fixtures:
            if f.name == name:
                return f
        raise KeyError(f"no fixture {name!r} in the scene; it has {[f.name for f in self.fixtures]}")

    def settle(self, steps: int = 300, hold: bool = True) -> None:
        """Step physics ``steps`` times (timestep model.opt.timestep s); with ``hold`` every joint that
        is not an object's (arm, fixtures) is kept where it is, so only the objects move."""
        q, v = self.data.qpos[self._held_qpos].copy(), self.data.qvel[self._held_qvel].copy()
        for _ in range(steps):
            mujoco.mj_step(self.model, self.data)
            if hold:
                self.data.qpos[self._held_qpos], self.data.qvel[self._held_qvel] = q, v
        mujoco.mj_forward(self.model, self.data)

    @property
    def renderer(self) -> Renderer:
        """The scene's renderer (image_size x image_size, fast settings), made on first use."""
        if self._renderer is None:
            self._renderer = Renderer(self.model, self.image_size, self.image_size, RenderConfig())
        return self._renderer

    def render(self, camera: str = "front", depth: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """(rgb [H, W, 3] uint8, depth [H, W] m or None) from ``camera``."""
        return self.renderer.render(self.data, camera, depth)

    def segmentation(self, camera: str = "front") -> np.ndarray:
        """Object id per pixel [H, W] int32 (-1: table, arm, fixtures, background) from ``camera``."""
        geoms = self.renderer.segmentation(self.data, camera)
        return np.where(geoms >= 0, self.geom_object[np.maximum(geoms, 0)], -1)

    def intrinsics(self, camera: str = "front") -> np.ndarray:
        """3x3 pinhole matrix K (pixels) of ``camera`` at the scene's image size."""
        return camera_intrinsics(self.model, camera, self.image_size, self.image_size)

    def camera_pose(self, camera: str = "front") -> np.ndarray:
        """4x4 world-from-camera transform (m, OpenCV axes: x right, y down, z forward) of ``camera``."""
        return camera_pose(self.model, self.data, camera)

    def graph(self, camera: str = "front") -> dict:
        """The scene graph seen from ``camera`` (layout: ``perception.scene_graph``)."""
        return scene_graph(self, camera)

    def close(self) -> None:
        """Free the renderer's GL resources."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _qpos_range(model, j: int) -> range:
    n = {0: 7, 1: 4}.get(int(model.jnt_type[j]), 1)  # free, ball, else hinge/slide
    return range(int(model.jnt_qposadr[j]), int(model.jnt_qposadr[j]) + n)


def _dof_range(model, j: int) -> range:
    n = {0: 6, 1: 3}.get(int(model.jnt_type[j]), 1)
    return range(int(model.jnt_dofadr[j]), int(model.jnt_dofadr[j]) + n)


def build_scene(
    spec: SceneSpec, with_arm: bool = True, image_size: int = 128, settle_steps: int = 300
) -> Scene:
    """Build, compile and settle ``spec`` (None fields resolved from its seed); ``image_size`` pixels
    square for the scene's renderer; ``settle_steps`` physics steps (2 ms each) to let objects rest."""
    spec = resolve_spec(spec)
    rng = np.random.default_rng([spec.seed, 3])
    mj = mujoco.MjSpec()
    mj.modelname = f"scene_{spec.seed}"
    mj.option.timestep = 0.002
    mj.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    mj.stat.extent = 2.0  # m, fixes the depth clip planes (znear, zfar scale with it)
    mj.stat.center = [0.5, 0.0, 0.0]
    mj.visual.map.znear = 0.01  # x extent: 2 cm near plane
    mj.visual.map.zfar = 5.0  # x extent: 10 m far plane
    _add_room(mj, spec, rng)
    tops: list = []  # (x, y) m, footprint m, top height m of the objects added so far
    bodies = [_add_object(mj, i, o, tops) for i, o in enumerate(spec.objects)]
    fixtures = [fx.add_fixture(mj, kind, kind, TABLE_TOP_Z) for kind in spec.fixtures]
    if with_arm:
        from ela.sim.world.arm import attach_arm

        attach_arm(mj, pos=ARM_BASE, prefix="arm/")
    try:
        model = mj.compile()
    except Exception as e:
        raise ValueError(f"scene seed={spec.seed}: MuJoCo could not compile the scene: {e}") from e
    data = mujoco.MjData(model)
    if with_arm:
        _arm_home(model, data)
    mujoco.mj_forward(model, data)
    objects = []
    for i, (o, name) in enumerate(zip(spec.objects, bodies, strict=True)):
        body = model.body(name).id
        geoms = tuple(int(g) for g in np.nonzero(model.geom_bodyid == body)[0])
        objects.append(SceneObject(i, o.category, o.color, o.size, body, geoms))
    scene = Scene(spec, model, data, objects, fixtures, image_size, with_arm)
    scene.settle(settle_steps)
    return scene


def _arm_home(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Put the arm at its home pose (joints and position targets) if the arm module offers one."""
    from ela.sim.world import arm

    q = arm.home_q()
    for name, value in zip(arm.ARM_JOINTS, q, strict=True):
        data.qpos[model.jnt_qposadr[model.joint(f"arm/{name}").id]] = value
    for a in range(model.nu):
        j = model.actuator_trnid[a, 0]
        if (
            model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
            and model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        ):
            data.ctrl[a] = data.qpos[model.jnt_qposadr[j]]


def _look_at(pos, target) -> tuple[float, ...]:
    """Quaternion of a MuJoCo camera at ``pos`` looking at ``target`` (m) with the world z up."""
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-6:  # looking straight down: the image's up is world +x
        right = np.cross(fwd, [1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return mg.quat_from_matrix(np.stack([right, up, -fwd], axis=1))


def _add_room(mj: mujoco.MjSpec, spec: SceneSpec, rng: np.random.Generator) -> None:
    """Floor, table, lights and cameras."""
    ambient, diffuse, colour, direction = LIGHTING[spec.lighting]
    mj.visual.headlight.ambient, mj.visual.headlight.diffuse = [ambient] * 3, [diffuse] * 3
    mj.worldbody.add_light(
        name="key",
        pos=[0.5, 0.0, 1.5],
        dir=list(direction),
        diffuse=list(colour),
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
    )
    mj.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3, 3, 0.1],
        pos=[0, 0, TABLE_TOP_Z - 0.75],
        rgba=[0.35, 0.33, 0.3, 1],
    )
    _add_table_material(mj, spec.table, rng)
    hx, hy, hz = TABLE_HALF
    mj.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hx, hy, hz],
        pos=[*TABLE_CENTRE, TABLE_TOP_Z - hz],
        material="table",
    )
    for name, (pos, target, fovy) in CAMERAS.items():
        pos, target = np.asarray(pos, float), np.asarray(target, float)
        if name == "front" and spec.camera_jitter:
            pos = pos + rng.normal(0.0, CAMERA_JITTER[0], 3)
            turn = rng.normal(0.0, math.radians(CAMERA_JITTER[1]), 3)  # rad, small angle: a shift of the aim
            target = target + turn * np.linalg.norm(target - pos)
        mj.worldbody.add_camera(name=name, pos=list(pos), quat=list(_look_at(pos, target)), fovy=fovy)


def _add_table_material(mj: mujoco.MjSpec, table: dict, rng: np.random.Generator) -> None:
    rgb = np.asarray(color_rgba(table["color"])[:3])
    material = mj.add_material(name="table", rgba=[1, 1, 1, 1], specular=0.1, shininess=0.1)
    if table["texture"] == "plain":
        material.rgba = [*rgb, 1.0]
        return
    size = 64
    if table["texture"] == "checker":
        ii, jj = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
        shade = np.where(((ii // 8) + (jj // 8)) % 2 == 0, 1.0, 0.7)
    else:  # wood: rings along one axis, wavy, with seeded grain noise
        ii, jj = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
        phase = rng.uniform(0, 2 * math.pi)
        rings = np.sin(jj / size * 2 * math.pi * 6 + 1.5 * np.sin(ii / size * 2 * math.pi + phase))
        shade = 0.8 + 0.12 * rings + 0.05 * rng.standard_normal((size, size))
    img = np.clip(shade[..., None] * rgb * 255.0, 0, 255).astype(np.uint8)
    texture = mj.add_texture(
        name="table", type=mujoco.mjtTexture.mjTEXTURE_2D, width=size, height=size, nchannel=3
    )
    texture.data = img.tobytes()
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "table"
    material.texrepeat = [3, 3]


def _add_object(mj: mujoco.MjSpec, i: int, o: ObjectSpec, tops: list) -> str:
    """Add object ``i`` as a free body resting on the table (or on the object below it); its body name."""
    cat = get_category(o.category)
    lo, hi = cat.extents(o.size)
    scale = SIZE_SCALES[o.size]
    below = [top for p, r, top in tops if math.dist(p, o.pos) < r]  # stack on the highest object there
    z = TABLE_TOP_Z + max(below, default=0.0) - lo[2] + 0.002
    name = f"obj{i}"
    body = mj.worldbody.add_body(name=name, pos=[o.pos[0], o.pos[1], z], quat=list(mg.quat_z(o.yaw)))
    body.add_freejoint(name=f"{name}/free")
    half = (hi - lo) / 2.0
    mass = cat.mass * scale**3
    body.mass, body.ipos = mass, list((hi + lo) / 2.0)
    body.inertia = [
        mass / 3 * (half[1] ** 2 + half[2] ** 2),
        mass / 3 * (half[0] ** 2 + half[2] ** 2),
        mass / 3 * (half[0] ** 2 + half[1] ** 2),
    ]
    body.explicitinertial = True
    for k, part in enumerate(cat.parts(o.size)):
        rgba = list(color_rgba(part.color or o.color))
        geom = body.add_geom(name=f"{name}/g{k}", pos=list(part.pos), quat=list(part.quat), rgba=rgba)
        geom.friction = [cat.friction, 0.005, 0.0001]
        geom.condim = 4
        if part.kind == "mesh":
            mesh = mj.add_mesh(name=f"{name}/m{k}")
            mesh.uservert = part.mesh[0].ravel().tolist()
            mesh.userface = part.mesh[1].ravel().tolist()
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
            geom.type, geom.meshname = mujoco.mjtGeom.mjGEOM_MESH, mesh.name
        else:
            geom.type = getattr(mujoco.mjtGeom, f"mjGEOM_{part.kind.upper()}")
            geom.size = list(part.size) + [0.0] * (3 - len(part.size))
    tops.append((o.pos, cat.footprint(o.size), z + hi[2] - TABLE_TOP_Z))
    return name
