"""The language action vocabulary of CLIP-RT (PAPER.md Fig. 5.3, Sec. 5.3.2).

Each `Action` is one natural-language supervision ("move arm back by 20cm") with its end-effector
delta in the command layout of sim/world/arm.py: (dx, dy, dz in m; droll, dpitch, dyaw in deg; gripper).
The gripper element is 0 (close), 1 (open) or None (keep the gripper as it is) — every motion action
keeps it, so a motion never opens or drops what the gripper holds.

Which vocabulary a run uses is configuration: :func:`load_vocabulary` reads an actions file (the
shipped ``data/actions.yaml`` by default) and ``Vocabulary.records()`` is the plain data a policy
checkpoint stores, from which ``Vocabulary.from_records`` rebuilds it. ``Vocabulary.nearest`` is the one
delta -> action conversion, in either unit system, named by ``units``: the vocabulary's own (m, deg,
gripper target) or Open X-Embodiment's (m, rad, gripper change), which is how CLIP-RT turns 7-D
actions into language supervision for pretraining.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

DEFAULT_YAML = Path(__file__).parent / "data" / "actions.yaml"
AXES = ("x", "y", "z", "roll", "pitch", "yaw")
POSITION_WEIGHT = 0.7854 / 0.1  # rad per m: 0.1 m weighs like 0.7854 rad (45 deg), Sec. 5.3.2
POSITION_STEPS_M = (0.01, 0.05, 0.10, 0.20)  # m, the vocabulary's translation steps
ROTATION_STEPS_DEG = (5.0, 15.0, 45.0, 90.0)  # deg, the vocabulary's rotation steps
UNITS = {
    "vocab": "dx, dy, dz m; droll, dpitch, dyaw deg, clockwise positive; gripper target 0 / 1 / None",
    "oxe": "dx, dy, dz m; droll, dpitch, dyaw rad, right-handed; gripper change +1 / -1 / 0",
}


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


def _parse_entry(path: Path | str, index: int, entry: object) -> Action:
    where = f"{path}: actions[{index}]"
    if not isinstance(entry, Mapping) or set(entry) != {"id", "text", "delta"}:
        raise ValueError(f"{where}: expected a mapping with keys id, text, delta, got {entry!r}")
    aid, text, delta = entry["id"], entry["text"], entry["delta"]
    if isinstance(aid, bool) or not isinstance(aid, int) or aid < 0:
        raise ValueError(f"{where}: id={aid!r}, expected an integer >= 0")
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"{where}: text={text!r}, expected a non-empty string")
    if not isinstance(delta, (list, tuple)) or len(delta) != 7:
        raise ValueError(f"{where} ({text!r}): delta={delta!r}, expected a list of 7 numbers")
    for k, v in enumerate(delta[:6]):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{where} ({text!r}): delta[{k}]={v!r}, expected a finite number")
    if delta[6] not in (None, 0, 1):
        raise ValueError(f"{where} ({text!r}): delta[6]={delta[6]!r}, expected 0 (close), 1 (open) or null")
    grip = None if delta[6] is None else float(delta[6])
    return Action(aid, text.strip(), tuple(float(v) for v in delta[:6]) + (grip,))


class Vocabulary:
    """An ordered set of language actions with unique ids; `Vocabulary.default()` is the paper's 50."""

    def __init__(self, actions: Sequence[Action], source: str = "<memory>"):
        self.actions = list(actions)
        self.source = source
        self.by_id = {a.id: a for a in self.actions}
        self.by_text = {a.text: a for a in self.actions}
        if len(self.by_id) != len(self.actions):
            ids = [a.id for a in self.actions]
            raise ValueError(f"{source}: ids {sorted({i for i in ids if ids.count(i) > 1})} appear twice")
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
    def from_records(cls, records: Sequence[Mapping], source: str = "<records>") -> Vocabulary:
        """The vocabulary of :meth:`records` (e.g. stored in a policy checkpoint); errors name ``source``."""
        if isinstance(records, (str, bytes)) or not isinstance(records, Sequence) or not records:
            raise ValueError(f"{source}: expected a non-empty list of {{id, text, delta}} actions")
        return cls([_parse_entry(source, i, e) for i, e in enumerate(records)], source=source)

    @classmethod
    def default(cls) -> Vocabulary:
        """The 50 supervisions of Fig. 5.3 (sim/cliprt/data/actions.yaml)."""
        return load_vocabulary()

    def records(self) -> list[dict]:
        """The actions as plain data, ``[{"id", "text", "delta": [7 values]}, ...]`` in order."""
        return [{"id": a.id, "text": a.text, "delta": list(a.delta)} for a in self.actions]

    def __len__(self) -> int:
        return len(self.actions)

    def __getitem__(self, action_id: int) -> Action:
        try:
            return self.by_id[action_id]
        except KeyError:
            raise KeyError(f"{self.source}: no action id {action_id!r}; known ids {self.ids}") from None

    @property
    def texts(self) -> list[str]:
        """The action texts in vocabulary order."""
        return [a.text for a in self.actions]

    @property
    def ids(self) -> list[int]:
        """The action ids in vocabulary order (the order of :attr:`texts`)."""
        return [a.id for a in self.actions]

    @property
    def close_id(self) -> int:
        """The id of the action that closes the gripper (gripper target 0)."""
        return self.find("gripper", 0.0).id

    @property
    def open_id(self) -> int:
        """The id of the action that opens the gripper (gripper target 1)."""
        return self.find("gripper", 1.0).id

    def find(self, axis: str, amount: float) -> Action:
        """The single-axis action moving `axis` by exactly `amount` (m or deg, signed)."""
        for a in self.actions:
            if a.axis == axis and math.isclose(a.amount, amount, abs_tol=1e-9):
                return a
        raise KeyError(f"{self.source}: no action moves {axis} by {amount}")

    def nearest(
        self, delta: Sequence[float | None], units: str = "vocab", allow_none: bool = False
    ) -> Action | None:
        """The action whose delta is closest to the 7-element ``delta``, given in ``units``:

        - ``"vocab"``: the vocabulary's layout (dx, dy, dz m; droll, dpitch, dyaw deg, clockwise
          positive; gripper target 0 close / 1 open / None keep);
        - ``"oxe"``: an Open X-Embodiment 7-D action (see :func:`oxe_to_vocab`: m; rad, right-handed;
          gripper change), converted to the vocabulary's layout first.

        A set gripper element picks the nearest gripper action; otherwise distances compare the six
        motion elements with positions scaled so that 0.1 m weighs like 45 deg (0.7854 rad, Sec.
        5.3.2). ``allow_none``: None when standing still is nearer than every motion action, i.e. a
        motion below half the smallest step has no supervision (how executed steps are labelled).
        """
        if units not in UNITS:
            raise ValueError(f"nearest: units={units!r}, expected one of {list(UNITS)}")
        if units == "oxe":
            delta = oxe_to_vocab(delta)
        if len(delta) != 7:
            raise ValueError(f"nearest: expected a 7-element delta, got {len(delta)}: {delta!r}")
        if delta[6] is not None:
            grippers = [a for a in self.actions if a.is_gripper]
            return min(grippers, key=lambda a: abs(a.delta[6] - float(delta[6])))
        scaled = _scaled(delta)
        dist = np.linalg.norm(self._motion_scaled - scaled, axis=1)
        best = int(np.argmin(dist))
        if allow_none and np.linalg.norm(scaled) < dist[best]:
            return None
        return self._motion[best]


