"""IM-Dial records (§4.4.1): an image, an intention-oriented instruction, candidate boxes, the target
box and question/answer rounds, in JSON files per split.

A split file is ``{"split": NAME, "records": [record, ...]}`` with each record::

    {"id": str, "image": path relative to the file, "instruction": str,
     "candidates": [[x1, y1, x2, y2], ...],         # boxes of objects that satisfy the instruction
     "target": [x1, y1, x2, y2],                    # the box the user means
     "region_labels": [[box, ...], ...],            # R_0..R_N: what VG should predict after D<=n
     "rounds": [{"question": str, "answer": str, "region": box}, ...]}  # r_n^q of eq. 4.3

Boxes are pixels, ``x2 > x1`` and ``y2 > y1``. Test splits carry no rounds (the system must ask).
A malformed record raises :class:`IMDialFormatError` naming the file, the record and the field.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

SPLITS = ("train", "val", "test-seen", "test-unseen", "test-cluttered")
Box = tuple[float, float, float, float]


class IMDialFormatError(ValueError):
    """An IM-Dial file or record that does not follow the layout above."""


@dataclass
class QARound:
    question: str
    answer: str
    region: Box | None = None  # the region the questioner asked about (r_n^q)


@dataclass
class IMDialRecord:
    id: str
    image: str
    instruction: str
    candidates: list[Box]
    target: Box
    rounds: list[QARound] = field(default_factory=list)
    region_labels: list[list[Box]] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "id": self.id,
            "image": self.image,
            "instruction": self.instruction,
            "candidates": [list(b) for b in self.candidates],
            "target": list(self.target),
            "region_labels": [[list(b) for b in labels] for labels in self.region_labels],
            "rounds": [
                {
                    "question": r.question,
                    "answer": r.answer,
                    "region": None if r.region is None else list(r.region),
                }
                for r in self.rounds
            ],
        }


def _box(where: str, value: object) -> Box:
    ok = isinstance(value, list | tuple) and len(value) == 4
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if not ok:
        raise IMDialFormatError(f"{where}: a box must be [x1, y1, x2, y2] numbers, got {value!r}")
    x1, y1, x2, y2 = (float(v) for v in value)
    if not (x2 > x1 and y2 > y1):
        raise IMDialFormatError(f"{where}: a box needs x2 > x1 and y2 > y1, got {value!r}")
    return (x1, y1, x2, y2)


def parse_record(raw: object, where: str) -> IMDialRecord:
    """One record from its JSON object; ``where`` names it in errors (file and index)."""
    if not isinstance(raw, dict):
        raise IMDialFormatError(f"{where}: a record must be an object, got {type(raw).__name__}")
    for key in ("id", "image", "instruction", "candidates", "target"):
        if key not in raw:
            raise IMDialFormatError(f"{where}: missing key '{key}'")
    where = f"{where} (id {raw['id']!r})"
    if not isinstance(raw["instruction"], str) or not raw["instruction"].strip():
        raise IMDialFormatError(f"{where}: 'instruction' must be a non-empty string")
    if not isinstance(raw["candidates"], list) or not raw["candidates"]:
        raise IMDialFormatError(f"{where}: 'candidates' must be a non-empty list of boxes")
    candidates = [_box(f"{where}: candidates[{i}]", b) for i, b in enumerate(raw["candidates"])]
    rounds = []
    for n, r in enumerate(raw.get("rounds", [])):
        if not isinstance(r, dict) or "question" not in r or "answer" not in r:
            raise IMDialFormatError(f"{where}: rounds[{n}] needs 'question' and 'answer'")
        region = None if r.get("region") is None else _box(f"{where}: rounds[{n}].region", r["region"])
        rounds.append(QARound(str(r["question"]), str(r["answer"]), region))
    labels = [
        [_box(f"{where}: region_labels[{n}][{i}]", b) for i, b in enumerate(boxes)]
        for n, boxes in enumerate(raw.get("region_labels", []))
    ]
    if labels and len(labels) != len(rounds) + 1:
        raise IMDialFormatError(
            f"{where}: region_labels needs one entry per dialog prefix D_0..D_N "
            f"({len(rounds) + 1}), got {len(labels)}"
        )
    return IMDialRecord(
        id=str(raw["id"]),
        image=str(raw["image"]),
        instruction=raw["instruction"],
        candidates=candidates,
        target=_box(f"{where}: target", raw["target"]),
        rounds=rounds,
        region_labels=labels,
    )


def read_split(path: str | os.PathLike) -> tuple[str, list[IMDialRecord]]:
    """Read one split file → (split name, records)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise IMDialFormatError(f"{path}: no such file") from None
    except json.JSONDecodeError as err:
        raise IMDialFormatError(f"{path}: not valid JSON: {err}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("records"), list):
        raise IMDialFormatError(f"{path}: expected an object with a 'records' list")
    split = doc.get("split")
    if split not in SPLITS:
        raise IMDialFormatError(f"{path}: 'split' must be one of {', '.join(SPLITS)}, got {split!r}")
    records = [parse_record(r, f"{path}: record {i}") for i, r in enumerate(doc["records"])]
    ids = [r.id for r in records]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise IMDialFormatError(f"{path}: record id {dup!r} appears more than once")
    return split, records


def write_split(path: str | os.PathLike, split: str, records: Iterable[IMDialRecord]) -> Path:
    """Write a split file atomically (temporary name, fsync, rename)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "w") as f:
        json.dump({"split": split, "records": [r.to_json() for r in records]}, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path
