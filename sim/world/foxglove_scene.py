"""A MuJoCo scene as Foxglove's well-known messages, for the 3D and Image panels.

- ``scene_update``: one ``SceneEntity`` per body, frame-locked to the body's frame, holding its visible
  geoms as primitives (box -> cube, sphere/ellipsoid -> sphere, cylinder, capsule -> cylinder and two
  spheres, plane -> a thin cube, mesh -> a triangle list) in their colours; sent once per episode.
- ``frame_transforms``: world -> every body (MuJoCo's ``xpos``/``xquat``) and world -> each camera's
  optical frame ``camera/<name>`` (OpenCV axes, as Foxglove's cameras use); sent every step.
- ``camera_calibrations``: a ``CameraCalibration`` per camera (pinhole K from its fovy, no distortion).
- ``joint_states``: positions and velocities of the named hinge and slide joints.

Frames: ``world`` is MuJoCo's world; a body's frame is its name (``arm/wrist_3_link``, ``obj0``).
"""

from __future__ import annotations

import mujoco
import numpy as np
from foxglove import messages as fm

from ela.sim.world.perception import camera_intrinsics, camera_pose

WORLD = "world"
_PLANE_HALF = 5.0  # m, half size of a plane MuJoCo declares infinite (size 0)
_G = mujoco.mjtGeom
_MOVING_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


def frame_id(model: mujoco.MjModel, body: int) -> str:
    """The Foxglove frame of body ``body``: its name (``world`` for body 0, ``body<i>`` when unnamed)."""
    return WORLD if body == 0 else (model.body(body).name or f"body{body}")


def camera_frame(name: str) -> str:
    """The optical frame (x right, y down, z forward) of the camera ``name``: ``camera/<name>``."""
    return f"camera/{name}"


def _stamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(int(ns) // 10**9, int(ns) % 10**9)


def _quat(wxyz) -> fm.Quaternion:
    w, x, y, z = (float(v) for v in wxyz)
    return fm.Quaternion(x=x, y=y, z=z, w=w)


def _vec(xyz) -> fm.Vector3:
    x, y, z = (float(v) for v in xyz)
    return fm.Vector3(x=x, y=y, z=z)


def _pose(pos, wxyz) -> fm.Pose:
    return fm.Pose(position=_vec(pos), orientation=_quat(wxyz))


def _matrix_quat(rot: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot, dtype=float).ravel())
    return quat


def frame_transforms(
    model: mujoco.MjModel, data: mujoco.MjData, stamp_ns: int, cameras: bool = True
) -> fm.FrameTransforms:
    """world -> body (m, from ``data`` after mj_forward or mj_step) for every body, and world -> the
    optical frame of every camera when ``cameras``; timestamps ``stamp_ns`` ns."""
    stamp = _stamp(stamp_ns)
    transforms = [
        fm.FrameTransform(
            timestamp=stamp,
            parent_frame_id=WORLD,
            child_frame_id=frame_id(model, b),
            translation=_vec(data.xpos[b]),
            rotation=_quat(data.xquat[b]),
        )
        for b in range(1, model.nbody)
    ]
    for c in range(model.ncam if cameras else 0):
        pose = camera_pose(model, data, c)
        transforms.append(
            fm.FrameTransform(
                timestamp=stamp,
                parent_frame_id=WORLD,
                child_frame_id=camera_frame(model.camera(c).name),
                translation=_vec(pose[:3, 3]),
                rotation=_quat(_matrix_quat(pose[:3, :3])),
            )
        )
    return fm.FrameTransforms(transforms=transforms)


def _color(model: mujoco.MjModel, g: int) -> fm.Color:
    mat = int(model.geom_matid[g])
    r, gr, b, a = (float(v) for v in (model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]))
    return fm.Color(r=r, g=gr, b=b, a=a)


