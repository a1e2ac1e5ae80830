"""Stochastic trajectory diversification (STD, §5.3.3, Fig. 5.5): waypoints and augmented action plans.

A waypoint is a state where (1) the gripper changes (open -> close, close -> open) or (2) the cumulative
progress along some axis of the delta positions or orientations reverses. The diversification phase
builds an alternative action sequence towards each waypoint from the Fig. 5.3 vocabulary (the segment's
net displacement cut into vocabulary steps, sometimes split into smaller ones, in a random order). The
recovery phase, within the last K = 3 steps before a waypoint, deviates with a random action and
recovers with its reversal; only the recovery action (and the image at the deviated state) is recorded.
``plan_trajectory`` gives one such plan as vocabulary ids; ``augment_demonstration`` runs plans in the env.

Only free motion is diversified. Rotations about different axes keep the demonstration's order (they do
not commute), and a task's ``StdConstraints`` marks what else is not free: the straight run into a
contact (a handle, a lid's tab), the run to a travel height, a pull while holding an articulated part.

States are numbered as in an episode: state 0 is the start, state t the state after step t (t = 1..T).
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ela.platform.checks import at_least, probability
from ela.sim.cliprt.actions import AXES, POSITION_STEPS_M, ROTATION_STEPS_DEG, Vocabulary, command_7d

ARM_DIMS = 6  # dx, dy, dz (m); droll, dpitch, dyaw (deg)
INITIAL_GRIPPER = 1.0  # the gripper before step 1: open


ArrayLike = Sequence[float] | Sequence[Sequence[float]] | np.ndarray


def find_waypoints(
    deltas: ArrayLike, gripper: ArrayLike, initial_gripper: float = INITIAL_GRIPPER
) -> list[int]:
    """The sorted indices of the waypoint states of a demonstration of T steps.

    deltas: [T, 6] the arm part of each step (dx, dy, dz in metres; droll, dpitch, dyaw in degrees).
    gripper: [T] the gripper after each step (1 open, 0 closed); before step 1 it is
    ``initial_gripper`` (open unless the task starts holding something).

    A state t < T is a waypoint when step t + 1 changes the gripper, or moves some axis against the
    direction of that axis's last nonzero motion (in steps 1..t). The final state T always is one.
    Raises ValueError for mismatched or malformed shapes.
    """
    d = np.asarray(deltas, dtype=float)
    g = np.asarray(gripper, dtype=float)
    if d.ndim != 2 or d.shape[1] != ARM_DIMS:
        raise ValueError(
            f"deltas: expected shape [T, {ARM_DIMS}] (dx, dy, dz, droll, dpitch, dyaw), got {d.shape}"
        )
    if g.shape != (d.shape[0],):
        raise ValueError(f"gripper: expected shape [{d.shape[0]}] (one value per step), got {g.shape}")
    if d.shape[0] == 0:
        raise ValueError("deltas: a demonstration needs at least one step (T >= 1)")
    if not (np.isfinite(d).all() and np.isfinite(g).all()):
        raise ValueError("deltas and gripper must be finite numbers")
    steps = d.shape[0]
    waypoints = []
    last_sign = np.zeros(ARM_DIMS)  # the sign of each axis's last nonzero motion, 0 = none yet
    before = float(initial_gripper)
    for t in range(steps):  # step t + 1 leaves state t
        sign = np.sign(d[t])
        reverses = bool(np.any((sign != 0) & (last_sign != 0) & (sign != last_sign)))
        if g[t] != before or reverses:
            waypoints.append(t)
        last_sign = np.where(sign != 0, sign, last_sign)
        before = g[t]
    waypoints.append(steps)
    return waypoints


def split_segments(waypoints: Sequence[int], start: int = 0) -> list[tuple[int, int]]:
    """The (first state, waypoint state) pairs that lead to each waypoint, in order.

    ``split_segments([2, 5])`` is ``[(0, 2), (2, 5)]``: steps 1-2 lead from the start to waypoint 2,
    steps 3-5 from there to waypoint 5. A waypoint at the start state (e.g. the gripper closes first)
    gives no segment. Raises ValueError if the waypoints are not strictly increasing from ``start``.
    """
    points = [int(w) for w in waypoints]
    if any(b <= a for a, b in zip(points, points[1:], strict=False)) or (points and points[0] < start):
        raise ValueError(f"waypoints {points}: expected strictly increasing states >= {start}")
    segments = []
    previous = start
    for w in points:
        if w > previous:
            segments.append((previous, w))
        previous = w
    return segments


@dataclass(frozen=True)
class StdConstraints:
    """Where a task's motion is not free (§5.3.3 diversifies the free motion between waypoints only).

    A task states these (``Task.std``); the default adds nothing to the paper's waypoints.
    """

    # The demonstration's last straight run into each waypoint (the steps before it that all move one
    # axis one way, e.g. forward into a drawer handle) starts at a waypoint of its own, the pre-contact
    # state: free motion reaches it by any path, the run itself stays on its axis.
    approach_waypoints: bool = False
    # The demonstration's first straight run out of each waypoint (after its gripper change, if any; e.g.
    # down to the height the arm travels at) ends at a waypoint of its own.
    departure_waypoints: bool = False
    # Segments moved with the gripper closed on an articulated part (pulling a handle) replay the
    # demonstration's steps in order, without splits or deviations: a detour there tears the grasp.
    hold_replays: bool = False


def _run_length(d: np.ndarray, steps: range) -> int:
    """How many of ``steps`` (indices into ``d``, in the order given) in a row move exactly one axis,
    the same axis in the same direction."""
    direction, n = None, 0
    for t in steps:
        moved = np.flatnonzero(d[t])
        step = (int(moved[0]), float(np.sign(d[t, moved[0]]))) if len(moved) == 1 else None
        if step is None or direction not in (None, step):
            break
        direction, n = step, n + 1
    return n


def approach_starts(
    deltas: ArrayLike, gripper: ArrayLike, initial_gripper: float = INITIAL_GRIPPER
) -> list[int]:
    """The states where the last straight run into each waypoint begins (see ``StdConstraints``).

    deltas [T, 6] and gripper [T] as in ``find_waypoints``. A run is the longest block of steps just
    before a waypoint that each move exactly one axis, the same axis in the same direction; a run that
    makes up its whole segment adds nothing.
    """
    d = np.asarray(deltas, dtype=float)
    starts = []
    for a, w in split_segments(find_waypoints(d, gripper, initial_gripper)):
        start = w - _run_length(d, range(w - 1, a - 1, -1))
        if a < start < w:
            starts.append(start)
    return starts


def departure_ends(
    deltas: ArrayLike, gripper: ArrayLike, initial_gripper: float = INITIAL_GRIPPER
) -> list[int]:
    """The states where the first straight run out of each waypoint ends (see ``StdConstraints``).

    deltas [T, 6] and gripper [T] as in ``find_waypoints``. The run starts after the segment's gripper
    change, if any; a run that makes up the rest of its segment adds nothing.
    """
    d, g = np.asarray(deltas, dtype=float), np.asarray(gripper, dtype=float)
    waypoints = find_waypoints(d, g, initial_gripper)
    ends = []
    for a, w in split_segments(waypoints):
        before = initial_gripper if a == 0 else g[a - 1]
        first = a + 1 if g[a] != before and not d[a].any() else a  # step a + 1 only turns the gripper
        end = first + _run_length(d, range(first, w))
        if first < end < w:
            ends.append(end)
    return ends


def constrained_waypoints(
    deltas: ArrayLike,
    gripper: ArrayLike,
    constraints: StdConstraints,
    initial_gripper: float = INITIAL_GRIPPER,
) -> list[int]:
    """``find_waypoints`` plus the waypoints that ``constraints`` adds (sorted state indices)."""
    waypoints = set(find_waypoints(deltas, gripper, initial_gripper))
    if constraints.approach_waypoints:
        waypoints |= set(approach_starts(deltas, gripper, initial_gripper))
    if constraints.departure_waypoints:
        waypoints |= set(departure_ends(deltas, gripper, initial_gripper))
    return sorted(waypoints)


def arrays_from_actions(
    action_ids: Sequence[int], vocab: Vocabulary | None = None, initial_gripper: float = INITIAL_GRIPPER
) -> tuple[np.ndarray, np.ndarray]:
    """(deltas [T, 6] m/deg, gripper [T]) of an episode given as vocabulary ids, for ``find_waypoints``.

    A motion action keeps the gripper as it was (``initial_gripper`` before the first step).
    """
    vocab = vocab or Vocabulary.default()
    deltas = np.zeros((len(action_ids), ARM_DIMS))
    gripper = np.zeros(len(action_ids))
    state = float(initial_gripper)
    for t, aid in enumerate(action_ids):
        delta = vocab[int(aid)].delta
        deltas[t] = delta[:ARM_DIMS]
        state = state if delta[6] is None else float(delta[6])
        gripper[t] = state
    return deltas, gripper


# ---- the diversification and recovery plans ----


@dataclass
class StdConfig:
    """How STD augments one demonstration (§5.3.3)."""

    trajectories: int = at_least(0, default=3)  # augmented trajectories per demonstration (the paper adds 3)
    # K: the deviation happens within the last K steps before a waypoint
    recovery_window: int = at_least(1, default=3)
    recovery_prob: float = probability(default=1.0)  # chance that a segment gets one deviate-then-recover
    # chance that a vocabulary step is cut into smaller steps (10 cm -> 2 x 5 cm)
    split_prob: float = probability(default=0.3)
    deviation_max_m: float = at_least(0, default=0.05)  # largest translation used as a deviation, m
    deviation_max_deg: float = at_least(0, default=15.0)  # largest rotation used as a deviation, deg
    # "shuffle": any order; "lift_first": rises first, descents last in each segment (keeps clearance);
    # "alternate": attempts alternate lift_first, shuffle, ... (tasks differ in which one works)
    order: str = "alternate"
    deviate_down: bool = False  # allow downward deviations (False: deviations never press into objects)
    # plans tried per trajectory until one succeeds (the paper repeats until success)
    attempts: int = at_least(1, default=3)
    # base seed; trajectory i, attempt j of a demonstration uses seed + i + 1000 * j
    seed: int = at_least(0, default=0)


@dataclass(frozen=True)
class PlanStep:
    """One action of an augmented trajectory.

    action_id: the vocabulary id to execute. record: whether (image before, action) becomes a training
    sample (deviations are executed, not recorded). kind: "move", "gripper", "deviation" or "recovery".
    segment: the index of the waypoint segment it leads towards.
    """

    action_id: int
    record: bool
    kind: str
    segment: int


# A step cut into smaller vocabulary steps: m or deg -> the pieces.
_SPLITS = {0.2: (0.1, 0.1), 0.1: (0.05, 0.05), 0.05: (0.01,) * 5, 90.0: (45.0, 45.0), 45.0: (15.0,) * 3,
           15.0: (5.0,) * 3}  # fmt: skip


def decompose(
    total: Sequence[float], vocab: Vocabulary, rng: random.Random, split_prob: float = 0.0
) -> list[int]:
    """Vocabulary ids whose deltas add up to the arm displacement ``total``, in a random order.

    total: [6] dx, dy, dz (m); droll, dpitch, dyaw (deg). Each axis is cut greedily into the
    vocabulary's steps (20/10/5/1 cm, 90/45/15/5 deg); a remainder under half the smallest step is
    dropped. Each step is cut into smaller ones with probability ``split_prob``; the order is shuffled.
    """
    ids = []
    for axis, amount in enumerate(total):
        sign = 1.0 if amount > 0 else -1.0
        for step in _greedy_steps(axis, amount):
            cut = _SPLITS.get(step) if rng.random() < split_prob else None
            for piece in cut or (step,):
                ids.append(vocab.find(AXES[axis], sign * piece).id)
    rng.shuffle(ids)
    return ids


def _greedy_steps(axis: int, amount: float) -> list[float]:
    """``abs(amount)`` (m for axes 0-2, deg for 3-5) cut greedily into the vocabulary's steps, largest
    first; a remainder under half the smallest step is dropped."""
    steps = POSITION_STEPS_M if axis < 3 else ROTATION_STEPS_DEG
    remaining, pieces = abs(float(amount)), []
    while remaining >= steps[0] / 2:
        step = max((s for s in steps if s <= remaining + 1e-9), default=steps[0])
        pieces.append(step)
        remaining -= step
    return pieces


ORDERS = ("shuffle", "lift_first", "alternate")


def _ordered(ids: list[int], vocab: Vocabulary, order: str) -> list[int]:
    """``ids`` (already shuffled) in the plan order ``order`` (see ``StdConfig.order``)."""
    if order == "shuffle":
        return ids
    if order in (
        "lift_first",
        "alternate",
    ):  # stable: the shuffle stays among the horizontal moves and rotations
        return sorted(ids, key=lambda i: 1 - int(np.sign(vocab[i].delta[2])))
    raise ValueError(f"StdConfig.order={order!r}: expected one of {list(ORDERS)}")


def _rotations_in_demo_order(ids: list[int], demo: np.ndarray, vocab: Vocabulary) -> list[int]:
    """``ids`` with their rotation steps in the order the demonstration ``demo`` ([n, 6] m/deg, the
    segment's steps) first turned each axis; the other steps, and the slots the rotations take, stay.

    Rotations about different axes do not commute (roll 90 then yaw 90 points the gripper elsewhere
    than yaw 90 then roll 90), translations commute with them (the TCP stays put while turning).
    Segments that turn at most one axis come back unchanged.
    """
    first: dict[str, int] = {}  # rotation axis -> the first step that turns it
    for t, row in enumerate(demo):
        for k in np.flatnonzero(row[3:]):
            first.setdefault(AXES[3 + k], t)
    if len(first) < 2:
        return ids
    slots = [i for i, a in enumerate(ids) if vocab[a].axis in first]
    turns = sorted((ids[i] for i in slots), key=lambda a: first[vocab[a].axis])  # stable within an axis
    out = list(ids)
    for i, a in zip(slots, turns, strict=True):
        out[i] = a
    return out


def _demo_steps(demo: np.ndarray, vocab: Vocabulary) -> list[int]:
    """Vocabulary ids that repeat the demonstration's motion steps ``demo`` ([n, 6] m/deg) in order (a
    vocabulary step is itself; another displacement is cut as in ``decompose``, unshuffled)."""
    return [
        vocab.find(AXES[k], float(np.sign(row[k])) * step).id
        for row in demo
        for k in np.flatnonzero(row)
        for step in _greedy_steps(k, row[k])
    ]


def _deviation(vocab: Vocabulary, rng: random.Random, cfg: StdConfig) -> tuple[int, int]:
    """(deviation id, recovery id): a random small motion and the motion that reverses it."""
    small = [
        a
        for a in vocab.actions
        if a.axis in AXES
        and (cfg.deviate_down or a.delta[2] >= 0)
        and abs(a.amount) <= (cfg.deviation_max_m if AXES.index(a.axis) < 3 else cfg.deviation_max_deg) + 1e-9
    ]
    if not small:
        raise ValueError(
            f"StdConfig: no vocabulary motion within {cfg.deviation_max_m} m / {cfg.deviation_max_deg} deg"
        )
    action = rng.choice(small)
    return action.id, vocab.find(action.axis, -action.amount).id


def plan_trajectory(
    deltas: ArrayLike,
    gripper: ArrayLike,
    rng: random.Random,
    cfg: StdConfig | None = None,
    vocab: Vocabulary | None = None,
    initial_gripper: float = INITIAL_GRIPPER,
    order: str | None = None,
    constraints: StdConstraints | None = None,
) -> list[PlanStep]:
    """One augmented trajectory for a demonstration (``deltas`` [T, 6] m/deg, ``gripper`` [T] as in
    ``find_waypoints``): per waypoint segment, its gripper change (if any), then the segment's net arm
    displacement as shuffled vocabulary steps, with one deviate-then-recover in the last K of them.
    Executed from the demonstration's start state, it reaches each waypoint in turn (up to remainders
    below half the smallest step). ``order`` overrides ``cfg.order`` ("alternate" plans as "lift_first").
    ``constraints`` (the task's ``StdConstraints``) add waypoints and keep held segments as demonstrated.
    """
    cfg = cfg or StdConfig()
    vocab = vocab or Vocabulary.default()
    d, g = np.asarray(deltas, dtype=float), np.asarray(gripper, dtype=float)
    limits = constraints or StdConstraints()
    plan: list[PlanStep] = []
    for seg, (a, w) in enumerate(split_segments(constrained_waypoints(d, g, limits, initial_gripper))):
        before = initial_gripper if a == 0 else g[a - 1]
        if g[a] != before:  # only a segment's first step can change the gripper (it makes state a a waypoint)
            gripper_id = vocab.nearest([0.0] * 6 + [float(g[a])]).id
            plan.append(PlanStep(gripper_id, True, "gripper", seg))
        if limits.hold_replays and (g[a:w] < 0.5).all():  # held: the demonstration's own steps
            plan += [PlanStep(i, True, "move", seg) for i in _demo_steps(d[a:w], vocab)]
            continue
        ids = _ordered(decompose(d[a:w].sum(axis=0), vocab, rng, cfg.split_prob), vocab, order or cfg.order)
        ids = _rotations_in_demo_order(ids, d[a:w], vocab)
        moves = [PlanStep(i, True, "move", seg) for i in ids]
        if moves and rng.random() < cfg.recovery_prob:
            at = rng.randrange(max(0, len(moves) - cfg.recovery_window), len(moves))
            dev, rec = _deviation(vocab, rng, cfg)
            moves[at:at] = [PlanStep(dev, False, "deviation", seg), PlanStep(rec, True, "recovery", seg)]
        plan += moves
    return plan


# ---- executing plans in the env ----


@dataclass
class StdSample:
    """One recorded step of an augmented trajectory: the observation before the action, and the action."""

    rgb: np.ndarray  # [H, W, 3] uint8, the image at the state the action was taken from
    proprio: np.ndarray  # [13] float32, the env's proprioception at that state
    instruction: str  # the episode's instruction
    action_id: int  # the vocabulary id (the language supervision) taken there
    kind: str  # "move", "gripper" or "recovery"
    time_s: float = float("nan")  # sim time (s) of the observation, when the env has a clock
    command: np.ndarray | None = None  # [7] the action's command, absolute gripper (actions.command_7d)


@dataclass
class StdTrajectory:
    """One augmented trajectory: its plan, what was recorded, and whether the task succeeded."""

    index: int  # 0..trajectories-1; planned with seed cfg.seed + index
    plan: list[PlanStep]
    samples: list[StdSample]
    success: bool  # the task's success predicate when the trajectory ended
    steps: int  # actions executed (deviations included); fewer than the plan when success came early
    attempt: int = 0  # which of the cfg.attempts plans this is (the first that succeeded, else the last)


def augment_demonstration(
    env, start_state: dict, action_ids: Sequence[int], cfg: StdConfig | None = None
) -> list[StdTrajectory]:
    """``cfg.trajectories`` STD trajectories of a demonstration, executed in ``env``.

    env: an ``ela.sim.env.TabletopEnv`` (anything with ``reset_to(state) -> (obs, info)`` and
    ``step(action_id) -> (obs, reward, terminated, truncated, info)``). start_state: ``env.get_state()``
    at the demonstration's start. action_ids: the demonstration's vocabulary ids, in order.
    Each trajectory tries up to ``cfg.attempts`` plans and keeps the first that succeeds (else the last).
    The gripper at the start is read from the env's arm (``place_on`` starts holding the object), the
    constraints from the env's task (``task.std``, none if it has none).
    """
    cfg = cfg or StdConfig()
    vocab = getattr(env, "vocab", None) or Vocabulary.default()
    env.reset_to(start_state)
    initial = _gripper_now(env)
    constraints = getattr(getattr(env, "task", None), "std", None) or StdConstraints()
    deltas, gripper = arrays_from_actions(action_ids, vocab, initial)
    out = []
    for index in range(cfg.trajectories):
        for attempt in range(max(1, cfg.attempts)):
            rng = random.Random(cfg.seed + index + 1000 * attempt)
            order = ("lift_first", "shuffle")[attempt % 2] if cfg.order == "alternate" else cfg.order
            plan = plan_trajectory(deltas, gripper, rng, cfg, vocab, initial, order, constraints)
            samples, success, steps = run_plan(env, start_state, plan)
            if success:
                break
        out.append(StdTrajectory(index, plan, samples, success, steps, attempt))
    return out


def _gripper_now(env) -> float:
    """The commanded gripper (1 open, 0 closed) of the env's arm; open if the env does not say."""
    target = getattr(getattr(env, "arm", None), "gripper_target", None)
    return INITIAL_GRIPPER if target is None else float(round(target))


def run_plan(env, start_state: dict, plan: Sequence[PlanStep]) -> tuple[list[StdSample], bool, int]:
    """Execute ``plan`` from ``start_state``: (the recorded samples, success, actions executed).

    Stops as soon as the task succeeds; deviations are executed but not recorded.
    """
    obs, info = env.reset_to(start_state)
    vocab = getattr(env, "vocab", None) or Vocabulary.default()
    clock = getattr(env, "log_time_ns", None)
    samples: list[StdSample] = []
    success, steps = bool(info.get("success", False)), 0
    for step in plan:
        if success:
            break
        sample = None
        if step.record:
            proprio = np.asarray(obs["proprio"]).copy()
            time_s = clock() / 1e9 if clock is not None else float("nan")
            sample = StdSample(
                obs["rgb"].copy(), proprio, obs["instruction"], step.action_id, step.kind, time_s
            )
            samples.append(sample)
        obs, _, terminated, _, info = env.step(step.action_id)
        if sample is not None:
            sample.command = command_7d(vocab[step.action_id].delta, _gripper_now(env))
        success, steps = bool(terminated or info.get("success", False)), steps + 1
    return samples, success, steps
