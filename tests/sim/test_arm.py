"""The arm: MuJoCo and Pinocchio agree on the same MJCF, IK reaches poses, commands are checked."""

import math

import mujoco
import numpy as np
import pytest

from ela.sim.world import arm as A


@pytest.fixture
def arm():
    model, data = A.load_arm_model()
    a = A.Arm(model, data, prefix="")
    a.home()
    return a


def test_mujoco_and_pinocchio_fk_agree():
    model, data = A.load_arm_model()
    rng = np.random.default_rng(0)
    site = model.site(A.TCP_SITE).id
    for _ in range(50):
        q = rng.uniform(-math.pi, math.pi, 6)
        data.qpos[:6] = q
        mujoco.mj_forward(model, data)
        pos, rot = A.fk(q)
        assert np.abs(data.site_xpos[site] - pos).max() < 1e-6
        assert np.abs(data.site_xmat[site].reshape(3, 3) - rot).max() < 1e-6


def test_qpos_mapping_includes_the_fingers():
    import pinocchio as pin

    model, data = A.load_arm_model()
    pm = A._pin_model()
    pd = pm.createData()
    rng = np.random.default_rng(2)
    for _ in range(10):
        data.qpos[:6] = rng.uniform(-math.pi, math.pi, 6)
        data.qpos[6:8] = rng.uniform(0.0, A.FINGER_OPEN, 2)
        mujoco.mj_forward(model, data)
        pin.framesForwardKinematics(pm, pd, A.pinocchio_q(model, data.qpos, prefix=""))
        for body in ("finger_left", "finger_right"):
            frame = pd.oMf[pm.getFrameId(body, pin.BODY)]
            assert np.abs(frame.translation - data.xpos[model.body(body).id]).max() < 1e-6


def test_home_points_down_above_table_centre(arm):
    pos, rot = arm.ee_pose()
    np.testing.assert_allclose(pos, A.ArmConfig().home_pos, atol=1e-5)
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1], atol=1e-5)  # tool z points down
    assert arm.gripper_opening() == pytest.approx(1.0)


def test_ik_reaches_random_reachable_poses():
    rng = np.random.default_rng(1)
    q_home = np.array(A.home_q())
    for _ in range(10):
        q_goal = q_home + rng.uniform(-0.4, 0.4, 6)
        pos, rot = A.fk(q_goal)
        q, ep, er = A.solve_ik(pos, rot, q_home)
        assert ep < 1e-3 and math.degrees(er) < 0.5
        got_pos, got_rot = A.fk(q)
        assert np.linalg.norm(got_pos - pos) < 1e-3
        assert A.rot_angle_deg(got_rot, rot) < 0.5


def test_ik_reaches_the_table_workspace_pointing_down():
    for x in (0.3, 0.5, 0.75):
        for y in (-0.3, 0.0, 0.3):
            for z in (0.02, 0.3):
                _, ep, er = A.solve_ik(np.array([x, y, z]), A.HOME_ROT, np.array(A.home_q()))
                assert ep < 1e-3 and math.degrees(er) < 0.5, (x, y, z, ep, er)


def test_apply_moves_in_the_paper_frame(arm):
    start, _ = arm.ee_pose()
    res = arm.apply(A.EECommand(dx=0.1))
    assert not res.clamped
    assert res.pos[0] - start[0] == pytest.approx(0.1, abs=5e-3)
    res = arm.apply([0.0, 0.05, -0.1, 0, 0, 0, None])  # left and down
    np.testing.assert_allclose(res.pos - start, [0.1, 0.05, -0.1], atol=5e-3)
    assert res.pos_error < 5e-3 and res.rot_error_deg < 1.0
    assert res.ik_pos_error < 1e-3 and res.ik_rot_error_deg < 0.5