def _add_geom(model: mujoco.MjModel, g: int, prims: dict[str, list]) -> None:
    """Append the primitives of geom ``g`` (in its body's frame) to ``prims`` by kind."""
    kind, size, color = int(model.geom_type[g]), model.geom_size[g], _color(model, g)
    pos, quat = model.geom_pos[g], model.geom_quat[g]
    pose = _pose(pos, quat)
    if kind == _G.mjGEOM_BOX:
        prims["cubes"].append(fm.CubePrimitive(pose=pose, size=_vec(2 * size), color=color))
    elif kind == _G.mjGEOM_PLANE:
        half = [s if s > 0 else _PLANE_HALF for s in size[:2]]
        prims["cubes"].append(
            fm.CubePrimitive(pose=pose, size=_vec([*(2 * np.array(half)), 1e-3]), color=color)
        )
    elif kind in (_G.mjGEOM_SPHERE, _G.mjGEOM_ELLIPSOID):
        diameter = 2 * (size[[0, 0, 0]] if kind == _G.mjGEOM_SPHERE else size)
        prims["spheres"].append(fm.SpherePrimitive(pose=pose, size=_vec(diameter), color=color))
    elif kind in (_G.mjGEOM_CYLINDER, _G.mjGEOM_CAPSULE):
        r, h = float(size[0]), float(size[1])
        prims["cylinders"].append(
            fm.CylinderPrimitive(pose=pose, size=_vec([2 * r, 2 * r, 2 * h]), color=color)
        )
        for sign in (-1.0, 1.0) if kind == _G.mjGEOM_CAPSULE else ():
            end = np.zeros(3)
            mujoco.mju_rotVecQuat(end, np.array([0.0, 0.0, sign * h]), quat)
            cap = _pose(pos + end, quat)
            prims["spheres"].append(fm.SpherePrimitive(pose=cap, size=_vec([2 * r] * 3), color=color))
    elif kind == _G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        f0, nf = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
        points = [fm.Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in model.mesh_vert[v0 : v0 + nv]]
        indices = [int(i) for i in model.mesh_face[f0 : f0 + nf].ravel()]
        prims["triangles"].append(
            fm.TriangleListPrimitive(pose=pose, points=points, color=color, indices=indices)
        )  # hfield and sdf geoms are left out: no scene uses them


def scene_update(
    model: mujoco.MjModel, stamp_ns: int, labels: dict[int, str] | None = None, max_group: int = 2
) -> fm.SceneUpdate:
    """Every entity removed, then one per body with visible geoms (``geom_group`` <= ``max_group``,
    MuJoCo's default visible groups), frame-locked to the body's frame; ``labels`` (body id -> text,
    e.g. "red mug") go in the entity's metadata as ``label``."""
    stamp, labels = _stamp(stamp_ns), labels or {}
    entities = []
    for b in range(model.nbody):
        prims: dict[str, list] = {"cubes": [], "spheres": [], "cylinders": [], "triangles": []}
        for g in np.nonzero(model.geom_bodyid == b)[0]:
            if model.geom_group[g] <= max_group and model.geom_rgba[g][3] > 0:
                _add_geom(model, int(g), prims)
        if not any(prims.values()):
            continue
        name = frame_id(model, b)
        meta = [fm.KeyValuePair(key="body", value=name)]
        if b in labels:
            meta.append(fm.KeyValuePair(key="label", value=labels[b]))
        entities.append(
            fm.SceneEntity(timestamp=stamp, frame_id=name, id=name, frame_locked=True, metadata=meta, **prims)
        )
    deletion = fm.SceneEntityDeletion(timestamp=stamp, type=fm.SceneEntityDeletionType.All)
    return fm.SceneUpdate(deletions=[deletion], entities=entities)


def camera_calibrations(
    model: mujoco.MjModel, width: int, height: int, stamp_ns: int
) -> dict[str, fm.CameraCalibration]:
    """Camera name -> its ``CameraCalibration`` at ``width`` x ``height`` px in ``camera/<name>``: K
    (px) from the camera's fovy, R the identity, P = [K | 0], no distortion."""
    out = {}
    for c in range(model.ncam):
        name = model.camera(c).name
        K = camera_intrinsics(model, c, width, height)
        out[name] = fm.CameraCalibration(
            timestamp=_stamp(stamp_ns),
            frame_id=camera_frame(name),
            width=int(width),
            height=int(height),
            distortion_model="plumb_bob",
            D=[0.0] * 5,
            K=[float(v) for v in K.ravel()],
            R=[float(v) for v in np.eye(3).ravel()],
            P=[float(v) for v in np.hstack([K, np.zeros((3, 1))]).ravel()],
        )
    return out


def joint_states(model: mujoco.MjModel, data: mujoco.MjData, stamp_ns: int) -> fm.JointStates:
    """Position (rad or m) and velocity (rad/s or m/s) of every hinge and slide joint, by its name."""
    joints = []
    for j in range(model.njnt):
        if int(model.jnt_type[j]) not in _MOVING_JOINTS:
            continue
        joints.append(
            fm.JointState(
                name=model.joint(j).name,
                position=float(data.qpos[model.jnt_qposadr[j]]),
                velocity=float(data.qvel[model.jnt_dofadr[j]]),
            )
        )
    return fm.JointStates(timestamp=_stamp(stamp_ns), joints=joints)
