"""The language action vocabulary of CLIP-RT (PAPER.md Fig. 5.3, Sec. 5.3.2).

Each `Action` is one natural-language supervision ("move arm back by 20cm") with its end-effector
delta in the command layout of sim/world/arm.py: (dx, dy, dz in m; droll, dpitch, dyaw in deg; gripper).
The gripper element is 0 (close), 1 (open) or None (keep the gripper as it is) — every motion action
keeps it, so a motion never opens or drops what the gripper holds.

`supervision_from_delta` turns an Open X-Embodiment style 7-D action into a supervision id
(the conversion CLIP-RT uses to pretrain with language supervision).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

DEFAULT_YAML = Path(__file__).parent / "data" / "actions.yaml"
AXES = ("x", "y", "z", "roll", "pitch", "yaw")
POSITION_WEIGHT = 0.7854 / 0.1  # rad per m: 0.1 m weighs like 0.7854 rad (45 deg), Sec. 5.3.2
POSITION_STEPS_M = (0.01, 0.05, 0.10, 0.20)  # m, the vocabulary's translation steps
ROTATION_STEPS_DEG = (5.0, 15.0, 45.0, 90.0)  # deg, the vocabulary's rotation steps
CLOSE_ID, OPEN_ID = 48, 49  # "close gripper", "open gripper" in the default vocabulary


@dataclass(frozen=True)
class Action:
    """One language action: id, its text, and its delta (dx, dy, dz m; droll, dpitch, dyaw deg; gripper)."""

    id: int
    text: str
    delta: tuple[float, float, float, float, float, float, float | None]

    @property
    def is_gripper(self) -> bool:
        """True for "close/open gripper" (the gripper element is set)."""
        return self.delta[6] is not None

    @property
    def axis(self) -> str | None:
        """The one axis this action moves ('x', ..., 'yaw'), 'gripper', or None for a compound delta."""
        if self.is_gripper:
            return "gripper"
        moving = [i for i in range(6) if self.delta[i] != 0.0]
        return AXES[moving[0]] if len(moving) == 1 else None

    @property
    def amount(self) -> float:
        """Signed size along `axis` (m or deg); the gripper target for gripper actions."""
        if self.is_gripper:
            return float(self.delta[6])
        axis = self.axis
        return float(self.delta[AXES.index(axis)]) if axis else 0.0


def _parse_entry(path: Path, index: int, entry: object) -> Action:
    where = f"{path}: actions[{index}]"
    if not isinstance(entry, dict) or set(entry) != {"id", "text", "delta"}:
        raise ValueError(f"{where}: expected a mapping with keys id, text, delta, got {entry!r}")
    aid, text, delta = entry["id"], entry["text"], entry["delta"]
    if aid != index:
        raise ValueError(f"{where}: id={aid!r}, expected {index} (ids count up from 0 in file order)")
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"{where}: text={text!r}, expected a non-empty string")
    if not isinstance(delta, list) or len(delta) != 7:
        raise ValueError(f"{where} ({text!r}): delta={delta!r}, expected a list of 7 numbers")
    for k, v in enumerate(delta[:6]):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{where} ({text!r}): delta[{k}]={v!r}, expected a finite number")
    if delta[6] not in (None, 0, 1):
        raise ValueError(f"{where} ({text!r}): delta[6]={delta[6]!r}, expected 0 (close), 1 (open) or null")
    grip = None if delta[6] is None else float(delta[6])
    return Action(aid, text.strip(), tuple(float(v) for v in delta[:6]) + (grip,))


class Vocabulary:
    """An ordered set of language actions; `Vocabulary.default()` is the paper's 50."""

    def __init__(self, actions: Sequence[Action], source: str = "<memory>"):
        self.actions = list(actions)
        self.source = source
        self.by_id = {a.id: a for a in self.actions}
        self.by_text = {a.text: a for a in self.actions}
        if len(self.by_text) != len(self.actions):
            raise ValueError(f"{source}: two actions share a text")
        self._motion = [a for a in self.actions if not a.is_gripper]
        self._motion_scaled = np.array([_scaled(a.delta) for a in self._motion]).reshape(-1, 6)

    @classmethod
    def from_yaml(cls, path: str | Path) -> Vocabulary:
        """Load `actions: [{id, text, delta}, ...]`; errors name the file and the entry."""
        path = Path(path)
        try:
            doc = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as e:
            raise ValueError(f"{path}: cannot read the action vocabulary: {e}") from e
        if not isinstance(doc, dict) or not isinstance(doc.get("actions"), list) or not doc["actions"]:
            raise ValueError(f"{path}: expected a top-level key 'actions' with a non-empty list")
        return cls([_parse_entry(path, i, e) for i, e in enumerate(doc["actions"])], source=str(path))

    @classmethod
    def default(cls) -> Vocabulary:
        """The 50 supervisions of Fig. 5.3 (sim/cliprt/data/actions.yaml)."""
        return _default()

    def __len__(self) -> int:
        return len(self.actions)

    def __getitem__(self, action_id: int) -> Action:
        try:
            return self.by_id[action_id]
        except KeyError:
            raise KeyError(
                f"{self.source}: no action id {action_id!r}; known ids 0..{len(self) - 1}"
            ) from None

    @property
    def texts(self) -> list[str]:
        """The action texts in id order."""
        return [a.text for a in self.actions]

    def find(self, axis: str, amount: float) -> Action:
        """The single-axis action moving `axis` by exactly `amount` (m or deg, signed)."""
        for a in self.actions:
            if a.axis == axis and math.isclose(a.amount, amount, abs_tol=1e-9):
                return a
        raise KeyError(f"{self.source}: no action moves {axis} by {amount}")

    def nearest(self, delta: Sequence[float | None]) -> Action:
        """The action whose delta is closest to `delta` (vocabulary layout: m, deg, gripper or None).

        A set gripper element picks the nearest gripper action; otherwise distances compare the
        six motion elements with positions scaled so that 0.1 m weighs like 45 deg."""
        if len(delta) != 7:
            raise ValueError(f"nearest: expected a 7-element delta, got {len(delta)}: {delta!r}")
        if delta[6] is not None:
            grippers = [a for a in self.actions if a.is_gripper]
            return min(grippers, key=lambda a: abs(a.delta[6] - float(delta[6])))
        dist = np.linalg.norm(self._motion_scaled - _scaled(delta), axis=1)
        return self._motion[int(np.argmin(dist))]


