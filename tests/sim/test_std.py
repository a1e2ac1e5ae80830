"""STD waypoints (§5.3.3): gripper changes and per-axis reversals on hand-made trajectories."""

from __future__ import annotations

import random

import numpy as np
import pytest

from ela.sim.cliprt.std import find_waypoints, split_segments


def _steps(*moves: tuple[int, float]) -> list[list[float]]:
    """One 6-D arm delta per (axis, value); axis -1 = a zero step."""
    rows = []
    for axis, value in moves:
        row = [0.0] * 6
        if axis >= 0:
            row[axis] = value
        rows.append(row)
    return rows


OPEN = 1.0
CLOSED = 0.0


@pytest.mark.parametrize("axis", range(6))
def test_reversal_on_each_axis(axis):
    step = 0.05 if axis < 3 else 15.0
    deltas = _steps((axis, step), (axis, step), (axis, -step), (axis, -step))
    # step 3 moves against steps 1-2: the state before it (state 2) is the waypoint
    assert find_waypoints(deltas, [OPEN] * 4) == [2, 4]


def test_no_reversal_is_only_the_final_state():
    deltas = _steps((0, 0.1), (1, -0.05), (0, 0.01), (2, -0.1), (1, -0.01))
    assert find_waypoints(deltas, [OPEN] * 5) == [5]


def test_zero_steps_between_keep_the_last_direction():
    reversed_after_pause = _steps((2, -0.05), (-1, 0), (-1, 0), (2, 0.05))
    assert find_waypoints(reversed_after_pause, [OPEN] * 4) == [3, 4]
    same_after_pause = _steps((2, -0.05), (-1, 0), (2, -0.01))
    assert find_waypoints(same_after_pause, [OPEN] * 3) == [3]


def test_motion_on_another_axis_does_not_reset_the_direction():
    deltas = _steps((0, 0.1), (1, 0.05), (1, 0.05), (0, -0.1))
    assert find_waypoints(deltas, [OPEN] * 4) == [3, 4]


def test_every_reversal_counts():
    deltas = _steps((3, 5.0), (3, -5.0), (3, 5.0), (3, 5.0))
    assert find_waypoints(deltas, [OPEN] * 4) == [1, 2, 4]


def test_gripper_changes_both_ways():
    deltas = _steps((0, 0.1), (2, -0.05), (-1, 0), (-1, 0), (-1, 0))
    gripper = [OPEN, OPEN, CLOSED, CLOSED, OPEN]
    assert find_waypoints(deltas, gripper) == [2, 4, 5]


def test_gripper_closing_on_the_first_step_makes_the_start_a_waypoint():
    deltas = _steps((-1, 0), (0, 0.1))
    assert find_waypoints(deltas, [CLOSED, CLOSED]) == [0, 2]


def test_both_conditions_at_once_give_one_waypoint():
    # step 3 lowers after a raise and closes the gripper in the same step
    deltas = _steps((2, 0.05), (0, 0.05), (2, -0.05))
    assert find_waypoints(deltas, [OPEN, OPEN, CLOSED]) == [2, 3]


def test_pick_trajectory_waypoints_at_grasp_and_lift():
    # forward x3, lower x2, close, raise x2: the grasp state and the state before the lift
    deltas = _steps((0, 0.1), (0, 0.1), (0, 0.05), (2, -0.1), (2, -0.05), (-1, 0), (2, 0.1), (2, 0.1))
    gripper = [OPEN] * 5 + [CLOSED] * 3
    assert find_waypoints(deltas, gripper) == [5, 6, 8]


def test_single_step():
    assert find_waypoints(_steps((0, 0.1)), [OPEN]) == [1]
    assert find_waypoints(_steps((-1, 0)), [CLOSED]) == [0, 1]


def test_numpy_and_lists_agree():
    rng = np.random.default_rng(0)
    deltas = rng.choice([-0.05, 0.0, 0.05], size=(40, 6))
    gripper = (rng.random(40) > 0.3).astype(float)
    from_numpy = find_waypoints(deltas, gripper)
    assert from_numpy == find_waypoints(deltas.tolist(), gripper.tolist())
    assert all(isinstance(w, int) for w in from_numpy)
    assert from_numpy == sorted(set(from_numpy)) and from_numpy[-1] == 40


