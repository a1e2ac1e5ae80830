"""VisDial v1.0 JSON: read and write dialogs and dense relevance annotations.

The official layout::

    {"version": "1.0", "split": "val2018",
     "data": {"questions": [str], "answers": [str],
              "dialogs": [{"image_id": int, "caption": str,
                           "dialog": [{"question": qi, "answer": ai,
                                       "answer_options": [100 answer indices], "gt_index": int}]}]}}

Dense annotations are a list of ``{"image_id", "round_id" (1-based), "gt_relevance" [100]}`` (the
train sample names the list ``relevance``; both are read). The test split leaves ``answer`` and
``gt_index`` out of a dialog's last round. A malformed file (not UTF-8, not JSON, a field of the
wrong type or out of range) raises :class:`VisDialFormatError` naming the file, the dialog and the field.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ela.platform.json_input import read_json
from ela.platform.store import as_path, atomic_file

NUM_OPTIONS = 100


class VisDialFormatError(ValueError):
    """A VisDial file that does not follow the v1.0 schema."""


@dataclass
class Round:
    """One question/answer round; ``answer``/``gt_index`` are None where a test split hides them."""

    question: str
    answer: str | None = None
    options: list[str] | None = None  # the 100 candidate answers, or None for generated dialogs
    gt_index: int | None = None  # index of the true answer within ``options``


@dataclass
class Dialog:
    image_id: int
    caption: str
    rounds: list[Round] = field(default_factory=list)


@dataclass
class DenseAnnotation:
    image_id: int
    round_id: int  # 1-based, as in the official files
    relevance: list[float]  # one value in 0..1 per answer option


def _fail(path: Path, where: str, message: str) -> VisDialFormatError:
    return VisDialFormatError(f"{path}: {where}: {message}")


def _load(path: Path) -> object:
    """The JSON document of ``path``; VisDialFormatError naming the file if it is missing, not UTF-8
    or not JSON."""
    return read_json(path, VisDialFormatError)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _image_id(path: Path, where: str, value: object) -> int:
    if not _is_int(value) or value < 0:
        raise _fail(path, where, f"image_id must be an integer >= 0, got {value!r}")
    return value


def _index(path: Path, where: str, value: object, table: Sequence[str], name: str) -> str:
    if not _is_int(value):
        raise _fail(path, where, f"{name} must be an integer index, got {value!r}")
    if not 0 <= value < len(table):
        raise _fail(path, where, f"{name} index {value} is out of range 0..{len(table) - 1}")
    return table[value]


def _read_round(path: Path, where: str, raw: object, questions: list[str], answers: list[str]) -> Round:
    if not isinstance(raw, dict):
        raise _fail(path, where, f"a round must be an object, got {type(raw).__name__}")
    if "question" not in raw:
        raise _fail(path, where, "missing key 'question'")
    question = _index(path, where, raw["question"], questions, "question")
    answer = None
    if "answer" in raw:
        answer = _index(path, where, raw["answer"], answers, "answer")
    options = None
    if "answer_options" in raw:
        raw_options = raw["answer_options"]
        if not isinstance(raw_options, list) or len(raw_options) != NUM_OPTIONS:
            count = len(raw_options) if isinstance(raw_options, list) else type(raw_options).__name__
            raise _fail(path, where, f"answer_options must list {NUM_OPTIONS} answers, got {count}")
        options = [_index(path, where, o, answers, "answer_options entry") for o in raw_options]
    gt_index = raw.get("gt_index")
    if gt_index is not None:
        if options is None:
            raise _fail(path, where, "gt_index given without answer_options")
        if not _is_int(gt_index) or not 0 <= gt_index < NUM_OPTIONS:
            raise _fail(path, where, f"gt_index must be in 0..{NUM_OPTIONS - 1}, got {gt_index!r}")
    return Round(question=question, answer=answer, options=options, gt_index=gt_index)


def read_dialogs(path: str | os.PathLike) -> list[Dialog]:
    """Read a VisDial v1.0 dialog file (train, val or test) into :class:`Dialog` objects."""
    path = as_path(path)
    doc = _load(path)
    data = doc.get("data") if isinstance(doc, dict) else None
    if not isinstance(data, dict):
        raise _fail(path, "top level", "missing object 'data'")
    for key in ("questions", "answers", "dialogs"):
        if not isinstance(data.get(key), list):
            raise _fail(path, "data", f"missing list 'data.{key}'")
    questions, answers = data["questions"], data["answers"]
    for key, table in (("questions", questions), ("answers", answers)):
        bad = next((i for i, text in enumerate(table) if not isinstance(text, str)), None)
        if bad is not None:
            raise _fail(path, f"data.{key}[{bad}]", f"must be a string, got {table[bad]!r}")
    dialogs = []
    for d, raw in enumerate(data["dialogs"]):
        if not isinstance(raw, dict):
            raise _fail(path, f"dialog {d}", "a dialog must be an object")
        where = f"dialog {d} (image_id {raw['image_id']!r})" if "image_id" in raw else f"dialog {d}"
        for key in ("image_id", "caption", "dialog"):
            if key not in raw:
                raise _fail(path, where, f"missing key '{key}'")
        image_id = _image_id(path, where, raw["image_id"])
        if not isinstance(raw["caption"], str):
            raise _fail(path, where, f"'caption' must be a string, got {raw['caption']!r}")
        if not isinstance(raw["dialog"], list):
            raise _fail(path, where, "'dialog' must be a list of rounds")
        rounds = [
            _read_round(path, f"{where}, round {r + 1}", rr, questions, answers)
            for r, rr in enumerate(raw["dialog"])
        ]
        dialogs.append(Dialog(image_id=image_id, caption=raw["caption"], rounds=rounds))
    return dialogs


def write_dialogs(path: str | os.PathLike, dialogs: Iterable[Dialog], split: str = "train") -> Path | str:
    """Write dialogs in the v1.0 layout (questions and answers deduplicated into the index lists).

    The file is written to a temporary name and renamed, so a crash never leaves half a file.
    """
    path = as_path(path)
    questions: dict[str, int] = {}
    answers: dict[str, int] = {}

    def qi(text: str) -> int:
        return questions.setdefault(text, len(questions))

    def ai(text: str) -> int:
        return answers.setdefault(text, len(answers))

    out = []
    for dialog in dialogs:
        rounds = []
        for rnd in dialog.rounds:
            entry: dict = {"question": qi(rnd.question)}
            if rnd.answer is not None:
                entry["answer"] = ai(rnd.answer)
            if rnd.options is not None:
                if len(rnd.options) != NUM_OPTIONS:
                    raise ValueError(
                        f"image_id {dialog.image_id}: a round needs {NUM_OPTIONS} options, "
                        f"got {len(rnd.options)}"
                    )
                entry["answer_options"] = [ai(o) for o in rnd.options]
            if rnd.gt_index is not None:
                entry["gt_index"] = rnd.gt_index
            rounds.append(entry)
        out.append({"image_id": dialog.image_id, "caption": dialog.caption, "dialog": rounds})
    doc = {
        "version": "1.0",
        "split": split,
        "data": {"questions": list(questions), "answers": list(answers), "dialogs": out},
    }
    return _atomic_write_json(path, doc)


def read_dense(path: str | os.PathLike) -> dict[int, DenseAnnotation]:
    """Read dense relevance annotations keyed by image id (VisDial's files annotate one round per
    image; of a file with several per image, the last one is kept: see ``read_dense_rounds``)."""
    return {a.image_id: a for a in _read_dense_list(path)}


def read_dense_rounds(path: str | os.PathLike) -> dict[tuple[int, int], DenseAnnotation]:
    """Read dense relevance annotations keyed by ``(image_id, round_id)`` (1-based), for files that
    annotate several rounds of a dialog (SimDial annotates every round); a repeated key is an error."""
    dense: dict[tuple[int, int], DenseAnnotation] = {}
    for i, a in enumerate(_read_dense_list(path)):
        if (a.image_id, a.round_id) in dense:
            raise _fail(as_path(path), f"annotation {i} (image_id {a.image_id})", f"round_id {a.round_id} "
                        "is annotated twice")  # fmt: skip
        dense[a.image_id, a.round_id] = a
    return dense


def _read_dense_list(path: str | os.PathLike) -> list[DenseAnnotation]:
    path = as_path(path)
    doc = _load(path)
    if not isinstance(doc, list):
        raise _fail(path, "top level", "dense annotations must be a list of objects")
    dense = []
    for i, raw in enumerate(doc):
        where = f"annotation {i}"
        if not isinstance(raw, dict):
            raise _fail(path, where, "an annotation must be an object")
        for key in ("image_id", "round_id"):
            if key not in raw:
                raise _fail(path, where, f"missing key '{key}'")
        relevance = raw.get("gt_relevance", raw.get("relevance"))
        where = f"annotation {i} (image_id {raw['image_id']!r})"
        image_id = _image_id(path, where, raw["image_id"])
        if not isinstance(relevance, list) or len(relevance) != NUM_OPTIONS:
            raise _fail(path, where, f"gt_relevance must list {NUM_OPTIONS} values")
        if not all(isinstance(v, int | float) and not isinstance(v, bool) and 0 <= v <= 1 for v in relevance):
            raise _fail(path, where, "gt_relevance values must be numbers in 0..1")
        round_id = raw["round_id"]
        if not _is_int(round_id) or round_id < 1:
            raise _fail(path, where, f"round_id must be a 1-based integer, got {round_id!r}")
        dense.append(DenseAnnotation(image_id, round_id, [float(v) for v in relevance]))
    return dense


def write_dense(path: str | os.PathLike, annotations: Iterable[DenseAnnotation]) -> Path | str:
    doc = [{"image_id": a.image_id, "round_id": a.round_id, "gt_relevance": a.relevance} for a in annotations]
    return _atomic_write_json(as_path(path), doc)


def _atomic_write_json(path: Path | str, doc: object) -> Path | str:
    with atomic_file(path) as f:  # a local file or shared storage (ELA_HOME=s3://...)
        f.write(json.dumps(doc).encode())
    return path
