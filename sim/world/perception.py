"""Camera geometry and what a camera sees: intrinsics K from fovy, the camera pose in the world,
projection of world points to pixels and back (depth -> point cloud), 2-D boxes from segmentation
and spatial relations between objects as a viewer sees them.

Camera frame convention (OpenCV): x right, y down, z forward along the viewing axis. MuJoCo's camera
frame is x right, y up, looking along -z; ``camera_pose`` converts. Pixel (u, v): u the column, v
the row from the top; pixel index i covers [i, i + 1), its centre is at i + 0.5.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])  # MuJoCo camera axes -> OpenCV camera axes


def intrinsics(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """The 3x3 pinhole matrix K of a MuJoCo camera with vertical field of view ``fovy_deg`` degrees
    rendering ``width`` x ``height`` pixels (square pixels, principal point at the image centre)."""
    f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def camera_intrinsics(model: mujoco.MjModel, camera: str | int, width: int, height: int) -> np.ndarray:
    """K of the named (or numbered) camera of ``model`` at the given image size (pixels)."""
    return intrinsics(float(model.cam_fovy[model.camera(camera).id]), width, height)


def camera_pose(model: mujoco.MjModel, data: mujoco.MjData, camera: str | int) -> np.ndarray:
    """4x4 world-from-camera transform (m) of the camera in OpenCV axes, from ``data`` (after
    mj_forward / mj_step)."""
    cam = model.camera(camera).id
    pose = np.eye(4)
    pose[:3, :3] = data.cam_xmat[cam].reshape(3, 3) @ _MJ_TO_CV
    pose[:3, 3] = data.cam_xpos[cam]
    return pose


def project(points: np.ndarray, K: np.ndarray, cam_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pixels [N, 2] continuous (u, v), depth [N] m along the viewing axis) of world ``points`` [N, 3] m."""
    pts = np.atleast_2d(np.asarray(points, float))
    cam = (pts - cam_pose[:3, 3]) @ cam_pose[:3, :3]  # world -> camera: R^T (p - t)
    z = cam[:, 2]
    uv = (cam @ K.T)[:, :2] / z[:, None]
    return uv, z


def depth_to_point_map(depth: np.ndarray, K: np.ndarray, cam_pose: np.ndarray) -> np.ndarray:
    """World point (m) behind every pixel [H, W, 3] of a z-depth image [H, W] (m)."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    z = depth.astype(np.float64)
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    cam = np.stack([x, y, z], axis=-1)
    return cam @ cam_pose[:3, :3].T + cam_pose[:3, 3]


def depth_to_points(
    depth: np.ndarray,
    K: np.ndarray,
    cam_pose: np.ndarray,
    mask: np.ndarray | None = None,
    max_depth: float = 10.0,
) -> np.ndarray:
    """World points [N, 3] (m) of the pixels of ``depth`` [H, W] (m) selected by ``mask`` [H, W] bool
    (all pixels when None), leaving out pixels at or beyond ``max_depth`` m (background)."""
    keep = depth < max_depth
    if mask is not None:
        keep &= np.asarray(mask, bool)
    return depth_to_point_map(depth, K, cam_pose)[keep]


def boxes_from_segmentation(
    seg: np.ndarray, ids: list[int] | None = None
) -> dict[int, tuple[int, int, int, int] | None]:
    """Pixel boxes [x1, y1, x2, y2] (x2, y2 exclusive) of each id in ``seg`` [H, W] (ids >= 0, all
    present ids when ``ids`` is None); None for an id with no pixel."""
    wanted = sorted(int(i) for i in np.unique(seg) if i >= 0) if ids is None else list(ids)
    boxes: dict[int, tuple[int, int, int, int] | None] = {}
    for i in wanted:
        rows, cols = np.nonzero(seg == i)
        boxes[i] = (
            None
            if rows.size == 0
            else (int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1)
        )
    return boxes


def pixel_counts(seg: np.ndarray, n_ids: int) -> np.ndarray:
    """Number of pixels of each id 0..n_ids-1 in ``seg`` (negative ids ignored)."""
    flat = seg[seg >= 0].ravel()
    return np.bincount(flat, minlength=n_ids)[:n_ids]


def view_axes(cam_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(right, forward): the camera's horizontal axes snapped to the nearest world axis (±x, ±y), so
    that the front camera's relations are the paper's frame (left = +y, behind = +x) although it
    looks about 38 deg to the right of +x, and a side camera gets its own left and right."""
    right = cam_pose[:3, 0].copy()
    right[2] = 0.0
    if np.linalg.norm(right) < 1e-9:
        right = np.array([0.0, -1.0, 0.0])
    k = int(np.argmax(np.abs(right[:2])))
    snapped = np.zeros(3)
    snapped[k] = math.copysign(1.0, right[k])
    forward = np.array([-snapped[1], snapped[0], 0.0])  # right turned 90 deg about +z: away from the viewer
    return snapped, forward


