"""Scenes: seeded determinism, placement, resting objects, the scene graph, relations and fixtures."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from ela.sim.world import scene_spec as ss
from ela.sim.world.fixtures import FIXTURE_KINDS
from ela.sim.world.objects import get_category
from ela.sim.world.perception import view_axes
from ela.sim.world.scene import TABLE_AREA, ObjectSpec, SceneSpec, build_scene, random_scene_spec


@pytest.fixture(autouse=True)
def _home(tmp_path, monkeypatch):
    monkeypatch.setenv("ELA_HOME", str(tmp_path))


def _rel(graph: dict, a: int, relation: str, b: int) -> bool:
    return {"subject": a, "relation": relation, "object": b} in graph["relations"]


def test_same_spec_and_seed_give_the_same_model_pixels_and_graph():
    spec = random_scene_spec(7)
    a, b = build_scene(spec), build_scene(random_scene_spec(7))
    try:
        assert a.spec == b.spec
        assert a.model.nbody == b.model.nbody and a.model.ngeom == b.model.ngeom
        np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
        np.testing.assert_array_equal(a.render()[0], b.render()[0])
        np.testing.assert_array_equal(a.render(depth=True)[1], b.render(depth=True)[1])
        assert a.graph() == b.graph()
        other = build_scene(random_scene_spec(8))
        assert other.graph() != a.graph()
        assert not np.array_equal(other.render()[0], a.render()[0])
        other.close()
    finally:
        a.close()
        b.close()


def test_random_specs_are_resolved_in_the_table_area_without_overlap():
    for seed in range(20):
        spec = random_scene_spec(seed, n_objects=(3, 6))
        assert 3 <= len(spec.objects) <= 6
        assert spec.table["color"] in ss.TABLE_COLORS and spec.table["texture"] in ss.TABLE_TEXTURES
        assert spec.lighting in ss.LIGHTING
        quads = [ss._footprint(o, o.pos, 0.0) for o in spec.objects]
        for o, quad in zip(spec.objects, quads, strict=True):
            assert o.color in get_category(o.category).colors and o.size in ("small", "medium", "large")
            assert TABLE_AREA[0][0] <= quad[:, 0].min() and quad[:, 0].max() <= TABLE_AREA[0][1]
            assert TABLE_AREA[1][0] <= quad[:, 1].min() and quad[:, 1].max() <= TABLE_AREA[1][1]
        for i in range(len(quads)):
            for j in range(i + 1, len(quads)):
                assert not ss._overlap(quads[i], quads[j]), (seed, i, j)
    only = random_scene_spec(3, n_objects=(4, 4), categories=["mug", "apple"])
    assert len(only.objects) == 4 and {o.category for o in only.objects} <= {"mug", "apple"}


def test_objects_rest_on_the_table_and_the_arm_is_held_at_home():
    scene = build_scene(random_scene_spec(11, n_objects=(5, 5)), with_arm=True)
    try:
        held = scene.data.qpos[scene._held_qpos].copy()
        scene.settle(200)
        np.testing.assert_allclose(scene.data.qpos[scene._held_qpos], held)
        for o in scene.objects:
            lo, _ = get_category(o.category).extents(o.size)
            bottom = scene.data.xpos[o.body][2]  # the body's origin is the object's bottom centre
            assert abs(bottom) < 0.01, (o.category, bottom)
            assert np.abs(scene.data.cvel[o.body]).max() < 0.05, o.category  # at rest
        tcp = scene.data.site_xpos[scene.model.site("arm/tcp").id]
        np.testing.assert_allclose(tcp, [0.5, 0.0, 0.30], atol=1e-3)  # the arm's home pose
    finally:
        scene.close()


def test_graph_layout_and_values():
    scene = build_scene(random_scene_spec(5, n_objects=(4, 4)), with_arm=True)
    try:
        graph = scene.graph()
        json.dumps(graph)  # plain JSON types only
        assert graph["seed"] == 5 and set(graph["table"]) == {"color", "texture"}
        assert len(graph["objects"]) == 4
        for o in graph["objects"]:
            assert o["name"] == f"{o['color']} {o['category'].replace('_', ' ')}"
            assert len(o["position"]) == 3 and len(o["quat"]) == 4
            assert 0.0 <= o["visible"] <= 1.0
            if o["box"] is not None:
                x1, y1, x2, y2 = o["box"]
                assert 0 <= x1 < x2 <= 128 and 0 <= y1 < y2 <= 128
            np.testing.assert_allclose(o["position"], scene.object_pose(o["id"])[0], atol=1e-4)
        assert any(o["visible"] > 0.9 for o in graph["objects"])
    finally:
        scene.close()


def test_relations_on_a_hand_placed_scene():
    objects = [
        ObjectSpec("mug", "red", "medium", pos=(0.50, 0.15), yaw=0.0),  # 0: left
        ObjectSpec("block", "blue", "medium", pos=(0.50, -0.15), yaw=0.0),  # 1: right
        ObjectSpec("apple", "green", "medium", pos=(0.65, 0.15), yaw=0.0),  # 2: behind the mug
        ObjectSpec("book", "yellow", "large", pos=(0.42, -0.02), yaw=0.0),  # 3: front middle
        ObjectSpec("dice", "white", "medium", pos=(0.42, -0.02), yaw=0.0),  # 4: on the book
    ]
    scene = build_scene(SceneSpec(objects, seed=0, camera_jitter=False), with_arm=False)
    try:
        g = scene.graph()
        assert _rel(g, 0, "left of", 1) and _rel(g, 1, "right of", 0)
        assert (
            not _rel(g, 0, "right of", 1) and not _rel(g, 0, "behind", 1) and not _rel(g, 0, "in front of", 1)
        )
        assert _rel(g, 2, "behind", 0) and _rel(g, 0, "in front of", 2)
        assert not _rel(g, 2, "left of", 0) and not _rel(g, 2, "right of", 0)
        assert _rel(g, 4, "on", 3) and not _rel(g, 3, "on", 4)
        assert _rel(g, 3, "in front of", 2) and _rel(g, 3, "right of", 0)
        dice_z = scene.object_pose(4)[0][2]
        assert dice_z > get_category("book").extents("large")[1][2]  # resting on top of the book
        # a side camera (looking along -y) has its own left and right: the far x side is its left
        side = scene.graph("side")
        assert _rel(side, 2, "left of", 0) and _rel(side, 0, "in front of", 1)
    finally:
        scene.close()


@pytest.mark.parametrize("kind", sorted(FIXTURE_KINDS))
def test_fixtures_open_and_close(kind):
    scene = build_scene(SceneSpec([ObjectSpec("mug")], fixtures=[kind], seed=1), with_arm=False)
    try:
        fixture = scene.fixture(kind)
        assert fixture.kind == kind and fixture.joints
        for joint in fixture.joints:
            scene.model.joint(joint)  # exists in the model
        assert fixture.openness(scene) == pytest.approx(0.0, abs=1e-3)
        moving = scene.model.jnt_bodyid[scene.model.joint(fixture.joints[0]).id]
        before = scene.data.xpos[moving].copy(), scene.data.geom_xpos.copy()
        fixture.set_openness(scene, 0.7)
        assert fixture.openness(scene) == pytest.approx(0.7, abs=1e-6)
        assert scene.graph()["fixtures"] == [{"name": kind, "kind": kind, "openness": 0.7}]
        moved = np.abs(scene.data.geom_xpos - before[1]).max()
        assert moved > 0.05  # the drawer slid out / the lid swung up, by centimetres
        scene.settle(250, hold=False)  # hinges with friction hold, the drawer stays out
        assert fixture.openness(scene) == pytest.approx(0.7, abs=0.05)
        fixture.set_openness(scene, 0.0)
        assert fixture.openness(scene) == pytest.approx(0.0, abs=1e-6)
        with pytest.raises(ValueError, match="openness must be in"):
            fixture.set_openness(scene, 1.5)
    finally:
        scene.close()


def test_drawer_slides_towards_the_robot():
    scene = build_scene(SceneSpec([], fixtures=["drawer"], seed=0), with_arm=False)
    drawer = scene.model.body("drawer/drawer").id
    x0 = scene.data.xpos[drawer][0]
    scene.fixture("drawer").set_openness(scene, 1.0)
    assert scene.data.xpos[drawer][0] == pytest.approx(x0 - 0.15, abs=1e-6)
    scene.close()


def test_spec_errors_name_key_value_and_expected():
    with pytest.raises(ValueError, match=r"objects\[0\]\.color='teal'; expected one of red"):
        build_scene(SceneSpec([ObjectSpec("mug", color="teal")]), with_arm=False)
    with pytest.raises(ValueError, match=r"objects\[0\]\.size='huge'"):
        build_scene(SceneSpec([ObjectSpec("mug", size="huge")]), with_arm=False)
    with pytest.raises(ValueError, match="lighting='disco'"):
        build_scene(SceneSpec([], lighting="disco"), with_arm=False)
    with pytest.raises(ValueError, match="fixtures='fridge'.*drawer"):
        build_scene(SceneSpec([], fixtures=["fridge"]), with_arm=False)
    with pytest.raises(ValueError, match="table.texture='marble'"):
        build_scene(SceneSpec([], table={"texture": "marble"}), with_arm=False)
    scene = build_scene(SceneSpec([ObjectSpec("mug")]), with_arm=False)
    with pytest.raises(IndexError, match="object id 3 out of range: the scene has 1 objects"):
        scene.object_pose(3)
    with pytest.raises(KeyError, match="no fixture 'drawer'"):
        scene.fixture("drawer")
    scene.close()


def test_camera_jitter_is_seeded_and_small():
    def front_pos(seed: int, jitter: bool) -> np.ndarray:
        scene = build_scene(SceneSpec([], seed=seed, camera_jitter=jitter), with_arm=False, settle_steps=0)
        return scene.model.cam_pos[mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_CAMERA, "front")].copy()

    plain = front_pos(0, False)
    np.testing.assert_allclose(plain, ss.CAMERAS["front"][0])
    a, b, c = front_pos(1, True), front_pos(1, True), front_pos(2, True)
    np.testing.assert_array_equal(a, b)
    assert 0 < np.linalg.norm(a - plain) < 0.08 and not np.array_equal(a, c)


def test_front_camera_keeps_the_papers_frame_under_jitter():
    for seed in range(40):
        scene = build_scene(SceneSpec([], seed=seed), with_arm=False, settle_steps=0)
        right, forward = view_axes(scene.camera_pose("front"))
        np.testing.assert_array_equal(right, [0.0, -1.0, 0.0])  # left of = larger y
        np.testing.assert_array_equal(forward, [1.0, 0.0, 0.0])  # behind = larger x


def test_fixtures_are_seen_by_the_front_camera_past_the_arm():
    scene = build_scene(SceneSpec([], fixtures=sorted(FIXTURE_KINDS), seed=0), with_arm=True, settle_steps=0)
    try:
        seg = scene.renderer.segmentation(scene.data, "front")
        for f in scene.fixtures:
            geoms = [g for g in range(scene.model.ngeom) if scene.model.geom(g).name.startswith(f.name + "/")]
            alone = (scene.renderer.segmentation(scene.data, "front", only_geoms=geoms) >= 0).sum()
            assert alone > 200 and np.isin(seg, geoms).sum() / alone > 0.6, f.name
        handle = scene.model.geom("drawer/handle").id
        assert (seg == handle).sum() > 0  # the drawer's handle is in view
    finally:
        scene.close()


def test_visible_fraction_drops_behind_an_occluder():
    carton = ObjectSpec("milk_carton", "white", "large", pos=(0.52, -0.034), yaw=0.0)  # tall, near the camera
    seen = {}
    for y in (-0.10, -0.20, -0.23):  # a small dice behind it, hidden, half hidden, clear of it
        dice = ObjectSpec("dice", "red", "small", pos=(0.60, y), yaw=0.0)
        scene = build_scene(SceneSpec([dice, carton], seed=0, camera_jitter=False), with_arm=False)
        seen[y] = scene.graph()["objects"]
        scene.close()
        assert seen[y][1]["visible"] == 1.0
    assert seen[-0.10][0]["visible"] == 0.0 and seen[-0.10][0]["box"] is None
    assert 0.1 < seen[-0.20][0]["visible"] < 0.9 and seen[-0.20][0]["box"] is not None
    assert seen[-0.23][0]["visible"] == 1.0
