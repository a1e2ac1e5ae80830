"""Object grasping (sim/prograsp/grasping.py): ground-truth boxes lift their objects, wrong boxes do not."""

from __future__ import annotations

import numpy as np
import pytest

from ela.sim.prograsp.grasping import GraspConfig, _wrist_for, grasp_box, largest_cluster, plan_grasp
from ela.sim.tasks.base import layout, object_bottom
from ela.sim.world.arm import Arm
from ela.sim.world.scene import ObjectSpec, SceneSpec, build_scene

# (category, size) graspable from above by the gripper (opening 10.4 cm): cans, cups, boxes, fruit...
GRASPABLE = [("can", "medium"), ("cup", "medium"), ("box", "small"), ("apple", "medium"),
             ("orange", "medium"), ("jar", "medium"), ("milk_carton", "medium"), ("block", "medium"),
             ("lemon", "medium"), ("mug", "small"), ("peach", "medium"), ("can", "small")]  # fmt: skip
SMALL_DISTRACTORS = ["dice", "sponge", "ball", "eraser", "tape"]


def _scene(seed: int, category: str, size: str):
    """Object 0 is the target (random place and yaw), two small distractors beside it."""
    rng = np.random.default_rng(seed)
    others = [ObjectSpec(str(c), size="small") for c in rng.choice(SMALL_DISTRACTORS, 2, replace=False)]
    target = ObjectSpec(category, size=size, yaw=float(rng.uniform(0.0, 180.0)))
    scene = build_scene(SceneSpec(layout(rng, [target, *others]), seed=seed), with_arm=True, image_size=128)
    return scene, Arm(scene.model, scene.data)


def test_ground_truth_boxes_lift_their_objects():
    results = []
    for seed, (category, size) in enumerate(GRASPABLE):
        scene, arm = _scene(seed, category, size)
        box = scene.graph()["objects"][0]["box"]
        assert box is not None, f"seed {seed}: {category} out of view"
        centre = scene.object_pose(0)[0]  # before the grasp moves it
        r = grasp_box(scene, arm, box, target_id=0)
        results.append((category, r.success))
        if r.success:
            assert r.lifted_object_id == 0 and object_bottom(scene, 0) > GraspConfig().min_lift
            # the fingers close on the object's top centre; grasp_target.py's mean point is near it
            assert np.linalg.norm(np.array(r.grasp_xyz[:2]) - centre[:2]) < 0.03
            assert np.linalg.norm(np.array(r.target_xyz[:2]) - centre[:2]) < 0.06
        scene.close()
    rate = sum(ok for _, ok in results) / len(results)
    print(
        f"grasp success over {len(results)} scenes: {rate:.0%}; failed: {[c for c, ok in results if not ok]}"
    )
    assert rate >= 0.8


# thin, lying and heavy objects that a sudden, light closing dropped: a phone's 6-11 mm edge, a lying
# pen, a 0.4 kg bottle (Arm.close squeezes slowly past closed; the fingertips go down to 1 mm above the table)
THIN_OR_HEAVY = [("phone", "medium"), ("phone", "small"), ("pen", "medium"), ("bottle", "medium")]


def test_thin_lying_and_heavy_objects_are_lifted_by_their_boxes():
    failed = []
    for seed, (category, size) in enumerate(THIN_OR_HEAVY, start=40):
        scene, arm = _scene(seed, category, size)
        box = scene.graph()["objects"][0]["box"]
        r = grasp_box(scene, arm, box, target_id=0)
        if not r.success:
            failed.append((category, size, r.reasons))
        assert arm.cfg.workspace_lo == Arm(scene.model, scene.data).cfg.workspace_lo  # the floor is restored
        scene.close()
    assert len(failed) <= 1, failed


def test_box_on_empty_table_lifts_nothing():
    scene, arm = _scene(100, "can", "medium")
    graph = scene.graph()
    # a box over bare table: the pixels where no object is, found from the segmentation
    seg = scene.segmentation()
    free = [
        (v, u)
        for v in range(70, 118, 4)
        for u in range(10, 118, 4)
        if (seg[v - 6 : v + 6, u - 6 : u + 6] < 0).all()
    ]
    assert free, "no free table patch in view"
    v, u = free[len(free) // 2]
    r = grasp_box(scene, arm, [u - 6, v - 6, u + 6, v + 6], target_id=0)
    assert not r.success and r.lifted_object_id is None
    assert r.reasons  # it says why
    assert graph["objects"][0]["box"] is not None
    scene.close()


def test_box_of_another_object_does_not_lift_the_target():
    scene, arm = _scene(3, "can", "medium")
    other = scene.graph()["objects"][1]  # a small distractor
    r = grasp_box(scene, arm, other["box"], target_id=0)
    assert not r.success
    assert r.lifted_object_id != 0
    assert object_bottom(scene, 0) < 0.01  # the target still stands on the table
    scene.close()


def test_plan_uses_object_top_and_short_side():
    scene, _ = _scene(5, "box", "small")  # a square 9.6 cm box: the fingers must close across a side
    _, depth = scene.render(depth=True)
    box = scene.graph()["objects"][0]["box"]
    plan = plan_grasp(depth, box, scene.intrinsics(), scene.camera_pose())
    top = 0.8 * 0.08  # m, the small box's height
    assert plan.top_z == pytest.approx(top, abs=0.006)
    yaw = float(scene.spec.objects[0].yaw)
    finger = 90.0 - plan.wrist_deg  # deg from +x, mod 90 for a square: along an edge, not a diagonal
    assert min((finger - yaw) % 90.0, (yaw - finger) % 90.0) < 12.0
    scene.close()


def test_wrist_and_cluster_helpers():
    rng = np.random.default_rng(0)
    long_x = np.stack([rng.uniform(-0.1, 0.1, 500), rng.uniform(-0.02, 0.02, 500)], axis=1)
    assert abs(_wrist_for(long_x)) < 6.0  # fingers along y close across a bar lying along x: no turn
    long_y = long_x[:, ::-1]
    assert abs(abs(_wrist_for(long_y)) - 90.0) < 6.0
    a = rng.uniform(0.0, 0.05, (200, 3))
    b = rng.uniform(0.0, 0.02, (50, 3)) + [0.2, 0.0, 0.0]
    kept = largest_cluster(np.concatenate([a, b]))
    assert kept.shape[0] == 200 and kept[:, 0].max() < 0.06


def test_the_squeeze_of_arm_close_lasts_through_the_moves_that_keep_the_gripper():
    from ela.sim.world.arm import EECommand

    scene, arm = _scene(7, "can", "medium")
    arm.close(squeeze=0.03, speed=0.1)
    assert arm.gripper_target == pytest.approx(-0.6)  # 3 cm past closed, in units of the 5 cm opening
    arm.apply(EECommand(0.0, 0.0, 0.05))  # gripper=None keeps it: the lift does not loosen the grasp
    assert arm.gripper_target == pytest.approx(-0.6)
    scene.close()
