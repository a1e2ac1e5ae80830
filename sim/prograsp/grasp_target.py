"""PROGrasp's object-grasping target (§4.3.3, "Object Grasping"): the 3-D point to grasp from a box.

OG matches the 2-D region r̂ to the point cloud of the same resolution, segments the points inside
the region, removes the table plane with RANSAC, and averages the remaining points:

    points_in_box -> ransac_plane -> drop the plane's inliers -> mean of the rest.

Conventions. A point image ``points_hw3`` is ``[H, W, 3]`` in metres, pixel (row v, column u) holding
the point seen there; NaN or inf marks a pixel without a point. Boxes are ``[x1, y1, x2, y2]`` in
pixels, x along columns, y along rows; pixel (v, u) is inside when its centre (u + ½, v + ½) lies in
[x1, x2) × [y1, y2), so an integer box selects ``points[y1:y2, x1:x2]``. Depth images are metres
along the optical axis (0, NaN or inf = no reading) back-projected as ``ela.sim.world.perception`` does
(OpenCV axes: x right, y down, z forward); ``pose`` is the 4 × 4 camera-to-world transform of that
camera frame (``perception.camera_pose``). A plane is n · p + d = 0 with ‖n‖ = 1, d in metres.
The math is numpy only; the depth path imports ``ela.sim.world.perception`` when used.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ela.platform.checks import above, at_least


@dataclass
class GraspTargetConfig:
    """How OG turns a box and a point cloud into a 3-D target."""

    # metres: a point this close to the table plane is a plane inlier
    plane_threshold: float = above(0, default=0.005)
    ransac_iterations: int = at_least(1, default=200)  # plane hypotheses RANSAC tries
    # fewer off-plane points than this is an error (nothing to grasp)
    min_object_points: int = at_least(1, default=10)
    seed: int = at_least(0, default=0)  # seed of RANSAC's sampling


def depth_points(depth: np.ndarray, K: np.ndarray, pose: np.ndarray | None = None) -> np.ndarray:
    """Back-project a depth image to an ``[H, W, 3]`` point image (metres; NaN where no reading).

    Uses :func:`ela.sim.world.perception.depth_to_point_map` (pixel centres at index + ½, OpenCV axes).

    Args:
        depth: ``[H, W]`` depth along the optical axis, metres; 0, NaN or inf = no reading.
        K: ``[3, 3]`` intrinsics (fx, fy, cx, cy in pixels).
        pose: optional ``[4, 4]`` camera-to-world transform; None leaves points in the camera frame.
    """
    from ela.sim.world.perception import depth_to_point_map  # imported here: it pulls in mujoco

    depth = np.asarray(depth, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected an [H, W] image in metres, got shape {list(depth.shape)}")
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K: expected [3, 3] intrinsics with fx, fy > 0, got {K.tolist()}")
    pose = np.eye(4) if pose is None else np.asarray(pose, dtype=np.float64)
    if pose.shape != (4, 4):
        raise ValueError(f"pose: expected a [4, 4] camera-to-world transform, got shape {list(pose.shape)}")
    valid = np.isfinite(depth) & (depth > 0)
    return depth_to_point_map(np.where(valid, depth, np.nan), K, pose)


def _check_box(box: Any) -> np.ndarray:
    b = np.asarray(box, dtype=np.float64).reshape(-1)
    if b.shape != (4,) or not np.all(np.isfinite(b)) or b[2] <= b[0] or b[3] <= b[1]:
        raise ValueError(
            f"box: expected [x1, y1, x2, y2] pixels with x2 > x1 and y2 > y1, got {np.asarray(box).tolist()}"
        )
    return b


def points_in_box(points_hw3: np.ndarray, box: Any) -> np.ndarray:
    """The valid points ``[K, 3]`` of a point image whose pixel centres lie inside ``box``.

    Pixels of NaN or inf points are dropped; parts of the box outside the image select nothing.
    """
    points = np.asarray(points_hw3, dtype=np.float64)
    if points.ndim != 3 or points.shape[2] != 3:
        raise ValueError(f"points_hw3: expected an [H, W, 3] point image, got shape {list(points.shape)}")
    x1, y1, x2, y2 = _check_box(box)
    h, w = points.shape[:2]
    # Pixel u is inside when x1 <= u + 0.5 < x2, i.e. ceil(x1 - 0.5) <= u < ceil(x2 - 0.5).
    u0, u1 = (int(np.clip(np.ceil(c - 0.5), 0, w)) for c in (x1, x2))
    v0, v1 = (int(np.clip(np.ceil(c - 0.5), 0, h)) for c in (y1, y2))
    region = points[v0:v1, u0:u1].reshape(-1, 3)
    return region[np.all(np.isfinite(region), axis=1)]


def _planes_from_triples(triples: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normals ``[I, 3]``, offsets ``[I]`` and a validity mask of planes through point triples."""
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    valid = norms > 1e-12
    normals = normals / np.where(valid, norms, 1.0)[:, None]
    return normals, -np.einsum("ij,ij->i", normals, triples[:, 0]), valid