def spatial_relations(
    positions: np.ndarray,
    cam_pose: np.ndarray,
    supports: set[tuple[int, int]] = frozenset(),
    margin: float = 0.03,
) -> list[dict]:
    """Relations between objects at world ``positions`` [N, 3] (m) from a camera's point of view.

    "left of"/"right of" along the camera's right axis, "behind"/"in front of" along its viewing
    direction, both on the table and snapped to world axes (``view_axes``), each only when the
    objects differ by more than ``margin`` m on that axis; "on" for each (upper, lower) pair in
    ``supports`` (then no other relation for the pair). Every ordered pair is listed, so "A left of
    B" comes with "B right of A".
    """
    right, forward = view_axes(cam_pose)
    rels = []
    n = len(positions)
    for a in range(n):
        for b in range(n):
            if a == b:
                continue
            d = np.asarray(positions[a]) - np.asarray(positions[b])
            if (a, b) in supports:
                rels.append({"subject": a, "relation": "on", "object": b})
                continue
            if (b, a) in supports:
                continue
            side, depth = float(d @ right), float(d @ forward)
            if side < -margin:
                rels.append({"subject": a, "relation": "left of", "object": b})
            elif side > margin:
                rels.append({"subject": a, "relation": "right of", "object": b})
            if depth > margin:
                rels.append({"subject": a, "relation": "behind", "object": b})
            elif depth < -margin:
                rels.append({"subject": a, "relation": "in front of", "object": b})
    return rels


def support_pairs(
    model: mujoco.MjModel, data: mujoco.MjData, geom_object: np.ndarray
) -> set[tuple[int, int]]:
    """(upper, lower) object id pairs in contact through a roughly horizontal surface (normal within
    45 deg of vertical); ``geom_object`` maps geom id -> object id (-1 for non-objects)."""
    pairs = set()
    for c in data.contact[: data.ncon]:
        a, b = int(geom_object[c.geom1]), int(geom_object[c.geom2])
        nz = float(c.frame[2])  # contact normal, from geom1 towards geom2
        if a < 0 or b < 0 or a == b or abs(nz) < math.sqrt(0.5):
            continue
        pairs.add((b, a) if nz > 0 else (a, b))
    return pairs


def scene_graph(scene, camera: str = "front") -> dict:
    """The graph of a ``Scene`` (sim/world/scene.py) seen from ``camera``.

    ``{"seed", "table": {"color", "texture"}, "lighting", "objects": [{"id", "name", "category",
    "color", "size", "position" [x, y, z] m (bounding-box centre), "quat" [w, x, y, z], "box"
    [x1, y1, x2, y2] px or None, "visible" 0..1}], "fixtures": [{"name", "kind", "openness"}],
    "relations": [{"subject", "relation", "object"}]}``. ``visible`` is the object's pixels in the
    scene over its pixels when rendered alone from the same camera (0 when it is out of view).
    """
    model, data, renderer = scene.model, scene.data, scene.renderer
    seg = scene.segmentation(camera)
    n = len(scene.objects)
    counts = pixel_counts(seg, n)
    boxes = boxes_from_segmentation(seg, list(range(n)))
    objects = []
    for o in scene.objects:
        alone = int((renderer.segmentation(data, camera, only_geoms=list(o.geoms)) >= 0).sum())
        pos, quat = scene.object_pose(o.id)
        objects.append(
            {
                "id": o.id,
                "name": o.name,
                "category": o.category,
                "color": o.color,
                "size": o.size,
                "position": [round(float(x), 4) for x in pos],
                "quat": [round(float(x), 4) for x in quat],
                "box": list(boxes[o.id]) if boxes[o.id] else None,
                "visible": round(min(1.0, float(counts[o.id]) / alone), 3) if alone else 0.0,
            }
        )
    positions = np.array([o["position"] for o in objects]).reshape(-1, 3)
    relations = spatial_relations(
        positions, camera_pose(model, data, camera), support_pairs(model, data, scene.geom_object)
    )
    return {
        "seed": scene.spec.seed,
        "table": dict(scene.spec.table),
        "lighting": scene.spec.lighting,
        "objects": objects,
        "fixtures": [
            {"name": f.name, "kind": f.kind, "openness": round(f.openness(scene), 3)} for f in scene.fixtures
        ],
        "relations": relations,
    }
