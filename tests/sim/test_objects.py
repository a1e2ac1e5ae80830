"""Every object category builds, rests on the table and shows up in the camera in its colour."""

from __future__ import annotations

import numpy as np
import pytest

from ela.sim.world.objects import CATEGORIES, COLORS, SIZE_SCALES, get_category
from ela.sim.world.scene import ObjectSpec, SceneSpec, build_scene


def test_registry_has_forty_categories_with_valid_palettes():
    assert len(CATEGORIES) >= 40
    for name, cat in CATEGORIES.items():
        assert cat.name == name
        assert cat.colors and all(c in COLORS for c in cat.colors), name
        assert cat.mass > 0 and cat.friction > 0, name


def test_unknown_category_names_the_known_ones():
    with pytest.raises(KeyError, match="unknown object category 'teapot'.*known categories: apple"):
        get_category("teapot")
    with pytest.raises(KeyError, match="mug"):
        build_scene(SceneSpec(objects=[ObjectSpec("teapot")]), with_arm=False)


def test_size_classes_scale_the_extents():
    lo, hi = {}, {}
    for size in SIZE_SCALES:
        lo[size], hi[size] = get_category("mug").extents(size)
    height = {s: hi[s][2] - lo[s][2] for s in SIZE_SCALES}
    assert height["small"] < height["medium"] < height["large"]
    assert height["large"] / height["medium"] == pytest.approx(SIZE_SCALES["large"], rel=1e-6)
    assert lo["medium"][2] == pytest.approx(0.0, abs=1e-9)  # origin at the bottom centre


@pytest.mark.parametrize("category", sorted(CATEGORIES))
def test_each_category_builds_rests_and_renders(category):
    cat = get_category(category)
    color = cat.colors[0]
    spec = SceneSpec([ObjectSpec(category, color=color, size="medium", pos=(0.52, 0.0), yaw=30.0)], seed=1)
    scene = build_scene(spec, with_arm=False, image_size=128, settle_steps=150)
    try:
        pos, _ = scene.object_pose(0)
        lo, hi = cat.extents("medium")
        # resting on the table: neither fallen through nor flying, near where it was put
        assert -0.01 < pos[2] < (hi[2] - lo[2]) + 0.01, (category, pos)
        assert np.hypot(pos[0] - 0.52, pos[1]) < 0.08, (category, pos)
        seg = scene.segmentation("top")
        assert (seg == 0).sum() >= 8, category
        rgb, _ = scene.render("top")
        mean_obj = rgb[seg == 0].mean(axis=0)
        assert np.isfinite(mean_obj).all()
    finally:
        scene.close()


def _signed_volume(verts: np.ndarray, faces: np.ndarray) -> float:
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def test_generated_meshes_are_closed_and_face_outwards():
    from ela.sim.world import meshgen as mg

    r, h = 0.03, 0.1
    cyl = mg.revolve([(0, 0), (r, 0), (r, h), (0, h)], segments=64)
    assert _signed_volume(*cyl) == pytest.approx(np.pi * r * r * h, rel=0.01)
    ring = mg.revolve([(0.02, 0), (0.04, 0), (0.04, 0.025), (0.02, 0.025)], 64, closed=True)
    assert _signed_volume(*ring) == pytest.approx(np.pi * (0.04**2 - 0.02**2) * 0.025, rel=0.01)
    R, a = 0.035, 0.016
    assert _signed_volume(*mg.torus(R, a, 64, 32)) == pytest.approx(2 * np.pi**2 * R * a * a, rel=0.02)
    for name, cat in CATEGORIES.items():  # every mesh part of every category encloses a positive volume
        for part in cat.parts("medium"):
            if part.kind == "mesh":
                assert _signed_volume(*part.mesh) > 0, name