@pytest.mark.parametrize(
    ("deltas", "gripper", "message"),
    [
        ([[0.0] * 5], [1.0], r"\[T, 6\]"),
        ([[0.0] * 6, [0.0] * 6], [1.0], r"gripper: expected shape \[2\]"),
        (np.zeros((0, 6)), [], "at least one step"),
        ([[float("nan")] + [0.0] * 5], [1.0], "finite"),
    ],
)
def test_bad_input_is_named(deltas, gripper, message):
    with pytest.raises(ValueError, match=message):
        find_waypoints(deltas, gripper)


def test_split_segments():
    assert split_segments([2, 5]) == [(0, 2), (2, 5)]
    assert split_segments([0, 3]) == [(0, 3)]  # a waypoint at the start leads nowhere
    assert split_segments([4]) == [(0, 4)]
    with pytest.raises(ValueError, match="strictly increasing"):
        split_segments([3, 3])
    with pytest.raises(ValueError, match="strictly increasing"):
        split_segments([4, 2])


def test_segments_cover_the_episode():
    deltas = _steps((0, 0.1), (0, 0.1), (0, 0.05), (2, -0.1), (2, -0.05), (-1, 0), (2, 0.1), (2, 0.1))
    segments = split_segments(find_waypoints(deltas, [OPEN] * 5 + [CLOSED] * 3))
    assert segments == [(0, 5), (5, 6), (6, 8)]
    assert sum(b - a for a, b in segments) == len(deltas)


# ---- diversification and recovery plans ----

from ela.sim.cliprt.actions import Vocabulary  # noqa: E402
from ela.sim.cliprt.std import StdConfig, arrays_from_actions, decompose, plan_trajectory  # noqa: E402

VOCAB = Vocabulary.default()


def _arm(action_id: int) -> np.ndarray:
    return np.array(VOCAB[action_id].delta[:6], dtype=float)


@pytest.mark.parametrize("split_prob", [0.0, 0.5, 1.0])
def test_decompose_adds_up_to_the_total(split_prob):
    total = [0.25, -0.16, 0.0, 60.0, -5.0, 135.0]
    for seed in range(5):
        ids = decompose(total, VOCAB, random.Random(seed), split_prob)
        assert np.sum([_arm(i) for i in ids], axis=0) == pytest.approx(total, abs=1e-9)
        assert all(not VOCAB[i].is_gripper for i in ids)


def test_decompose_splits_and_shuffles():
    total = [0.2, 0.0, -0.1, 0.0, 0.0, 0.0]
    assert sorted(decompose(total, VOCAB, random.Random(0), 0.0)) == [7, 17]  # forward 20 cm, lower 10 cm
    assert len(decompose(total, VOCAB, random.Random(0), 1.0)) == 4  # 2 x 10 cm, 2 x 5 cm
    orders = {tuple(decompose([0.3, 0.3, 0, 0, 0, 0], VOCAB, random.Random(s), 0.5)) for s in range(10)}
    assert len(orders) > 1
    assert decompose([0.004, 0, 0, 2.0, 0, 0], VOCAB, random.Random(0)) == []  # below half the smallest step


def _pick_demo():
    deltas = _steps(
        (0, 0.1), (0, 0.1), (1, 0.05), (2, -0.1), (2, -0.05), (-1, 0), (2, 0.1), (2, 0.1), (0, -0.2)
    )
    gripper = [OPEN] * 5 + [CLOSED] * 4
    return np.array(deltas), np.array(gripper)


@pytest.mark.parametrize("seed", range(4))
def test_plan_reaches_every_waypoint(seed):
    deltas, gripper = _pick_demo()
    waypoints = find_waypoints(deltas, gripper)
    assert waypoints == [5, 6, 8, 9]
    plan = plan_trajectory(deltas, gripper, random.Random(seed), StdConfig(split_prob=0.5))
    for seg, (_, w) in enumerate(split_segments(waypoints)):
        done = [s for s in plan if s.segment <= seg]
        reached = np.sum([_arm(s.action_id) for s in done], axis=0)
        assert reached == pytest.approx(deltas[:w].sum(axis=0), abs=1e-9)
    grippers = [(s.segment, VOCAB[s.action_id].delta[6]) for s in plan if s.kind == "gripper"]
    assert grippers == [(1, 0.0)]  # the close at the grasp waypoint, once


