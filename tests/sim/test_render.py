"""Rendering and perception: metric depth, intrinsics, re-projection, boxes and segmentation."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ela.sim.world.objects import get_category
from ela.sim.world.perception import (
    boxes_from_segmentation,
    camera_intrinsics,
    camera_pose,
    depth_to_point_map,
    depth_to_points,
    intrinsics,
    project,
)
from ela.sim.world.render import RenderConfig, Renderer
from ela.sim.world.scene import ObjectSpec, SceneSpec, build_scene, random_scene_spec


@pytest.fixture(scope="module")
def scene():
    s = build_scene(random_scene_spec(21, n_objects=(5, 5)), with_arm=True, image_size=128)
    yield s
    s.close()


@pytest.fixture(scope="module")
def block_scene():
    spec = SceneSpec(
        [ObjectSpec("block", "red", "large", pos=(0.5, 0.05), yaw=0.0)], seed=0, camera_jitter=False
    )
    s = build_scene(spec, with_arm=False, image_size=256)
    yield s
    s.close()


def test_intrinsics_from_fovy():
    K = intrinsics(90.0, 128, 96)
    np.testing.assert_allclose(K, [[48.0, 0, 64.0], [0, 48.0, 48.0], [0, 0, 1]])


def test_depth_is_metric_and_matches_mujocos_renderer(scene):
    _, depth = scene.render("front", depth=True)
    reference = mujoco.Renderer(scene.model, 128, 128)
    reference.enable_depth_rendering()
    reference.update_scene(scene.data, "front")
    expected = reference.render()
    reference.close()
    np.testing.assert_allclose(depth, expected, rtol=1e-4, atol=1e-5)
    far = scene.model.vis.map.zfar * scene.model.stat.extent
    assert float(depth.min()) > 0.3 and float(depth.max()) == pytest.approx(
        far
    )  # metres; sky at the far plane
    assert (depth < 3.0).mean() > 0.8  # most of the image is the table, the arm and the floor


def test_top_camera_sees_the_table_at_its_height(block_scene):
    s = block_scene
    _, depth = s.render("top", depth=True)
    cam_z = s.data.cam_xpos[s.model.camera("top").id][2]
    h, w = depth.shape
    # looking straight down: z-depth of the table top (z = 0) is the camera height everywhere
    seg = s.segmentation("top")
    table = (seg < 0) & (depth < cam_z + 0.01)
    np.testing.assert_allclose(depth[table], cam_z, atol=2e-3)
    top = get_category("block").extents("large")[1][2]
    np.testing.assert_allclose(depth[seg == 0], cam_z - top, atol=2e-3)


def test_known_points_reproject_through_depth(block_scene):
    s = block_scene
    for camera in ("front", "top", "side"):
        _, depth = s.render(camera, depth=True)
        K = camera_intrinsics(s.model, camera, 256, 256)
        pose = camera_pose(s.model, s.data, camera)
        top = get_category("block").extents("large")[1][2]
        centre = s.object_pose(0)[0]
        known = np.array(
            [
                [centre[0], centre[1], top],  # the centre of the block's top face
                [centre[0] + 0.01, centre[1] - 0.01, top],  # a point inside the top face
                [0.45, -0.15, 0.0],  # points on the table top
                [0.62, 0.12, 0.0],
            ]
        )
        uv, z = project(known, K, pose)
        assert ((uv >= 0) & (uv < 256)).all(), (camera, uv)
        cols, rows = uv[:, 0].astype(int), uv[:, 1].astype(int)
        np.testing.assert_allclose(depth[rows, cols], z, atol=0.01)  # same surface, within a pixel
        points = depth_to_point_map(depth, K, pose)[rows, cols]
        pixel_m = z / K[0, 0]  # one pixel's footprint, m
        err = np.linalg.norm(points - known, axis=1)
        assert (err < 2.0 * pixel_m + 2e-3).all(), (camera, err, pixel_m)
        np.testing.assert_allclose(points[:, 2], known[:, 2], atol=2e-3)  # flat surfaces: exact heights


def test_camera_pose_axes(block_scene):
    pose = block_scene.camera_pose("top")  # straight down, image up = world +x (away from the viewer)
    np.testing.assert_allclose(pose[:3, :3], [[0, -1, 0], [-1, 0, 0], [0, 0, -1]], atol=1e-6)
    np.testing.assert_allclose(pose[:3, 3], [0.53, 0.0, 1.15], atol=1e-6)
    front = block_scene.camera_pose("front")
    assert front[:3, 2] @ [1, 0, 0] > 0.5 and front[2, 2] < -0.5  # looks forward (+x) and down
    np.testing.assert_allclose(block_scene.intrinsics("top"), intrinsics(45.0, 256, 256))


def test_back_projected_pixels_project_to_their_centres(scene):
    _, depth = scene.render("front", depth=True)
    K, pose = scene.intrinsics("front"), scene.camera_pose("front")
    pts = depth_to_points(depth, K, pose, max_depth=np.inf)
    assert pts.shape == (128 * 128, 3)
    assert len(depth_to_points(depth, K, pose)) == (depth < 10.0).sum()  # the far plane (sky) left out
    uv, z = project(pts, K, pose)
    v, u = np.mgrid[0:128, 0:128]
    np.testing.assert_allclose(uv, np.stack([u.ravel() + 0.5, v.ravel() + 0.5], axis=1), atol=1e-6)
    np.testing.assert_allclose(z, depth.ravel(), rtol=1e-6)
    seg = scene.segmentation("front")
    table_pts = depth_to_points(depth, K, pose, mask=(seg < 0) & (np.abs(pts[:, 2].reshape(128, 128)) < 0.01))
    assert len(table_pts) > 1000 and np.abs(table_pts[:, 2]).max() < 0.01


def test_boxes_contain_projected_centres(scene):
    graph = scene.graph()
    K = camera_intrinsics(scene.model, "front", 128, 128)
    pose = camera_pose(scene.model, scene.data, "front")
    seen = 0
    for o in graph["objects"]:
        if o["visible"] < 0.8:
            continue
        (u, v), _ = project(np.array(o["position"]), K, pose)[0][0], None
        x1, y1, x2, y2 = o["box"]
        assert x1 - 1 <= u <= x2 + 1 and y1 - 1 <= v <= y2 + 1, (o["name"], u, v, o["box"])
        seen += 1
    assert seen >= 3


def test_segmentation_maps_geoms_to_objects(scene):
    seg = scene.segmentation("front")
    assert seg.dtype == np.int32 and seg.shape == (128, 128)
    assert set(np.unique(seg)) <= set(range(-1, len(scene.objects)))
    boxes = boxes_from_segmentation(seg)
    for i, box in boxes.items():
        rows, cols = np.nonzero(seg == i)
        assert box == (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
    geoms = scene.renderer.segmentation(scene.data, "front")
    arm = [g for g in range(scene.model.ngeom) if scene.model.geom(g).name.startswith("arm/")]
    arm_body = {scene.model.geom_bodyid[g] for g in arm}
    assert any(scene.model.geom_bodyid[g] in arm_body for g in np.unique(geoms) if g >= 0)  # the arm is seen
    assert boxes_from_segmentation(seg, [99]) == {99: None}


def test_fast_settings_look_like_mujocos_default():
    spec = random_scene_spec(4, n_objects=(4, 4))
    fast, slow = build_scene(spec, with_arm=True), build_scene(spec, with_arm=True)
    try:
        a, _ = fast.render()
        with Renderer(slow.model, 128, 128, RenderConfig(quality="default")) as reference:
            b, _ = reference.render(slow.data, "front")
        seg = fast.segmentation()
        assert np.abs(a.astype(int) - b.astype(int)).mean() < 25  # same scene, light and colours
        for i in range(len(fast.objects)):  # each object keeps its hue (shadows only darken it)
            if (seg == i).sum() > 20:
                ca, cb = a[seg == i].mean(0) + 1.0, b[seg == i].mean(0) + 1.0
                np.testing.assert_allclose(ca / ca.sum(), cb / cb.sum(), atol=0.06)
    finally:
        fast.close()
        slow.close()


def test_unknown_camera_names_the_known_ones(scene):
    with pytest.raises(KeyError, match="unknown camera 'wrist'.*front"):
        scene.render("wrist")
    with pytest.raises(ValueError, match="quality='best'"):
        Renderer(scene.model, 64, 64, RenderConfig(quality="best"))


def test_a_dropped_scene_leaves_the_other_renderers_intact():
    import gc

    first = build_scene(random_scene_spec(2, n_objects=(3, 3)), with_arm=False)
    first.render()
    second = build_scene(random_scene_spec(3, n_objects=(3, 3)), with_arm=False)
    before, seg_before = second.render()[0], second.segmentation()
    del first  # its renderer frees its GL objects while the second context is current
    gc.collect()
    np.testing.assert_array_equal(second.render()[0], before)
    np.testing.assert_array_equal(second.segmentation(), seg_before)
    assert (seg_before >= 0).any()
    second.close()


def test_a_renderer_alive_at_exit_is_closed_without_noise():
    """A renderer held to interpreter teardown by a module cleared after contextlib (as Ray's core
    worker holds an actor's env) used to end the run with "Exception ignored in Renderer.__del__";
    the atexit hook closes it while the GL library is whole."""
    import subprocess
    import sys

    code = (
        "import codecs\n"  # imported at startup, so its globals are cleared after contextlib's
        "from ela.sim.world.scene import build_scene, random_scene_spec\n"
        "codecs.KEEP = build_scene(random_scene_spec(1, n_objects=(2, 2)), with_arm=False, image_size=32)\n"
        "print(codecs.KEEP.render()[0].shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "(32, 32, 3)", out.stderr
    assert "Exception ignored" not in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_close_all_closes_the_open_renderers():
    from ela.sim.world import render

    scene = build_scene(random_scene_spec(4, n_objects=(2, 2)), with_arm=False, image_size=32)
    scene.render()
    renderer = scene.renderer
    assert renderer in render._LIVE
    render.close_all()
    assert renderer not in render._LIVE and renderer._con is None
    scene.close()  # closing again is a no-op