def _scaled(delta: Sequence[float | None]) -> np.ndarray:
    """Motion part of a vocabulary-layout delta in comparable units (positions weighted, deg -> rad)."""
    d = np.array([float(v) for v in delta[:6]])
    return np.concatenate([d[:3] * POSITION_WEIGHT, np.radians(d[3:6])])


def oxe_to_vocab(delta: Sequence[float]) -> tuple[float, float, float, float, float, float, float | None]:
    """An Open X-Embodiment style 7-D action in the vocabulary's layout.

    delta: (dx, dy, dz in m; droll, dpitch, dyaw in rad, right-handed about the world x, y, z axes;
    gripper change: +1 opened, -1 closed, 0 none). Returns (dx, dy, dz m; droll, dpitch, dyaw deg,
    clockwise positive; gripper target 1 open / 0 close when |change| >= 0.5, else None). Signs follow
    the vocabulary: roll and pitch keep theirs; a right-handed (counterclockwise seen from above) yaw
    is a counterclockwise yaw, i.e. a negative vocabulary yaw. ValueError unless 7 finite numbers.
    """
    d = np.asarray(delta, dtype=float)
    if d.shape != (7,) or not np.all(np.isfinite(d)):
        raise ValueError(f"oxe_to_vocab: expected 7 finite numbers, got {list(delta)!r}")
    gripper = 1.0 if d[6] >= 0.5 else 0.0 if d[6] <= -0.5 else None
    roll, pitch, yaw = (math.degrees(v) for v in d[3:6])
    return (float(d[0]), float(d[1]), float(d[2]), roll, pitch, -yaw, gripper)


@functools.cache
def _load(path: str) -> Vocabulary:
    return Vocabulary.from_yaml(path)


def load_vocabulary(path: str | Path = "") -> Vocabulary:
    """The action vocabulary of the actions file ``path`` (the layout of ``data/actions.yaml``); ""
    means the shipped one, the 50 actions of Fig. 5.3. Read once per file; errors name the file."""
    return _load(str(Path(path).expanduser().resolve()) if str(path) else str(DEFAULT_YAML))


COMMAND_NAMES = ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper")  # the 7-D command's fields


def command_7d(command: Sequence[float | None], gripper_after: float) -> np.ndarray:
    """[7] float32: an executed step's command in the vocabulary layout with an absolute gripper.

    command: the 7 values of the vocabulary layout, or the env's 8 (with the wrist rotation before the
    gripper, folded into dyaw as ``TabletopEnv`` does when it names the step's action). The gripper
    becomes the state commanded after the step, ``gripper_after`` (``Arm.gripper_target``: open above
    0.5, else closed, a squeeze past closed included), so a "keep" reads as the state it kept: what a
    dataset of absolute gripper targets (LeRobot's) expects.
    """
    values = list(command)
    if len(values) not in (7, 8):
        raise ValueError(f"command {values!r}: expected 7 or 8 values")
    motion = [float(v) for v in values[:6]]
    if len(values) == 8:
        motion[5] += float(values[6] or 0.0)
    return np.array([*motion, 1.0 if gripper_after > 0.5 else 0.0], dtype=np.float32)
