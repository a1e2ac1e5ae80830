"""IM-Dial records (§4.4.1): an image, an intention-oriented instruction, candidate boxes, the target
box and question/answer rounds, in JSON files per split.

A split file is ``{"split": NAME, "records": [record, ...]}`` with each record::

    {"id": str, "image": path relative to the file, "instruction": str,
     "candidates": [[x1, y1, x2, y2], ...],         # boxes of objects that satisfy the instruction
     "target": [x1, y1, x2, y2],                    # the box the user means
     "region_labels": [[box, ...], ...],            # R_0..R_N: what VG should predict after D<=n
     "rounds": [{"question": str, "answer": str, "region": box}, ...]}  # r_n^q of eq. 4.3

Boxes are finite pixels, ``x2 > x1`` and ``y2 > y1``; the target is one of the candidates; the image
path stays inside the file's directory. Test splits carry no rounds (the system must ask). A malformed
file or record (not UTF-8, a field of the wrong type, one of the rules above broken) raises
:class:`IMDialFormatError` naming the file, the record and the field.
"""

from __future__ import annotations

import json
import math
import os
import posixpath
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ela.platform.json_input import read_json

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
    if not all(math.isfinite(v) for v in (x1, y1, x2, y2)):
        raise IMDialFormatError(f"{where}: a box needs finite numbers, got {value!r}")
    if not (x2 > x1 and y2 > y1):
        raise IMDialFormatError(f"{where}: a box needs x2 > x1 and y2 > y1, got {value!r}")
    return (x1, y1, x2, y2)


def _image(where: str, value: object) -> str:
    """The image path if it is relative and stays inside the split file's directory."""
    if not isinstance(value, str) or not value:
        raise IMDialFormatError(f"{where}: 'image' must be a non-empty path string, got {value!r}")
    norm = posixpath.normpath(value.replace("\\", "/"))
    if posixpath.isabs(norm) or norm == ".." or norm.startswith("../") or Path(value).drive:
        raise IMDialFormatError(
            f"{where}: 'image' {value!r} is outside the data directory (expected a path relative to the "
            "split file, without '..' above it)"
        )
    return value


def _list(where: str, raw: dict, key: str) -> list:
    value = raw.get(key, [])
    if not isinstance(value, list):
        raise IMDialFormatError(f"{where}: '{key}' must be a list, got {type(value).__name__}")
    return value


def parse_record(raw: object, where: str) -> IMDialRecord:
    """One record from its JSON object; ``where`` names it in errors (file and index)."""
    if not isinstance(raw, dict):
        raise IMDialFormatError(f"{where}: a record must be an object, got {type(raw).__name__}")
    for key in ("id", "image", "instruction", "candidates", "target"):
        if key not in raw:
            raise IMDialFormatError(f"{where}: missing key '{key}'")
    where = f"{where} (id {raw['id']!r})"
    if not isinstance(raw["id"], str) or not raw["id"]:
        raise IMDialFormatError(f"{where}: 'id' must be a non-empty string")
    image = _image(where, raw["image"])
    if not isinstance(raw["instruction"], str) or not raw["instruction"].strip():
        raise IMDialFormatError(f"{where}: 'instruction' must be a non-empty string")
    if not isinstance(raw["candidates"], list) or not raw["candidates"]:
        raise IMDialFormatError(f"{where}: 'candidates' must be a non-empty list of boxes")
    candidates = [_box(f"{where}: candidates[{i}]", b) for i, b in enumerate(raw["candidates"])]
    target = _box(f"{where}: target", raw["target"])
    if target not in candidates:
        raise IMDialFormatError(f"{where}: target {list(target)} is not one of the candidates")
    rounds = []
    for n, r in enumerate(_list(where, raw, "rounds")):
        if not isinstance(r, dict) or "question" not in r or "answer" not in r:
            raise IMDialFormatError(f"{where}: rounds[{n}] needs 'question' and 'answer'")
        if not isinstance(r["question"], str) or not isinstance(r["answer"], str):
            raise IMDialFormatError(f"{where}: rounds[{n}]: 'question' and 'answer' must be strings")
        region = None if r.get("region") is None else _box(f"{where}: rounds[{n}].region", r["region"])
        rounds.append(QARound(r["question"], r["answer"], region))
    labels = []
    for n, boxes in enumerate(_list(where, raw, "region_labels")):
        if not isinstance(boxes, list):
            raise IMDialFormatError(f"{where}: region_labels[{n}] must be a list of boxes")
        labels.append([_box(f"{where}: region_labels[{n}][{i}]", b) for i, b in enumerate(boxes)])
    if labels and len(labels) != len(rounds) + 1:
        raise IMDialFormatError(
            f"{where}: region_labels needs one entry per dialog prefix D_0..D_N "
            f"({len(rounds) + 1}), got {len(labels)}"
        )
    return IMDialRecord(
        id=raw["id"],
        image=image,
        instruction=raw["instruction"],
        candidates=candidates,
        target=target,
        rounds=rounds,
        region_labels=labels,
    )


def read_split(path: str | os.PathLike) -> tuple[str, list[IMDialRecord]]:
    """Read one split file → (split name, records)."""
    path = Path(path)
    doc = read_json(path, IMDialFormatError)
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