def test_each_segment_deviates_then_recovers_near_its_waypoint():
    deltas, gripper = _pick_demo()
    cfg = StdConfig(recovery_window=3)
    plan = plan_trajectory(deltas, gripper, random.Random(1), cfg)
    assert [s.kind for s in plan if s.segment == 1] == ["gripper"]  # the close alone: nothing to deviate from
    for seg in (0, 2, 3):
        steps = [s for s in plan if s.segment == seg]
        kinds = [s.kind for s in steps]
        assert kinds.count("deviation") == 1 and kinds.count("recovery") == 1
        i = kinds.index("deviation")
        dev, rec = steps[i], steps[i + 1]
        assert rec.kind == "recovery" and not dev.record and rec.record
        assert _arm(dev.action_id) + _arm(rec.action_id) == pytest.approx(np.zeros(6))
        moves_after = sum(1 for s in steps[i + 2 :] if s.kind == "move")
        assert 1 <= moves_after <= cfg.recovery_window
        assert np.abs(_arm(dev.action_id)[:3]).max() <= cfg.deviation_max_m + 1e-9
        assert np.abs(_arm(dev.action_id)[3:]).max() <= cfg.deviation_max_deg + 1e-9


def test_plans_are_seeded():
    deltas, gripper = _pick_demo()
    first = plan_trajectory(deltas, gripper, random.Random(7))
    assert first == plan_trajectory(deltas, gripper, random.Random(7))
    assert any(plan_trajectory(deltas, gripper, random.Random(s)) != first for s in range(8, 12))


def test_no_recovery_when_disabled():
    deltas, gripper = _pick_demo()
    plan = plan_trajectory(deltas, gripper, random.Random(0), StdConfig(recovery_prob=0.0))
    assert {s.kind for s in plan} == {"move", "gripper"} and all(s.record for s in plan)


def test_arrays_from_vocabulary_ids():
    # forward 10 cm, lower 5 cm, close, raise 10 cm, open
    deltas, gripper = arrays_from_actions([6, 18, 48, 22, 49])
    assert deltas[:, 0].tolist() == [0.1, 0, 0, 0, 0] and deltas[:, 2].tolist() == [0, -0.05, 0, 0.1, 0]
    assert gripper.tolist() == [1.0, 1.0, 0.0, 0.0, 1.0]
    assert find_waypoints(deltas, gripper) == [2, 3, 4, 5]


# ---- executing STD in the real env (MuJoCo physics and EGL rendering) ----


@pytest.fixture(scope="module")
def pick_demo():
    from ela.sim.env import TabletopEnv

    env = TabletopEnv(task="pick_up", image_size=48)
    obs, _ = env.reset(seed=0)
    start, start_rgb, ids, success = env.get_state(), obs["rgb"].copy(), [], False
    while not success and env.steps < env.max_steps:
        action = env.teleop_action()
        _, _, success, _, _ = env.step(action.id)
        ids.append(action.id)
    assert success, "the scripted teleoperator should pick the object up"
    yield env, start, start_rgb, ids
    env.close()


def test_augmented_trajectories_record_recoveries_not_deviations(pick_demo):
    from ela.sim.cliprt.std import augment_demonstration

    env, start, start_rgb, ids = pick_demo
    cfg = StdConfig(trajectories=2, seed=3)
    trajectories = augment_demonstration(env, start, ids, cfg)
    assert [t.index for t in trajectories] == [0, 1]
    assert any(t.success for t in trajectories)
    for t in trajectories:
        executed = t.plan[: t.steps]
        recorded = [s for s in executed if s.record]
        assert [s.action_id for s in t.samples] == [s.action_id for s in recorded]
        assert "deviation" not in {s.kind for s in t.samples}
        assert any(s.kind == "recovery" for s in t.samples)
        assert np.array_equal(t.samples[0].rgb, start_rgb)  # every trajectory starts from the demo's start
        assert all(s.instruction == t.samples[0].instruction != "" for s in t.samples)
        assert t.samples[0].rgb.shape == (48, 48, 3) and t.samples[0].proprio.shape == (13,)
    again = augment_demonstration(env, start, ids, cfg)
    assert [s.action_id for s in again[0].samples] == [s.action_id for s in trajectories[0].samples]


