"""The attribute probes of a CLIP pretraining report (issue 16): colour on crops, the gripper on scenes.

``colour_probe`` is zero-shot: each held-out crop chooses among "a photo of a {colour} {noun}" over
every colour of the sim (sim/world/objects.py COLORS) with its own true noun. ``gripper_probes`` are
linear probes (models/clip/probes.py) fitted on the TRAIN split's scene features and scored on the
EVAL split's: where the nearest object lies from the gripper (``meta["gripper"]["dir"]``) and whether
the gripper is open. A probe whose labels the pairs lack (pairs rendered before those keys existed)
is skipped: its keys are absent from the result, so the metrics stay numbers MLflow can log.
"""

from __future__ import annotations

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


@torch.no_grad()
def gripper_probes(
    model: torch.nn.Module,
    train_images: np.ndarray,
    train_meta: list[dict],
    eval_images: np.ndarray,
    eval_meta: list[dict],
    seed: int = 0,
    batch_size: int = 128,
) -> dict:
    """Linear probes of frozen scene features: TRAIN scenes fit, EVAL scenes score.

    Returns, per probe that both splits have labels for, ``gripper_dir_probe`` (accuracy of the
    direction of the nearest object from the gripper), ``gripper_dir_majority`` (the most frequent
    training direction scored on eval), ``gripper_dir_chance`` and ``gripper_dir_n`` (eval scenes);
    the same four for ``gripper_open`` (open or closed). Missing labels: those keys are absent.
    """
    model.eval()
    out: dict = {}
    features: dict[str, dict[int, np.ndarray]] = {"train": {}, "eval": {}}
    splits = {"train": (train_images, train_meta), "eval": (eval_images, eval_meta)}
    for key, name in (("dir", "gripper_dir"), ("open", "gripper_open")):
        labelled = {split: gripper_labels(meta, key) for split, (_, meta) in splits.items()}
        if not labelled["train"][0] or not labelled["eval"][0]:
            continue
        for split, (indices, _) in labelled.items():  # each scene is encoded once for both probes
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
        out |= {
            f"{name}_probe": result["acc"],
            f"{name}_majority": result["majority"],
            f"{name}_chance": result["chance"],
            f"{name}_n": result["n"],
        }
    return out
