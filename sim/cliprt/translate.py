"""Language teleoperation: natural-language supervision -> the 7-element end-effector command of Fig. 5.4.

The command is ``[dx, dy, dz, droll, dpitch, dyaw, dwrist]``: metres in the paper's frame (x away from the
viewer, y to the left, z up), then degrees in [-90, 90], positive = clockwise (prompt rule 4), and last the
rotation of the arm's last joint ("rotate the gripper"). The gripper's open/close is not in the 7-vector
(example 9 of Fig. 5.4 gives all zeros for "close the gripper"); it is a separate channel,
``Translation.gripper`` (1.0 open, 0.0 closed, None = no change).

``RuleTranslator`` is the offline default. It reads the signs and magnitudes of the prompt's examples:

* forward +x, back -x, left +y, right -y, up/raise +z, down/lower -z;
* roll left / clockwise +, roll right / counterclockwise -; tilt up -, tilt down +;
  yaw (and turn, swivel) left / counterclockwise -, right / clockwise +; the wrist ("rotate the gripper")
  like yaw;
* magnitudes: "a tiny bit" 0.01 m / 5 deg, "a bit" 0.05 m / 15 deg, plain 0.1 m / 45 deg,
  "a lot" 0.2 m / 90 deg (the steps of the Fig. 5.3 vocabulary); explicit numbers with cm, mm, m, inches,
  degrees or radians win over words.

``LLMTranslator`` (``ela.sim.cliprt.llm_translate``) sends the Fig. 5.4 prompt to an OpenAI-compatible
endpoint.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field

COMMAND_LEN = 7  # dx, dy, dz (m); droll, dpitch, dyaw, dwrist (deg)
MAX_ANGLE_DEG = 90.0  # prompt rules 2 and 3

# fmt: off
# Word magnitudes: (metres, degrees); plain = no magnitude word at all.
MAGNITUDES = {"tiny": (0.01, 5.0), "bit": (0.05, 15.0), "plain": (0.1, 45.0), "lot": (0.2, 90.0)}
# Levels are tried tiny, lot, bit, so that "a tiny bit" is tiny and "a bit" is bit.
_MAGNITUDE_PHRASES = {
    "tiny": ["ever so slightly", "the tiniest bit", "a very small amount", "a tiny amount", "a tiny bit",
             "a teeny bit", "a wee bit", "just a touch", "a smidgen", "a smidge", "tiny bit", "slightly",
             "a touch", "a hair", "a tad", "barely", "tiny", "smidge", "tad"],
    "lot": ["a great deal", "a long way", "a large amount", "quite a lot", "a whole lot", "a lot", "lots",
            "a ton", "significantly", "way", "much", "far", "plenty"],
    "bit": ["a little bit", "a small amount", "a little", "a bit", "somewhat", "a small", "little", "bit",
            "small"],
}
_LENGTH_UNITS = {"mm": 0.001, "millimeter": 0.001, "millimetre": 0.001, "cm": 0.01, "centimeter": 0.01,
                 "centimetre": 0.01, "m": 1.0, "meter": 1.0, "metre": 1.0, "inch": 0.0254, "inche": 0.0254}
_ANGLE_UNITS = {"deg": 1.0, "degree": 1.0, "rad": math.degrees(1.0), "radian": math.degrees(1.0)}
_NUMBER_WORDS = {w: i for i, w in enumerate((
    "zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve",
    "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen", "nineteen"))}
_TENS = {"twenty": 20, "thirty": 30, "forty": 40, "fifty": 50, "sixty": 60, "seventy": 70, "eighty": 80,
         "ninety": 90}

# Translation directions: word -> (axis, sign).
_MOVES = {
    **dict.fromkeys(["forward", "forwards", "ahead", "away", "further", "farther", "outward"], (0, 1)),
    **dict.fromkeys(["back", "backward", "backwards", "closer", "nearer", "toward_me"], (0, -1)),
    **dict.fromkeys(["left", "leftward", "leftwards"], (1, 1)),
    **dict.fromkeys(["right", "rightward", "rightwards"], (1, -1)),
    **dict.fromkeys(["up", "upward", "upwards", "raise", "lift", "higher", "elevate", "rise"], (2, 1)),
    **dict.fromkeys(["down", "downward", "downwards", "lower", "drop", "descend", "sink"], (2, -1)),
}
# Rotation axes by verb; the wrist needs a rotation verb and a gripper noun.
_ROLL_WORDS = {"roll", "rolling", "bank"}
_PITCH_WORDS = {"tilt", "pitch", "tip", "nod"}
_YAW_WORDS = {"yaw", "swivel", "pan", "turn", "rotate", "spin", "twist"}
_WRIST_NOUNS = {"gripper", "wrist", "hand", "claw", "fingers", "grabber"}
# Rotation direction words per axis (3 roll, 4 pitch, 5 yaw, 6 wrist): word -> sign.
_TURNS = {
    3: {"cw": 1, "ccw": -1, "left": 1, "right": -1},
    4: {"cw": 1, "ccw": -1, "up": -1, "upward": -1, "upwards": -1, "down": 1, "downward": 1, "downwards": 1},
    5: {"cw": 1, "ccw": -1, "left": -1, "right": 1},
    6: {"cw": 1, "ccw": -1, "left": -1, "right": 1},
}
_OPEN_WORDS = {"open", "release", "let_go", "unclamp", "ungrip", "loosen"}
_CLOSE_WORDS = {"close", "shut", "grasp", "grip", "grab", "clamp", "squeeze", "pinch", "clench"}
_NEGATIONS = {"not", "don", "dont", "never", "stop", "cancel"}  # "don't" reads as "don t"
# Words that may stand in a clause of their own without meaning anything new ("okay, ...", "..., a bit").
_FILLERS = {w for level in _MAGNITUDE_PHRASES.values() for p in level for w in p.split()} | {
    "okay", "ok", "alright", "now", "please", "so", "well", "hey", "um", "uh", "just", "about", "around",
    "roughly", "approximately", "more", "again", "by", "the", "it", "arm", "gripper", "robot", "move", "go",
    "yes", "good", "thanks", "another", "or",
}
# fmt: on


class UntranslatedPhraseWarning(UserWarning):
    """A phrase of a supervision that the translator could not relate to the arm (it gave zeros for it)."""


@dataclass(frozen=True)
class Translation:
    """The reading of one supervision.

    command: the 7 numbers of Fig. 5.4 (m, m, m, deg, deg, deg, deg).
    gripper: 1.0 open, 0.0 closed, None when the supervision says nothing about the gripper.
    unknown: the phrases that gave nothing (each also warned about).
    """

    command: tuple[float, ...]
    gripper: float | None = None
    unknown: list[str] = field(default_factory=list)

    @property
    def vocab_delta(self) -> tuple[float | None, ...]:
        """The delta in the vocabulary's layout (``ela.sim.cliprt.actions``): 6 arm numbers, then the gripper.

        The wrist rotation (command[6]) has no place there; ``Vocabulary.nearest`` of this finds the action.
        """
        return (*self.command[:6], self.gripper)

    @property
    def is_zero(self) -> bool:
        """True when the command moves nothing (a gripper change may still be there)."""
        return all(v == 0.0 for v in self.command)


def normalize(text: str) -> str:
    """Lower-case ``text`` and rewrite spelling variants into the tokens the rules read."""
    s = text.lower().replace("°", " degrees ").replace("’", "'")
    s = re.sub(r"\b(counter|anti)[\s-]*clock[\s-]*wise\b|\bccw\b", " ccw ", s)
    s = re.sub(r"\bclock[\s-]*wise\b|\bcw\b", " cw ", s)
    s = re.sub(r"\b(toward|towards|to)\s+(me|you|us|the camera|the viewer)\b", " toward_me ", s)
    s = re.sub(r"\blet\s+go\b", " let_go ", s)
    s = re.sub(r"(\d)([a-z])", r"\1 \2", s)  # "5cm" -> "5 cm"
    s = re.sub(r"([a-z])-([a-z])", r"\1 \2", s)  # "forty-five" -> "forty five"
    s = re.sub(r"[^a-z0-9_.,;\- ]", " ", s)
    s = re.sub(r"(?<!\d)\.|\.(?!\d)", " ", s)  # full stops, not decimal points
    return " ".join(_numbers_to_digits(s.split()))


def _numbers_to_digits(tokens: list[str]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(tokens):
        tok = tokens[i]
        nxt = tokens[i + 1] if i + 1 < len(tokens) else ""
        if tok in _TENS:
            value = _TENS[tok]
            if 0 < _NUMBER_WORDS.get(nxt, 0) < 10:
                value, i = value + _NUMBER_WORDS[nxt], i + 1
            out.append(str(value))
        elif tok in _NUMBER_WORDS:
            out.append(str(_NUMBER_WORDS[tok]))
        elif tok in ("a", "an", "one") and _unit_of(nxt) is not None:
            out.append("1")
        elif tok == "half" and nxt in ("a", "an") and i + 2 < len(tokens) and _unit_of(tokens[i + 2]):
            out.append("0.5")
            i += 1
        elif tok == "quarter" and nxt == "turn":
            out += ["90", "degrees"]
            i += 1
        else:
            out.append(tok)
        i += 1
    return out


def _unit_of(token: str) -> tuple[str, float] | None:
    """("length", metres per unit) or ("angle", degrees per unit) for a unit word, else None."""
    stem = token[:-1] if token.endswith("s") and len(token) > 2 else token
    if token in _LENGTH_UNITS or stem in _LENGTH_UNITS:
        return "length", _LENGTH_UNITS.get(token, _LENGTH_UNITS.get(stem, 0.0))
    if token in _ANGLE_UNITS or stem in _ANGLE_UNITS:
        return "angle", _ANGLE_UNITS.get(token, _ANGLE_UNITS.get(stem, 0.0))
    return None


def split_clauses(normalized: str) -> list[list[str]]:
    """Split a normalized supervision into clauses at commas, semicolons, "and" and "then"."""
    clauses = []
    for part in re.split(r"[,;]|\band\b|\bthen\b", normalized):
        tokens = part.split()
        if tokens:
            clauses.append(tokens)
    return clauses


@dataclass
class _Clause:
    """What one clause asks for: per-axis deltas, the gripper, or nothing (``problem`` says why)."""

    deltas: dict[int, float] = field(default_factory=dict)
    gripper: float | None = None
    problem: str | None = None
    relevant: bool = False  # it named an axis, a direction or the gripper


class RuleTranslator:
    """Offline, deterministic translation of supervision by keyword rules (the module docstring has them)."""

    def translate(self, text: str) -> list[float]:
        """The 7 numbers of Fig. 5.4 for ``text`` (m, m, m, deg, deg, deg, deg); zeros if irrelevant."""
        return list(self.translate_full(text).command)

    def translate_full(self, text: str) -> Translation:
        """The command, the gripper intent and the phrases that could not be related to the arm."""
        command = [0.0] * COMMAND_LEN
        gripper: float | None = None
        unknown: list[str] = []
        for tokens in _merge_orphans(split_clauses(normalize(text))):
            clause = read_clause(tokens)
            phrase = " ".join(tokens)
            if clause.problem is not None:
                unknown.append(phrase)
                warnings.warn(
                    f"supervision {text!r}: phrase {phrase!r} gives no arm command ({clause.problem}); "
                    "using zeros for it",
                    UntranslatedPhraseWarning,
                    stacklevel=2,
                )
                continue
            for axis, value in clause.deltas.items():
                command[axis] += value
            if clause.gripper is not None:
                gripper = clause.gripper
        for axis in range(3, COMMAND_LEN):
            command[axis] = max(-MAX_ANGLE_DEG, min(MAX_ANGLE_DEG, command[axis]))
        return Translation(tuple(round(v, 6) + 0.0 for v in command), gripper, unknown)


def _merge_orphans(clauses: list[list[str]]) -> list[list[str]]:
    """Join a clause of fillers and amounts only ("okay, ..."; "... up, a bit") onto its neighbour.

    It goes onto the clause before it, or onto the next relevant one when it leads. Any other clause
    that names nothing stays a phrase of its own (and is reported as unknown).
    """
    merged: list[list[str]] = []
    pending: list[str] = []
    for tokens in clauses:
        if read_clause(tokens).relevant or not _only_fillers(tokens):
            merged.append(pending + tokens)
            pending = []
        elif merged:
            merged[-1] = merged[-1] + tokens
        else:
            pending += tokens
    if pending:
        merged.append(pending)
    return merged


def _only_fillers(tokens: list[str]) -> bool:
    return all(t in _FILLERS or _unit_of(t) or _has_number([t]) for t in tokens)


def read_clause(tokens: list[str]) -> _Clause:
    """Read one clause (normalized tokens) into per-axis deltas or a gripper change."""
    words = set(tokens)
    if words & _NEGATIONS:
        return _Clause(problem="a negated instruction", relevant=True)
    opens, closes = words & _OPEN_WORDS, words & _CLOSE_WORDS
    if opens:
        closes -= {"grip"}  # "release your grip": grip is the noun there
    if opens or closes:
        if opens and closes:
            return _Clause(problem=f"both open ({min(opens)}) and close ({min(closes)})", relevant=True)
        return _Clause(gripper=1.0 if opens else 0.0, relevant=True)
    axis = _rotation_axis(words)
    if axis is not None:
        return _read_rotation(tokens, axis)
    return _read_translation(tokens)


def _rotation_axis(words: set[str]) -> int | None:
    if words & _ROLL_WORDS:
        return 3
    if words & _PITCH_WORDS:
        return 4
    if words & _YAW_WORDS:
        return 6 if words & _WRIST_NOUNS else 5
    if words & _WRIST_NOUNS and words & {"cw", "ccw"}:
        return 6  # "wrist 30 degrees clockwise"
    return None


def _read_rotation(tokens: list[str], axis: int) -> _Clause:
    signs = {_TURNS[axis][t] for t in tokens if t in _TURNS[axis]}
    if len(signs) != 1:
        why = "no direction" if not signs else "directions that contradict each other"
        return _Clause(problem=f"a rotation with {why}", relevant=True)
    amount, problem = _magnitude(tokens, "angle")
    if problem:
        return _Clause(problem=problem, relevant=True)
    return _Clause(deltas={axis: signs.pop() * amount}, relevant=True)


def _read_translation(tokens: list[str]) -> _Clause:
    moves: dict[int, set[int]] = {}
    for t in tokens:
        if t in _MOVES:
            ax, sign = _MOVES[t]
            moves.setdefault(ax, set()).add(sign)
    if any(t in ("further", "farther") for t in tokens) and len(moves) > 1:
        moves[0].discard(1)  # "further left": further is an intensifier there, not a direction
        moves = {ax: s for ax, s in moves.items() if s}
    if not moves:
        unit_named = any(_unit_of(t) for t in tokens) or _has_number(tokens)
        return _Clause(problem="a distance with no direction" if unit_named else "no direction or axis")
    if any(len(s) > 1 for s in moves.values()):
        return _Clause(problem="directions that contradict each other", relevant=True)
    amount, problem = _magnitude(tokens, "length")
    if problem:
        return _Clause(problem=problem, relevant=True)
    return _Clause(deltas={ax: s.pop() * amount for ax, s in moves.items()}, relevant=True)


def _has_number(tokens: list[str]) -> bool:
    return any(re.fullmatch(r"-?\d+(\.\d+)?", t) for t in tokens)


def _magnitude(tokens: list[str], kind: str) -> tuple[float, str | None]:
    """The clause's amount in metres (kind "length") or degrees (kind "angle"), or a problem."""
    for i, tok in enumerate(tokens):
        if not re.fullmatch(r"-?\d+(\.\d+)?", tok):
            continue
        unit = _unit_of(tokens[i + 1]) if i + 1 < len(tokens) else None
        if unit is None:
            if kind == "angle":
                return float(tok), None  # a bare number in a rotation reads as degrees
            return 0.0, f"the number {tok} has no unit (cm, mm, m)"
        if unit[0] != kind:
            return 0.0, f"{tok} {tokens[i + 1]} is not a {'distance' if kind == 'length' else 'angle'}"
        return float(tok) * unit[1], None  # signed: "left by -5 cm" is 5 cm to the right
    padded = f" {' '.join(tokens)} "
    for level in ("tiny", "lot", "bit"):
        if any(f" {p} " in padded for p in _MAGNITUDE_PHRASES[level]):
            return MAGNITUDES[level][0 if kind == "length" else 1], None
    return MAGNITUDES["plain"][0 if kind == "length" else 1], None
