"""PROGrasp's proposal features (§4.3): for each record the region proposals (the class-agnostic boxes
of every object in the scene graph: the sim has no object detector), the CLIP global token of the
image and of each proposal's crop, the crop's pooled patch tokens, box geometry and a colour
descriptor. :func:`encode_split` writes one features file per split (``encode_split_task`` is its Ray
task); the online episode calls :func:`proposal_features` for a freshly rendered image.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import ray
import torch

from ela.models.clip.model import image_size_of, load_clip
from ela.models.metrics import iou
from ela.models.prograsp.modules import (
    COLOUR,
    box_geometry,
    colour_descriptor,
    crop_boxes,
    match_features,
    pool_patches,
    region_tokens,
)
from ela.platform.checks import at_least
from ela.platform.imdial import IMDialRecord, read_split
from ela.workers.features import clip_image_features


@dataclass
class ProposalConfig:
    """How proposals are cut and encoded."""

    # crop patch tokens pooled to a side x side grid for Q-gen and A-int
    patch_side: int = at_least(1, default=4)
    crop_margin: float = at_least(0, default=0.1)  # crops grow by this fraction of the box side on each side
    batch: int = at_least(1, default=64)  # crops per CLIP forward pass


def _load_image(split_path: Path, record: IMDialRecord) -> np.ndarray:
    from PIL import Image

    path = split_path.parent / record.image
    if not path.is_file():
        raise FileNotFoundError(f"{split_path}: record {record.id!r} names image {record.image!r}, missing")
    return np.asarray(Image.open(path).convert("RGB"))


def proposals_of(meta: dict) -> tuple[list[tuple], list[int]]:
    """(boxes in pixels, object ids) of every object with a box in a scene's graph."""
    objs = [o for o in meta["graph"]["objects"] if o.get("box")]
    return [tuple(float(v) for v in o["box"]) for o in objs], [int(o["id"]) for o in objs]


def proposal_features(
    clip_model, image: np.ndarray, boxes: list[tuple], cfg: ProposalConfig | None = None
) -> dict:
    """The features of one image's proposals that the modules read: {"boxes" [N, 4] px, "image" [D],
    "crops" [N, D], "patches" [N, side², D], "geometry" [N, 8], "colour" [N, 30]} (float32 tensors)
    from ``image`` [H, W, 3] uint8 and its proposal ``boxes`` (pixels). The online episode calls it
    for a freshly rendered image."""
    from PIL import Image

    cfg = cfg or ProposalConfig()
    side = image_size_of(clip_model)
    crops = np.stack([np.asarray(Image.fromarray(c).resize((side, side), Image.BILINEAR))
                      for c in crop_boxes(image, boxes, cfg.crop_margin)])  # fmt: skip
    enc = clip_image_features(clip_model, crops, cfg.batch, patches=True)
    return {
        "boxes": torch.tensor(boxes, dtype=torch.float32),
        "image": torch.from_numpy(clip_image_features(clip_model, image[None])["global"][0]),
        "crops": torch.from_numpy(enc["global"]),
        "patches": torch.from_numpy(pool_patches(enc["patch"], cfg.patch_side)),
        "geometry": torch.from_numpy(box_geometry(boxes, image.shape[1])),
        "colour": torch.from_numpy(np.stack([colour_descriptor(image, b) for b in boxes])),
    }


def encode_split(split_path: str | Path, clip_path: str, out_path: str | Path,
                 cfg: ProposalConfig | None = None) -> dict:  # fmt: skip
    """Write the features file of one split (see the module docstring); returns {"records", "crops"}.

    The file maps record id → {"boxes" [N, 4] px, "object_ids" [N], "image" [D], "crops" [N, D],
    "patches" [N, side², D], "geometry" [N, 8], "colour" [N, 30]} (float32 tensors), written to a
    temporary name first.
    """
    from ela.sim.prograsp.imdial_sim import read_scenes

    cfg = cfg or ProposalConfig()
    split_path, out_path = Path(split_path), Path(out_path)
    _, records = read_split(split_path)
    scenes = read_scenes(split_path)
    model, _, _, _ = load_clip(clip_path)
    out, n_crops = {}, 0
    for record in records:
        boxes, ids = proposals_of(scenes[record.id])
        out[record.id] = proposal_features(model, _load_image(split_path, record), boxes, cfg)
        out[record.id]["object_ids"] = torch.tensor(ids, dtype=torch.long)
        n_crops += len(boxes)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".tmp")
    torch.save(out, tmp)
    tmp.replace(out_path)
    return {"records": len(out), "crops": n_crops}


def load_features(path: str | Path) -> dict[str, dict[str, torch.Tensor]]:
    """A features file of :func:`encode_split`, loaded with ``weights_only=True``."""
    return torch.load(path, map_location="cpu", weights_only=True)


def match_box(feat: dict, box) -> int:
    """The index of the proposal that overlaps ``box`` most (labels and proposals share boxes)."""
    return int(np.argmax(np.asarray(iou(feat["boxes"].numpy(), np.asarray(box, dtype=np.float64)))))


def colour_of(feat: dict) -> torch.Tensor:
    """``feat["colour"]`` [N, 30]; zeros with a warning for features built before the colour
    descriptor existed (build them with :func:`proposal_features` to keep colour grounding)."""
    if "colour" in feat:
        return feat["colour"]
    warnings.warn("proposal features without 'colour': using zeros; build them with proposal_features()",
                  stacklevel=2)  # fmt: skip
    return torch.zeros(feat["boxes"].shape[0], COLOUR)


def proposal_tokens(feat: dict, index: int, match: np.ndarray | None = None) -> torch.Tensor:
    """The ``[4 + P, D]`` DialogModel regions of proposal ``index`` (see region_tokens); with
    ``match`` (the image's ``[N, MATCH]`` :func:`match_features` for one question) ``[5 + P, D]``."""
    parts = (feat["image"], feat["crops"][index], feat["geometry"][index], colour_of(feat)[index],
             feat["patches"][index])  # fmt: skip
    row = None if match is None else match[index]
    return torch.from_numpy(region_tokens(*(p.numpy() for p in parts), match=row))


def question_match(feat: dict, question_text: np.ndarray) -> np.ndarray:
    """A-int's ``[N, MATCH]`` match features of one question's CLIP text embedding over ``feat``'s
    proposals."""
    return match_features(feat["crops"].numpy(), question_text)


encode_split_task = ray.remote(num_cpus=1, max_retries=1)(encode_split)