def test_start_holding_an_object():
    # place: the episode starts closed; carry left, lower, open, raise
    ids = [15, 18, 49, 22]
    deltas, gripper = arrays_from_actions(ids, initial_gripper=CLOSED)
    assert gripper.tolist() == [CLOSED, CLOSED, OPEN, OPEN]
    assert find_waypoints(deltas, gripper, initial_gripper=CLOSED) == [2, 3, 4]
    assert find_waypoints(deltas, gripper) == [0, 2, 3, 4]  # read as open at the start, step 1 "closes"
    plan = plan_trajectory(deltas, gripper, random.Random(0), initial_gripper=CLOSED)
    assert [s.action_id for s in plan if s.kind == "gripper"] == [49]


def test_lift_first_orders_each_segment():
    deltas, _ = arrays_from_actions([6, 6, 14, 22, 22, 2, 18, 18, 12])  # one segment per z direction
    gripper = [OPEN] * 9
    plan = plan_trajectory(
        deltas, gripper, random.Random(0), StdConfig(recovery_prob=0.0), order="lift_first"
    )
    for seg in {s.segment for s in plan}:
        dz = [np.sign(_arm(s.action_id)[2]) for s in plan if s.segment == seg]
        assert dz == sorted(dz, reverse=True), dz  # rises, then level moves, then descents
    with pytest.raises(ValueError, match="order='sideways'"):
        plan_trajectory(deltas, gripper, random.Random(0), order="sideways")


def test_place_task_plans_start_closed():
    from ela.sim.cliprt.std import augment_demonstration
    from ela.sim.env import TabletopEnv

    env = TabletopEnv(task="place_on", image_size=32)
    env.reset(seed=0)
    start, ids, success = env.get_state(), [], False
    while not success and env.steps < env.max_steps:
        action = env.teleop_action()
        _, _, success, _, _ = env.step(action.id)
        ids.append(action.id)
    (trajectory,) = augment_demonstration(env, start, ids, StdConfig(trajectories=1))
    env.close()
    assert success and trajectory.success
    assert [s.action_id for s in trajectory.plan if s.kind == "gripper"] == [49]  # open to let go; no close


# ---- task constraints: approach and departure waypoints, held segments, rotation order ----

from ela.sim.cliprt.std import (  # noqa: E402
    StdConstraints,
    approach_starts,
    constrained_waypoints,
    departure_ends,
)


def _drawer_demo():
    # forward, right, lower, forward x3 into the handle, close, pull back x2
    deltas = _steps(
        (0, 0.1), (1, -0.1), (2, -0.2), (0, 0.05), (0, 0.01), (0, 0.01), (-1, 0), (0, -0.05), (0, -0.05)
    )
    gripper = [OPEN] * 6 + [CLOSED] * 3
    return np.array(deltas), np.array(gripper)


def test_approach_starts_where_the_last_straight_run_begins():
    deltas, gripper = _drawer_demo()
    assert find_waypoints(deltas, gripper) == [6, 7, 9]
    assert approach_starts(deltas, gripper) == [3]  # before forward 5 + 1 + 1 cm into the handle
    # a run that makes up its whole segment (the pull, the close) adds nothing
    assert constrained_waypoints(deltas, gripper, StdConstraints(approach_waypoints=True)) == [3, 6, 7, 9]
    assert constrained_waypoints(deltas, gripper, StdConstraints()) == find_waypoints(deltas, gripper)


def test_a_run_is_one_axis_one_way():
    # lower, forward 5 cm, left 1 cm, forward 1 cm twice: the run into the final state is the last two
    deltas = _steps((2, -0.1), (0, 0.05), (1, 0.01), (0, 0.01), (0, 0.01))
    assert approach_starts(deltas, [OPEN] * 5) == [3]  # the left step ends the run
    after_a_pause = _steps((2, -0.1), (-1, 0), (0, 0.05))
    assert approach_starts(after_a_pause, [OPEN] * 3) == [2]  # a zero step moves no axis: it ends the run