def _refit(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through points: the normal is the direction of least variance."""
    centroid = points.mean(axis=0)
    normal = np.linalg.svd(points - centroid, full_matrices=False)[2][-1]
    return normal, float(-normal @ centroid)


def ransac_plane(
    points: np.ndarray,
    threshold: float = 0.005,
    iterations: int = 200,
    rng: np.random.Generator | int = 0,
) -> tuple[np.ndarray, float, np.ndarray]:
    """The dominant plane of a point set by RANSAC, refined by least squares on its inliers.

    Each iteration fits a plane through 3 random points and counts the points within ``threshold``;
    the plane with the most inliers is refit to them by least squares (SVD) and the inliers are
    recounted against the refit plane.

    Args:
        points: ``[K, 3]`` points in metres, K >= 3.
        threshold: inlier distance to the plane, metres.
        iterations: plane hypotheses to try.
        rng: a numpy Generator or a seed.

    Returns:
        ``(normal [3], d, inliers [K] bool)`` with normal · p + d = 0, ‖normal‖ = 1, and the normal's
        sign chosen so that its largest-magnitude component is positive (a stable orientation).
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise ValueError(f"points: expected finite [K, 3] points in metres, got shape {list(pts.shape)}")
    if pts.shape[0] < 3:
        raise ValueError(f"points: a plane needs at least 3 points, got {pts.shape[0]}")
    if threshold <= 0 or iterations < 1:
        raise ValueError(
            f"threshold/iterations: expected > 0 metres and >= 1, got {threshold!r} and {iterations!r}"
        )
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    picks = rng.integers(0, pts.shape[0], size=(iterations, 3))  # a repeated index makes an invalid triple
    normals, offsets, valid = _planes_from_triples(pts[picks])
    if not np.any(valid):
        raise ValueError(
            f"points: all {iterations} sampled triples of the {pts.shape[0]} points are collinear"
        )
    best_count, best = -1, 0
    for start in range(0, iterations, 32):  # chunks bound the [hypotheses, K] distance matrix
        dist = np.abs(pts @ normals[start : start + 32].T + offsets[start : start + 32])
        counts = np.where(valid[start : start + 32], (dist <= threshold).sum(axis=0), -1)
        if counts.max() > best_count:
            best_count, best = int(counts.max()), start + int(np.argmax(counts))
    inliers = np.abs(pts @ normals[best] + offsets[best]) <= threshold
    # The 3-point hypothesis carries the noise of its 3 points; the least-squares fit to all of its
    # inliers does not. Inliers are recounted against the refined plane.
    normal, d = _refit(pts[inliers])
    inliers = np.abs(pts @ normal + d) <= threshold
    if normal[np.argmax(np.abs(normal))] < 0:
        normal, d = -normal, -d
    return normal, float(d), inliers


def target_from_box(
    points_or_depth: np.ndarray,
    box: Any,
    K: np.ndarray | None = None,
    pose: np.ndarray | None = None,
    config: GraspTargetConfig | None = None,
) -> np.ndarray:
    """The 3-D grasp target of the object in ``box``: the mean of the box's points off the table plane.

    Args:
        points_or_depth: an ``[H, W, 3]`` point image (metres), or an ``[H, W]`` depth image with ``K``.
        box: ``[x1, y1, x2, y2]`` pixels, r̂ from pragmatic inference.
        K: ``[3, 3]`` OpenCV intrinsics, required with a depth image.
        pose: ``[4, 4]`` camera-to-world transform for a depth image; None = camera frame.
        config: RANSAC threshold, iterations, seed and the minimum object points.

    Returns:
        ``[3]`` target in metres, in the frame of the points (world with ``pose``, else camera).
    """
    config = config or GraspTargetConfig()
    data = np.asarray(points_or_depth, dtype=np.float64)
    if data.ndim == 2:
        if K is None:
            raise ValueError("K: a depth image needs the [3, 3] camera intrinsics")
        data = depth_points(data, K, pose)
    segmented = points_in_box(data, box)
    where = f"box {np.asarray(box).tolist()}"
    if segmented.shape[0] == 0:
        raise ValueError(f"{where}: no valid points inside it (image {data.shape[1]}x{data.shape[0]})")
    need = 3 + config.min_object_points
    if segmented.shape[0] < need:
        raise ValueError(
            f"{where}: {segmented.shape[0]} valid points, need at least {need} to remove a plane and keep "
            f"{config.min_object_points} object points"
        )
    _, _, on_plane = ransac_plane(segmented, config.plane_threshold, config.ransac_iterations, config.seed)
    rest = segmented[~on_plane]
    if rest.shape[0] < config.min_object_points:
        raise ValueError(
            f"{where}: {rest.shape[0]} of {segmented.shape[0]} points lie off the plane (threshold "
            f"{config.plane_threshold} m), need {config.min_object_points}: the box holds only table"
        )
    return rest.mean(axis=0)
