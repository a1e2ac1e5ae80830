"""The attribute probes of a CLIP pretraining report (issue 16): colour on crops, the gripper on scenes.

``colour_probe`` is zero-shot: each held-out crop chooses among "a photo of a {colour} {noun}" over
every colour of the sim (sim/world/objects.py COLORS) with its own true noun. ``linear_probes`` are
linear probes (models/clip/probes.py) fitted on the TRAIN split's features and scored on the EVAL
split's: on scenes, where the nearest object lies from the gripper (``meta["gripper"]["dir"]``) and
whether the gripper is open; on crops, their category and colour, what the image tower carries beside
the zero-shot figures, which also need the text tower to name it (docs/clip.md: 0.655 linear against
0.491 zero-shot on the default). A probe whose
labels the pairs lack (pairs rendered before those keys existed) is skipped: its keys are absent from
the result, so the metrics stay numbers MLflow can log.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from ela.models.clip.model import encode_texts
from ela.models.clip.probes import linear_probe, zero_shot_attribute
from ela.sim.world.captions import article, describe
from ela.sim.world.objects import COLORS
from ela.workers.features import clip_image_features

TEXT_BATCH = 256  # prompts per text-tower pass


def colour_prompt(colour: str, category: str) -> str:
    """The zero-shot prompt of one colour of one category: ``"a photo of a red toy car"``."""
    return "a photo of " + article(describe({"category": category, "color": colour}))


@torch.no_grad()
def colour_probe(model: torch.nn.Module, tokenizer, crop_emb: np.ndarray, crop_meta: list[dict]) -> dict:
    """Zero-shot colour accuracy of crops whose ``meta["color"]`` is a COLORS name.

    ``crop_emb`` [N, D] L2-normalized, ``crop_meta`` their N pair metas. Returns ``color_acc`` (a
    fraction), ``color_chance`` (1 / the number of colours) and ``n_color``; ``{}`` when no crop names
    a known colour.
    """
    colours = list(COLORS)
    keep = [i for i, m in enumerate(crop_meta) if m.get("color") in COLORS and m.get("category")]
    if not keep:
        return {}
    categories = sorted({crop_meta[i]["category"] for i in keep})
    prompts = [colour_prompt(c, cat) for cat in categories for c in colours]
    batches = [prompts[i : i + TEXT_BATCH] for i in range(0, len(prompts), TEXT_BATCH)]
    text_emb = np.concatenate([encode_texts(model, tokenizer, batch) for batch in batches])
    prompt_emb = text_emb.reshape(len(categories), len(colours), -1)
    groups = [categories.index(crop_meta[i]["category"]) for i in keep]
    labels = [colours.index(crop_meta[i]["color"]) for i in keep]
    return {
        "color_acc": zero_shot_attribute(crop_emb[keep], prompt_emb, groups, labels),
        "color_chance": 1.0 / len(colours),
        "n_color": len(keep),
    }


def gripper_labels(meta: list[dict], key: str) -> tuple[list[int], list]:
    """(indices, labels) of the scene pairs of ``meta`` whose ``meta["gripper"][key]`` is known: a
    direction string for ``"dir"``, a bool for ``"open"``."""
    kind = str if key == "dir" else bool
    found = [
        (i, m["gripper"][key])
        for i, m in enumerate(meta)
        if m.get("kind") == "scene"
        and isinstance(m.get("gripper"), dict)
        and isinstance(m["gripper"].get(key), kind)
    ]
    return [i for i, _ in found], [label for _, label in found]


def crop_labels(meta: list[dict], key: str) -> tuple[list[int], list[str]]:
    """(indices, labels) of the crop pairs of ``meta`` whose ``meta[key]`` is a non-empty string
    (``"category"`` or ``"color"``)."""
    found = [
        (i, m[key]) for i, m in enumerate(meta) if m.get("kind") == "crop" and isinstance(m.get(key), str)
    ]
    found = [(i, label) for i, label in found if label]
    return [i for i, _ in found], [label for _, label in found]


# the linear probes of the report: name -> (indices, labels) of the pairs of a split's meta it reads
LINEAR_PROBES: dict[str, Callable[[list[dict]], tuple[list[int], list]]] = {
    "gripper_dir": lambda meta: gripper_labels(meta, "dir"),  # nearest object from the gripper (scenes)
    "gripper_open": lambda meta: gripper_labels(meta, "open"),  # the gripper open or closed (scenes)
    "crop_category": lambda meta: crop_labels(meta, "category"),  # what the tower carries (crops)
    "crop_color": lambda meta: crop_labels(meta, "color"),
}


@torch.no_grad()
def linear_probes(
    model: torch.nn.Module,
    train_images: np.ndarray,
    train_meta: list[dict],
    eval_images: np.ndarray,
    eval_meta: list[dict],
    seed: int = 0,
    batch_size: int = 128,
) -> dict:
    """The ``LINEAR_PROBES`` of frozen features: TRAIN pairs fit, EVAL pairs score.

    Returns, per probe that both splits have labels for, ``{name}_probe`` (its accuracy),
    ``{name}_majority`` (the most frequent training label scored on eval), ``{name}_chance`` and
    ``{name}_n`` (eval pairs): e.g. ``gripper_dir_probe``, ``crop_category_majority``. Missing labels:
    those keys are absent. Each pair is encoded once, whatever number of probes read it.
    """
    model.eval()
    out: dict = {}
    splits = {"train": (train_images, train_meta), "eval": (eval_images, eval_meta)}
    features: dict[str, dict[int, np.ndarray]] = {split: {} for split in splits}
    for name, labeller in LINEAR_PROBES.items():
        labelled = {split: labeller(meta) for split, (_, meta) in splits.items()}
        if not labelled["train"][0] or not labelled["eval"][0]:
            continue
        for split, (indices, _) in labelled.items():
            todo = [i for i in indices if i not in features[split]]
            if todo:
                emb = clip_image_features(model, splits[split][0][todo], batch_size)["global"]
                features[split].update(zip(todo, emb, strict=True))
        (train_i, train_y), (eval_i, eval_y) = labelled["train"], labelled["eval"]
        result = linear_probe(
            np.stack([features["train"][i] for i in train_i]),
            train_y,
            np.stack([features["eval"][i] for i in eval_i]),
            eval_y,
            seed=seed,
        )
        out |= {f"{name}_{k}": result[r] for k, r in (("probe", "acc"), ("majority", "majority"),
                                                      ("chance", "chance"), ("n", "n"))}  # fmt: skip
    return out