def _scaled(delta: Sequence[float | None]) -> np.ndarray:
    """Motion part of a vocabulary-layout delta in comparable units (positions weighted, deg -> rad)."""
    d = np.array([float(v) for v in delta[:6]])
    return np.concatenate([d[:3] * POSITION_WEIGHT, np.radians(d[3:6])])


@functools.cache
def _default() -> Vocabulary:
    return Vocabulary.from_yaml(DEFAULT_YAML)


def supervision_from_delta(delta: Sequence[float]) -> int | None:
    """The supervision id (0-49, Fig. 5.3 order) of an Open X-Embodiment style 7-D action, or None.

    delta: (dx, dy, dz in m; droll, dpitch, dyaw in rad, right-handed about the world x, y, z axes;
    gripper change: +1 opened, -1 closed, 0 none). A gripper change (|g| >= 0.5) takes precedence.
    Otherwise the dominant entry is the largest of |dx|, |dy|, |dz| scaled by 0.7854 rad / 0.1 m and
    |droll|, |dpitch|, |dyaw|; its magnitude is binned to the nearest step (1/5/10/20 cm or
    5/15/45/90 deg). Below half the smallest step (0.5 cm, 2.5 deg) there is no supervision: None.
    Signs follow the vocabulary (clockwise positive): roll and pitch keep their sign; a right-handed
    (counterclockwise seen from above) yaw is a counterclockwise yaw, i.e. a negative vocabulary yaw.
    """
    d = np.asarray(delta, dtype=float)
    if d.shape != (7,) or not np.all(np.isfinite(d)):
        raise ValueError(f"supervision_from_delta: expected 7 finite numbers, got {list(delta)!r}")
    if d[6] >= 0.5:
        return OPEN_ID
    if d[6] <= -0.5:
        return CLOSE_ID
    scaled = np.concatenate([d[:3] * POSITION_WEIGHT, d[3:6]])
    k = int(np.argmax(np.abs(scaled)))
    if k < 3:
        value, steps = d[k], POSITION_STEPS_M
    else:
        value, steps = math.degrees(d[k]) * (-1.0 if k == 5 else 1.0), ROTATION_STEPS_DEG
    if abs(value) < steps[0] / 2:
        return None
    step = min(steps, key=lambda s: abs(abs(value) - s))
    return Vocabulary.default().find(AXES[k], math.copysign(step, value)).id