def test_rotation_signs(arm):
    arm.apply(A.EECommand(dyaw=45.0))
    np.testing.assert_allclose(arm.rpy_from_home(), [0, 0, 45], atol=1.0)
    # clockwise seen from above: the tool x axis (home: +x) turns towards -y
    assert arm.ee_pose()[1][1, 0] < -0.6
    arm.home()
    arm.apply(A.EECommand(dpitch=-30.0))  # tilt up: the fingers swing forward (+x)
    assert arm.ee_pose()[1][0, 2] > 0.4
    arm.home()
    arm.apply(A.EECommand(droll=30.0))
    np.testing.assert_allclose(arm.rpy_from_home(), [30, 0, 0], atol=1.0)
    arm.home()
    arm.apply(A.EECommand(wrist=45.0))  # pointing down, the wrist turns like a positive yaw
    np.testing.assert_allclose(arm.rpy_from_home(), [0, 0, 45], atol=1.0)


def test_unreachable_target_is_clamped_and_reported(arm):
    res = arm.apply(A.EECommand(dx=0.45))
    assert res.clamped and "workspace" in res.reasons[0]
    assert res.target_pos[0] == pytest.approx(A.ArmConfig().workspace_hi[0])
    assert np.all(np.isfinite(res.pos)) and res.pos[0] > 0.75  # as far as it gets, no flailing
    assert res.pos_error < 0.01 or any("IK reached only" in r for r in res.reasons)
    res = arm.apply(A.EECommand(dz=-0.5))
    assert res.clamped and res.pos[2] > 0.0
    assert np.all(np.isfinite(arm.joint_state()["q"]))


@pytest.mark.parametrize(
    "cmd, name",
    [
        ([math.nan, 0, 0, 0, 0, 0, None], "dx"),
        ([0, math.inf, 0, 0, 0, 0, None], "dy"),
        ([0, 0, 0.6, 0, 0, 0, None], "dz"),
        ([0, 0, 0, 200.0, 0, 0, None], "droll"),
        ([0, 0, 0, 0, 0, 0, -181.0, None], "wrist"),
        ([0, 0, 0, 0, 0, 0, 2.0], "gripper"),
        ([0, 0, 0], "expected 7 or 8"),
    ],
)
def test_bad_commands_raise_before_mujoco(arm, cmd, name):
    before = arm.data.qpos.copy()
    t = arm.data.time
    with pytest.raises(ValueError, match=name):
        arm.apply(cmd)
    assert arm.data.time == t
    np.testing.assert_array_equal(arm.data.qpos, before)


def test_gripper_open_close(arm):
    arm.apply(A.EECommand(gripper=0.0))
    assert arm.gripper_opening() < 0.05
    fingers = arm.joint_state()["fingers"]
    assert abs(fingers[0] - fingers[1]) < 1e-3  # the coupled pair moves together
    arm.apply(A.EECommand(gripper=1.0))
    assert arm.gripper_opening() > 0.95


def test_attach_into_a_scene_spec():
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
    A.attach_arm(spec, pos=(0.0, 0.0, 0.4), prefix="arm/")
    model = spec.compile()
    data = mujoco.MjData(model)
    arm = A.Arm(model, data, prefix="arm/")
    arm.home()
    np.testing.assert_allclose(arm.ee_pose()[0], [0.5, 0.0, 0.7], atol=1e-5)
    res = arm.apply(A.EECommand(dz=-0.1))
    assert res.pos[2] == pytest.approx(0.6, abs=5e-3)


def test_bad_mjcf_names_the_file(tmp_path, monkeypatch):
    bad = tmp_path / "arm.xml"
    bad.write_text("<mujoco><worldbody><body name='base'><geom type='nonsense'/></body></worldbody></mujoco>")
    monkeypatch.setattr(A, "ARM_XML", bad)
    with pytest.raises(ValueError, match=str(bad)):
        A.load_arm_model()


def test_settled_sim_reaches_random_commands(arm):
    rng = np.random.default_rng(3)
    for _ in range(6):
        d = rng.uniform(-0.08, 0.08, 3)
        r = rng.uniform(-20, 20, 3)
        res = arm.apply(A.EECommand(*d, *r))
        assert not res.clamped, res.reasons
        assert res.ik_pos_error < 1e-3 and res.ik_rot_error_deg < 0.5
        assert res.pos_error < 5e-3 and res.rot_error_deg < 1.0
        arm.home()