def test_departure_ends_after_the_gripper_change():
    # close, lower x2 to the travel height, forward, left, then down onto the lid
    deltas = np.array(_steps((-1, 0), (2, -0.05), (2, -0.01), (0, 0.2), (1, 0.1), (2, -0.1)))
    gripper = [CLOSED] * 6
    assert find_waypoints(deltas, gripper) == [0, 6]
    assert departure_ends(deltas, gripper) == [3]
    both = StdConstraints(approach_waypoints=True, departure_waypoints=True)
    assert constrained_waypoints(deltas, gripper, both) == [0, 3, 5, 6]
    plan = plan_trajectory(deltas, gripper, random.Random(0), StdConfig(recovery_prob=0.0), constraints=both)
    assert [s.kind for s in plan][0] == "gripper"
    for seg, (a, w) in enumerate(split_segments([0, 3, 5, 6])):
        moved = np.sum([_arm(s.action_id) for s in plan if s.segment == seg], axis=0)
        assert moved == pytest.approx(deltas[a:w].sum(axis=0), abs=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_constrained_plans_reach_every_waypoint_and_replay_held_segments(seed):
    deltas, gripper = _drawer_demo()
    limits = StdConstraints(approach_waypoints=True, hold_replays=True)
    plan = plan_trajectory(
        deltas, gripper, random.Random(seed), StdConfig(split_prob=0.5), constraints=limits
    )
    segments = split_segments(constrained_waypoints(deltas, gripper, limits))
    assert segments == [(0, 3), (3, 6), (6, 7), (7, 9)]
    for seg, (_, w) in enumerate(segments):
        done = [s for s in plan if s.segment <= seg]
        assert np.sum([_arm(s.action_id) for s in done], axis=0) == pytest.approx(deltas[:w].sum(axis=0))
    approach = [s for s in plan if s.segment == 1 and s.kind == "move"]
    assert {int(np.flatnonzero(_arm(s.action_id))[0]) for s in approach} == {0}  # straight on x
    held = [s for s in plan if s.segment == 3]
    assert [_arm(s.action_id).tolist() for s in held] == deltas[7:9].tolist()  # the pull, step by step
    assert all(s.kind == "move" and s.record for s in held)
    assert any(s.kind == "deviation" for s in plan if s.segment == 0)  # free motion still deviates


@pytest.mark.parametrize("seed", range(8))
def test_rotations_about_different_axes_keep_the_demo_order(seed):
    # roll 90, yaw 90 (as when pointing the gripper at a drawer handle), then forward and lower
    deltas, gripper = arrays_from_actions([VOCAB.find("roll", 90.0).id, VOCAB.find("yaw", 90.0).id, 6, 18])
    plan = plan_trajectory(deltas, gripper, random.Random(seed), StdConfig(split_prob=0.5, recovery_prob=0.0))
    turns = [VOCAB[s.action_id].axis for s in plan if VOCAB[s.action_id].axis in ("roll", "pitch", "yaw")]
    assert turns == sorted(turns, key=("roll", "yaw").index) and set(turns) == {"roll", "yaw"}
    assert np.sum([_arm(s.action_id) for s in plan], axis=0) == pytest.approx(deltas.sum(axis=0))


def test_tasks_declare_their_constraints():
    from ela.sim.tasks import TASKS

    assert all(isinstance(t.std, StdConstraints) for t in TASKS.values())
    assert TASKS["open_drawer"].std.hold_replays and TASKS["open_drawer"].std.approach_waypoints
    assert TASKS["open_trash_can"].std.approach_waypoints
    assert TASKS["close_laptop"].std.departure_waypoints
    assert TASKS["pick_up"].std == StdConstraints()  # free motion between the paper's waypoints


def test_open_drawer_trajectories_keep_the_handle():
    from ela.sim.cliprt.std import augment_demonstration
    from ela.sim.env import TabletopEnv

    env = TabletopEnv(task="open_drawer", image_size=32)
    env.reset(seed=12000)
    start, ids, success = env.get_state(), [], False
    while not success and env.steps < env.max_steps:
        action = env.teleop_action()
        _, _, success, _, _ = env.step(action.id)
        ids.append(action.id)
    trajectories = augment_demonstration(env, start, ids, StdConfig(seed=7919 * 120))
    env.close()
    assert success and [t.success for t in trajectories] == [True, True, True]
    deltas, gripper = arrays_from_actions(ids)
    segments = split_segments(constrained_waypoints(deltas, gripper, env.task.std))
    for t in trajectories:
        for seg, (a, w) in enumerate(segments):
            if (gripper[a:w] < 0.5).all():  # the close and the held pulls replay the demo
                assert [s.action_id for s in t.plan if s.segment == seg] == ids[a:w]
