"""Meshes generated in code for the object categories: solids of revolution, tori, and the rotations
that lay a part on its side. All lengths in metres; vertices are [N, 3] float, faces [M, 3] int."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Mesh = tuple[np.ndarray, np.ndarray]  # (vertices [N, 3] m, faces [M, 3] vertex indices)


def revolve(profile: Sequence[tuple[float, float]], segments: int = 16, closed: bool = False) -> Mesh:
    """The surface swept by turning ``profile`` [(r, z), ...] (m) about the z axis.

    The profile runs along the outline (e.g. bottom centre, outer wall, rim, inner wall, inner
    bottom); a point with r == 0 becomes one pole vertex. The result is closed when the profile
    starts and ends on the axis, or with ``closed`` (the last point joins the first: a ring). Faces
    wind so that normals point outwards for a profile that runs counter-clockwise in the (r, z)
    half plane.
    """
    if len(profile) < 2:
        raise ValueError(f"revolve: the profile needs at least 2 (r, z) points, got {len(profile)}")
    angles = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    verts: list[list[float]] = []
    rings: list[list[int]] = []  # vertex indices of each profile point (one index for a pole)
    for r, z in profile:
        if r <= 1e-9:
            rings.append([len(verts)] * segments)
            verts.append([0.0, 0.0, z])
        else:
            start = len(verts)
            verts.extend([r * math.cos(a), r * math.sin(a), z] for a in angles)
            rings.append(list(range(start, start + segments)))
    faces: list[list[int]] = []
    pairs = list(zip(rings[:-1], rings[1:], strict=True)) + ([(rings[-1], rings[0])] if closed else [])
    for lower, upper in pairs:
        for k in range(segments):
            a, b = lower[k], lower[(k + 1) % segments]
            c, d = upper[(k + 1) % segments], upper[k]
            if a != b:
                faces.append([a, b, c])
            if c != d:
                faces.append([a, c, d])
    return np.asarray(verts, float), np.asarray(faces, int)


def torus(major: float, minor: float, segments: int = 16, sides: int = 8) -> Mesh:
    """A torus about the z axis centred at the origin: ring radius ``major``, tube radius ``minor`` (m)."""
    verts = []
    for i in range(segments):
        u = 2.0 * math.pi * i / segments
        for j in range(sides):
            v = 2.0 * math.pi * j / sides
            r = major + minor * math.cos(v)
            verts.append([r * math.cos(u), r * math.sin(u), minor * math.sin(v)])
    faces = []
    for i in range(segments):
        for j in range(sides):
            a = i * sides + j
            b = ((i + 1) % segments) * sides + j
            c = ((i + 1) % segments) * sides + (j + 1) % sides
            d = i * sides + (j + 1) % sides
            faces += [[a, b, c], [a, c, d]]
    return np.asarray(verts, float), np.asarray(faces, int)


def cup_shell(r_bottom: float, r_top: float, height: float, wall: float, base: float) -> Mesh:
    """An open-topped vessel (mug, cup, glass): outer wall from ``r_bottom`` to ``r_top`` over
    ``height``, walls ``wall`` thick and a ``base`` thick bottom (m); bottom centre at the origin."""
    profile = [
        (0.0, 0.0),
        (r_bottom, 0.0),
        (r_top, height),
        (r_top - wall, height),
        (r_bottom - wall, base),
        (0.0, base),
    ]
    return revolve(profile)


def rotate(mesh: Mesh, rot: np.ndarray, offset: Sequence[float] = (0.0, 0.0, 0.0)) -> Mesh:
    """``mesh`` with its vertices rotated by the 3x3 ``rot`` and then moved by ``offset`` (m)."""
    verts, faces = mesh
    return verts @ np.asarray(rot, float).T + np.asarray(offset, float), faces


def rot_y(deg: float) -> np.ndarray:
    """Rotation matrix about y by ``deg`` degrees."""
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def quat_from_matrix(rot: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a 3x3 rotation matrix."""
    m = np.asarray(rot, float)
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2.0
    x = math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2.0
    y = math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2.0
    z = math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2.0
    x = math.copysign(x, m[2, 1] - m[1, 2])
    y = math.copysign(y, m[0, 2] - m[2, 0])
    z = math.copysign(z, m[1, 0] - m[0, 1])
    return (w, x, y, z)


def quat_z(deg: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a turn about z by ``deg`` degrees (the yaw of an object)."""
    a = math.radians(deg) / 2.0
    return (math.cos(a), 0.0, 0.0, math.sin(a))


def quat_axis(axis: Sequence[float]) -> tuple[float, float, float, float]:
    """Quaternion that turns the z axis onto ``axis`` (for cylinders and capsules lying down)."""
    v = np.asarray(axis, float)
    v = v / np.linalg.norm(v)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ v)
    if c < -0.999999:
        return (0.0, 1.0, 0.0, 0.0)
    cross = np.cross(z, v)
    q = np.array([1.0 + c, *cross])
    q /= np.linalg.norm(q)
    return tuple(float(x) for x in q)  # type: ignore[return-value]
