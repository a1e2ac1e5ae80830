"""CLIP-RT training samples: one step of a demonstration each, images inline or in npz shards.

A sample::

    {"image": uint8 [H, W, 3] or "shard.npz#17" (row 17 of the shard's "images" array),
     "instruction": "pick up the red mug",
     "supervision": "move the arm left by 5cm",   # the language action u, possibly a paraphrase
     "action_id": 12,                             # the low-level action a: same id = positive pair
     "episode": 3,                                # optional: held-out splits keep episodes whole
     "task": "pick_up"}                           # optional: the majority-action baseline counts per task

``majority_actions`` / ``majority_correct`` are the majority-action reference baseline: each task's
most frequent training action, scored 1/0 on every held-out step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


class ImageLoader:
    """Resolves a sample's ``image``: an array as is, or ``"FILE.npz#ROW"``, caching each shard."""

    def __init__(self) -> None:
        self._shards: dict[str, np.ndarray] = {}

    def __call__(self, ref: Any) -> np.ndarray:
        if not isinstance(ref, str):
            image = np.asarray(ref)
        else:
            file, sep, row = ref.rpartition("#")
            if not sep or not row.isdigit():
                raise ValueError(f"image {ref!r}: expected an array or 'FILE.npz#ROW'")
            if file not in self._shards:
                if not Path(file).is_file():
                    raise FileNotFoundError(f"image {ref!r}: shard {file!r} does not exist")
                with np.load(file) as shard:
                    if "images" not in shard:
                        raise ValueError(f"image shard {file!r}: no 'images' array (has {list(shard)})")
                    self._shards[file] = shard["images"]
            image = self._shards[file][int(row)]
        if image.ndim != 3 or image.shape[-1] != 3 or image.dtype != np.uint8:
            raise ValueError(
                f"image {str(ref)[:60]!r}: expected uint8 [H, W, 3], got {image.shape} {image.dtype}"
            )
        return image


def check_samples(samples: list[dict], where: str) -> list[dict]:
    """Validate sample dicts; relative shard paths become absolute (workers run elsewhere)."""
    out = []
    for i, sample in enumerate(samples):
        missing = {"image", "instruction", "supervision", "action_id"} - set(sample)
        if missing:
            raise ValueError(f"{where}[{i}]: missing keys {sorted(missing)}")
        if isinstance(sample["action_id"], bool) or not isinstance(sample["action_id"], (int, np.integer)):
            raise ValueError(f"{where}[{i}]: action_id={sample['action_id']!r}, expected an int")
        if isinstance(sample["image"], str) and "#" in sample["image"]:
            file, _, row = sample["image"].rpartition("#")
            sample = {**sample, "image": f"{Path(file).resolve()}#{row}"}
        out.append(sample)
    return out


def split_heldout(samples: list[dict], fraction: float, seed: int) -> tuple[list[dict], list[dict]]:
    """(train, held-out): whole episodes (key ``episode``, else each sample alone) drawn with ``seed``."""
    if not 0 <= fraction < 1:
        raise ValueError(f"LearnerConfig.heldout_fraction={fraction!r}: expected 0 <= fraction < 1")
    groups: dict[Any, list[int]] = {}
    for i, sample in enumerate(samples):
        groups.setdefault(sample.get("episode", ("step", i)), []).append(i)
    keys = list(groups)
    order = np.random.default_rng(seed).permutation(len(keys))
    n_held = int(round(fraction * len(keys)))
    held = {i for k in order[:n_held] for i in groups[keys[k]]}
    return [s for i, s in enumerate(samples) if i not in held], [
        s for i, s in enumerate(samples) if i in held
    ]


def collate(samples: list[dict], load: ImageLoader) -> dict[str, Any]:
    """Samples -> the batch dict :meth:`CLIPRT.loss` takes."""
    return {
        "images": np.stack([load(s["image"]) for s in samples]),
        "instructions": [s["instruction"] for s in samples],
        "supervisions": [s["supervision"] for s in samples],
        "action_ids": [int(s["action_id"]) for s in samples],
    }


def as_samples(samples: Any) -> list[dict]:
    """A list of sample dicts from a list (or any iterable) of them or a Ray Dataset of such rows.

    A Ray Dataset is materialized here, on the driver: keep its images as ``"FILE.npz#ROW"`` paths
    so that the rows stay small.
    """
    rows = samples.take_all() if hasattr(samples, "take_all") else samples
    return [dict(row) for row in rows]


def majority_actions(samples: list[dict]) -> dict[str, int]:
    """Each task's most frequent ``action_id`` among ``samples`` (key ``task``; a tie goes to the
    smallest id): the majority-action reference baseline, counted on training steps."""
    counts: dict[str, dict[int, int]] = {}
    for i, sample in enumerate(samples):
        if "task" not in sample:
            raise ValueError(f"samples[{i}]: no 'task' key; the majority action is counted per task")
        per_task = counts.setdefault(sample["task"], {})
        per_task[int(sample["action_id"])] = per_task.get(int(sample["action_id"]), 0) + 1
    return {task: min(ids, key=lambda a: (-ids[a], a)) for task, ids in counts.items()}


def majority_correct(train: list[dict], heldout: list[dict]) -> np.ndarray:
    """``[n]`` 1/0 per held-out sample, in order: whether its task's majority training action
    (``majority_actions(train)``) is its ``action_id``; 0 for a task with no training steps."""
    majority = majority_actions(train)
    for i, sample in enumerate(heldout):
        if "task" not in sample:
            raise ValueError(f"heldout[{i}]: no 'task' key; the majority action is counted per task")
    return np.array([int(majority.get(s["task"]) == int(s["action_id"])) for s in heldout], dtype=np.int64)
