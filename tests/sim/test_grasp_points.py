"""Grasp targets from a box: segmentation, RANSAC table removal and the mean, on synthetic clouds."""

from __future__ import annotations

import numpy as np
import pytest

from ela.sim.prograsp.grasp_target import (
    GraspTargetConfig,
    depth_points,
    points_in_box,
    ransac_plane,
    target_from_box,
)

H = W = 80
PITCH = 0.005  # metres between neighbouring pixels' points
SLOPE = (0.05, -0.03)  # the table's dz/dx and dz/dy: tilted by about 3 and 2 degrees
OFFSET = 0.7  # table height at x = y = 0, metres
OBJECT = (30, 30, 50, 50)  # pixel box of the object: columns 30..49, rows 30..49
HEIGHT = 0.04  # the object's top face above the table, metres


def _true_plane() -> tuple[np.ndarray, float]:
    normal = np.array([-SLOPE[0], -SLOPE[1], 1.0])
    normal /= np.linalg.norm(normal)
    return normal, -normal[2] * OFFSET  # n · (0, 0, OFFSET) + d = 0


def _scene(seed: int = 0, noise: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """A point image of a tilted noisy table with a box-shaped object on it; and the object's points."""
    rng = np.random.default_rng(seed)
    v, u = np.indices((H, W), dtype=np.float64)
    x, y = (u - W / 2) * PITCH, (v - H / 2) * PITCH
    z = OFFSET + SLOPE[0] * x + SLOPE[1] * y + rng.normal(0.0, noise, size=(H, W))
    points = np.stack([x, y, z], axis=-1)
    normal, _ = _true_plane()
    x1, y1, x2, y2 = OBJECT
    points[y1:y2, x1:x2] += HEIGHT * normal  # the top face, lifted along the table normal
    return points, points[y1:y2, x1:x2].reshape(-1, 3)


def test_ransac_recovers_the_tilted_table():
    points, _ = _scene()
    cloud = points.reshape(-1, 3)
    normal, d, inliers = ransac_plane(cloud, threshold=0.005, iterations=200, rng=1)
    true_normal, true_d = _true_plane()
    assert np.degrees(np.arccos(min(1.0, normal @ true_normal))) < 0.5
    assert abs(d - true_d) < 0.002
    is_object = np.zeros((H, W), dtype=bool)
    is_object[OBJECT[1] : OBJECT[3], OBJECT[0] : OBJECT[2]] = True
    is_object = is_object.reshape(-1)
    assert not inliers[is_object].any()  # the object top is 4 cm off the plane
    assert inliers[~is_object].mean() > 0.99


def test_ransac_ignores_outliers_and_is_seeded():
    rng = np.random.default_rng(2)
    table = np.column_stack([rng.uniform(-0.3, 0.3, (400, 2)), rng.normal(0.0, 0.001, 400)])
    clutter = rng.uniform(-0.3, 0.3, (300, 3))
    cloud = np.vstack([table, clutter])
    normal, d, inliers = ransac_plane(cloud, rng=3)
    assert abs(normal @ np.array([0.0, 0.0, 1.0])) > 0.99999 and abs(d) < 0.0005
    assert inliers[:400].mean() > 0.99
    again = ransac_plane(cloud, rng=3)
    np.testing.assert_array_equal(again[2], inliers)


def test_target_is_the_object_centroid():
    points, object_points = _scene()
    target = target_from_box(points, [25, 25, 55, 55])  # the box holds table around the object
    assert np.linalg.norm(target - object_points.mean(axis=0)) < 0.003


def test_points_in_box_uses_pixel_centres():
    points = np.arange(4 * 5 * 3, dtype=np.float64).reshape(4, 5, 3)
    np.testing.assert_array_equal(points_in_box(points, [1, 1, 3, 2]), points[1:2, 1:3].reshape(-1, 3))
    # centres 1.5 and 2.5 are inside [1.2, 2.6); centre 0.5 is not
    np.testing.assert_array_equal(points_in_box(points, [1.2, 0, 2.6, 1]), points[0:1, 1:3].reshape(-1, 3))
    assert points_in_box(points, [-10, -10, 100, 100]).shape == (20, 3)  # clipped to the image
    assert points_in_box(points, [10, 10, 20, 20]).shape == (0, 3)
    points[0, 1] = np.nan
    assert points_in_box(points, [0, 0, 3, 1]).tolist() == [points[0, 0].tolist(), points[0, 2].tolist()]


def test_depth_to_points_and_the_depth_path():
    K = np.array([[100.0, 0.0, 40.0], [0.0, 100.0, 30.0], [0.0, 0.0, 1.0]])
    depth = np.full((60, 80), 0.8)  # a table 0.8 m in front of a camera looking straight at it
    depth[20:40, 30:50] = 0.75  # an object 5 cm proud of it
    depth[0, 0] = 0.0  # no reading
    pts = depth_points(depth, K)
    # pixel centres at index + 0.5: pixel (row 30, column 40) sits half a pixel past (cx, cy)
    np.testing.assert_allclose(pts[30, 40], [0.005 * 0.75, 0.005 * 0.75, 0.75])  # on the object
    np.testing.assert_allclose(pts[50, 60], [0.205 * 0.8, 0.205 * 0.8, 0.8])
    assert np.isnan(pts[0, 0]).all()
    expected = pts[20:40, 30:50].reshape(-1, 3).mean(axis=0)
    target = target_from_box(depth, [25, 15, 55, 45], K=K)
    np.testing.assert_allclose(target, expected, atol=1e-9)
    angle = np.radians(30.0)
    pose = np.eye(4)
    pose[:3, :3] = [[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]]
    pose[:3, 3] = [0.1, -0.2, 1.0]
    world = target_from_box(depth, [25, 15, 55, 45], K=K, pose=pose)
    np.testing.assert_allclose(world, pose[:3, :3] @ expected + pose[:3, 3], atol=1e-9)


def test_degenerate_inputs_raise_clear_errors():
    points, _ = _scene()
    with pytest.raises(ValueError, match="no valid points inside it"):
        target_from_box(points, [100, 100, 120, 120])
    with pytest.raises(ValueError, match="the box holds only table"):
        target_from_box(points, [0, 0, 20, 20])
    with pytest.raises(ValueError, match="x2 > x1"):
        target_from_box(points, [10, 10, 5, 20])
    with pytest.raises(ValueError, match="need at least 13"):
        target_from_box(points, [0, 0, 2, 2])
    with pytest.raises(ValueError, match="K: a depth image needs"):
        target_from_box(np.ones((4, 4)), [0, 0, 2, 2])
    with pytest.raises(ValueError, match="at least 3 points"):
        ransac_plane(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="collinear"):
        ransac_plane(np.outer(np.linspace(0, 1, 20), [1.0, 2.0, 3.0]))
    assert GraspTargetConfig().plane_threshold == 0.005
