"""The CLIP backbone: any open_clip architecture by name, weights from a tag, a local file or nowhere.

ela's embedded default is ``ela-tiny`` (``model_configs/ela-tiny.json``): a 4-layer, 128-wide ViT on
128x128 images (patch 16, so 8x8 patches) and a 4-layer text transformer over 32 tokens of open_clip's
own BPE tokenizer (GST's and PROGrasp's; CLIP-RT's default study uses ``ela-conv``, open_clip's
ModifiedResNet). Each is an open_clip model config registered with ``open_clip.add_model_config``, not
a fork. Checkpoints are ``models/checkpoint.py``'s format, kind "clip": the weights, the ``ClipConfig``
and the open_clip model config, loaded with ``torch.load(weights_only=True)``. ``ClipConfig.pretrained``
also takes foreign weight files (a bare state dict, or one under ``"state_dict"``, as open_clip ships).
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import json
import logging
import math
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import open_clip
import torch
import torch.nn.functional as F
from open_clip.modified_resnet import ModifiedResNet

from ela.models.checkpoint import Checkpoint, CheckpointError, from_payload, is_ela_checkpoint, read_file
from ela.models.checkpoint import save_checkpoint as write_checkpoint
from ela.platform.checks import at_least

MODEL_CONFIG_DIR = Path(__file__).parent / "model_configs"
KIND = "clip"  # the checkpoint kind of a CLIP backbone


@dataclass
class ClipConfig:
    name: str = "ela-tiny"  # open_clip architecture name (open_clip.list_models(), plus ela-tiny*)
    pretrained: str = ""  # "" = random init; an open_clip tag ("openai"); or a local checkpoint file
    image_size: int = at_least(0, default=128)  # input side in pixels; 0 keeps the architecture's own size
    context_length: int = at_least(0, default=0)  # text tokens; 0 keeps the architecture's own length
    device: str = "cpu"  # torch device for the model ("cpu", "cuda")
    cache_dir: str = ""  # where open_clip keeps downloaded tags; "" = open_clip's default


def register_ela_configs() -> None:
    """Add ``models/clip/model_configs`` to open_clip's registry (idempotent)."""
    if "ela-tiny" not in open_clip.list_models():
        open_clip.add_model_config(MODEL_CONFIG_DIR)


def config_hash(obj: Any, length: int = 12) -> str:
    """A short, stable hex digest of a dataclass (or JSON-able value), for cache keys."""
    data = asdict(obj) if hasattr(obj, "__dataclass_fields__") else obj
    text = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def _check_name(name: str) -> None:
    register_ela_configs()
    if name not in open_clip.list_models():
        raise ValueError(
            f"ClipConfig.name={name!r} is not an open_clip architecture; known: {open_clip.list_models()}"
        )


def _is_file_like(pretrained: str) -> bool:
    return os.sep in pretrained or pretrained.endswith((".pt", ".pth", ".bin", ".safetensors"))


_WEIGHTS_FOLLOW = contextvars.ContextVar("ela_clip_weights_follow", default=False)


@contextlib.contextmanager
def weights_follow():
    """Within it, :func:`create_clip` builds architectures whose weights the caller loads right after
    (a policy checkpoint holding the backbone), so open_clip's "initialized randomly" warning, which
    would be false, is not shown."""
    token = _WEIGHTS_FOLLOW.set(True)
    try:
        yield
    finally:
        _WEIGHTS_FOLLOW.reset(token)


def create_clip(cfg: ClipConfig) -> tuple[torch.nn.Module, Any, Any]:
    """Build ``cfg.name`` and load ``cfg.pretrained``; returns ``(model, preprocess, tokenizer)``.

    ``preprocess`` is open_clip's eval transform (PIL image -> normalized CHW tensor); ``tokenizer``
    maps a list of strings to a ``[N, context_length]`` long tensor. The model is in eval mode.
    Raises ValueError for an unknown name, FileNotFoundError for a missing checkpoint file and
    ValueError for a checkpoint that does not fit the architecture.
    """
    _check_name(cfg.name)
    tag = cfg.pretrained if cfg.pretrained and not _is_file_like(cfg.pretrained) else None
    if tag is not None and os.path.isfile(tag):
        tag = None  # a bare file name in the current directory
    if tag is not None and tag not in open_clip.list_pretrained_tags_by_model(cfg.name):
        raise ValueError(
            f"ClipConfig.pretrained={tag!r} is neither a file nor an open_clip tag of {cfg.name!r}; "
            f"tags: {open_clip.list_pretrained_tags_by_model(cfg.name)}"
        )
    factory_log = logging.getLogger("open_clip.factory")
    level = factory_log.level
    if (cfg.pretrained and tag is None) or _WEIGHTS_FOLLOW.get():
        factory_log.setLevel(logging.ERROR)  # its "initialized randomly" warning: weights load after it
    try:
        model, _, preprocess = open_clip.create_model_and_transforms(
            cfg.name,
            pretrained=tag,
            device=cfg.device,
            force_image_size=cfg.image_size or None,
            force_context_length=cfg.context_length or None,
            cache_dir=cfg.cache_dir or None,
        )
    finally:
        factory_log.setLevel(level)
    if cfg.pretrained and tag is None:
        load_weights(model, cfg.pretrained, cfg)
    tokenizer = open_clip.get_tokenizer(cfg.name, context_length=cfg.context_length or None)
    model.eval()
    return model, preprocess, tokenizer


def model_config_of(cfg: ClipConfig) -> dict:
    """The open_clip model config ``cfg`` builds, with its image size and context length applied."""
    _check_name(cfg.name)
    model_cfg = json.loads(json.dumps(open_clip.get_model_config(cfg.name)))
    if cfg.image_size:
        model_cfg["vision_cfg"]["image_size"] = cfg.image_size
    if cfg.context_length:
        model_cfg["text_cfg"]["context_length"] = cfg.context_length
    return model_cfg


def save_checkpoint(
    model: torch.nn.Module, cfg: ClipConfig, path: str | Path, meta: dict | None = None
) -> Path | str:
    """Write a CLIP backbone checkpoint to ``path`` atomically: the weights, ``cfg`` (``pretrained``
    cleared: the file has the weights) and the open_clip model config; ``meta`` is its ``extra``."""
    configs = {"clip": replace(cfg, pretrained=""), "open_clip": model_config_of(cfg)}
    return write_checkpoint(path, KIND, model.state_dict(), configs, extra=meta)


def read_checkpoint(path: str | Path) -> Checkpoint:
    """The weights file at ``path`` (``torch.load(weights_only=True)``): an ela checkpoint of kind
    "clip", or a foreign file (a bare state dict or one under ``"state_dict"``), then with no configs.
    FileNotFoundError or CheckpointError (a ValueError) naming the file otherwise."""
    payload = read_file(path)
    if is_ela_checkpoint(payload):
        return from_payload(payload, path, KIND)
    state_dict = payload.get("state_dict", payload) if isinstance(payload, dict) else payload
    if not isinstance(state_dict, dict) or not all(isinstance(v, torch.Tensor) for v in state_dict.values()):
        raise CheckpointError(
            f"CLIP checkpoint {str(path)!r} holds a {type(payload).__name__} that is neither an ela "
            "checkpoint nor a state dict of tensors"
        )
    weights = {k.removeprefix("module."): v for k, v in state_dict.items()}
    return Checkpoint(KIND, weights, path=str(path))


def load_weights(model: torch.nn.Module, path: str | Path, cfg: ClipConfig) -> dict:
    """Load the checkpoint at ``path`` into ``model`` (built from ``cfg``); returns its ``extra``."""
    ckpt = read_checkpoint(path)
    if "open_clip" in ckpt.configs:
        expected = model_config_of(cfg)
        if ckpt.configs["open_clip"] != expected:
            saved_name = ckpt.config("clip").get("name")
            diff = sorted(_diff_keys(ckpt.configs["open_clip"], expected))
            raise ValueError(
                f"CLIP checkpoint {str(path)!r} was built for {saved_name!r}, which differs from "
                f"ClipConfig.name={cfg.name!r} (image_size={cfg.image_size}) at {diff}"
            )
    own = model.state_dict()
    state_dict = ckpt.weights
    missing = sorted(set(own) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(own))
    shapes = [
        f"{k}: file {tuple(v.shape)} vs model {tuple(own[k].shape)}"
        for k, v in state_dict.items()
        if k in own and tuple(v.shape) != tuple(own[k].shape)
    ]
    if missing or unexpected or shapes:
        raise ValueError(
            f"CLIP checkpoint {str(path)!r} does not fit architecture {cfg.name!r}: "
            f"missing {missing[:5]}{'...' if len(missing) > 5 else ''} ({len(missing)}), "
            f"unexpected {unexpected[:5]} ({len(unexpected)}), shape mismatches {shapes[:5]}"
        )
    model.load_state_dict(state_dict, strict=True)
    return ckpt.extra


def _diff_keys(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in set(a) | set(b):
            out += _diff_keys(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [] if a == b else [f"{prefix.rstrip('.')}={a!r} (file) vs {b!r}"]


def load_clip(path: str | Path, device: str = "cpu") -> tuple[torch.nn.Module, Any, Any, ClipConfig]:
    """Rebuild a model from an ela checkpoint alone; returns ``(model, preprocess, tokenizer, cfg)``."""
    ckpt = read_checkpoint(path)
    if not ckpt.configs:
        raise ValueError(
            f"CLIP checkpoint {str(path)!r} is a bare state dict; pass a ClipConfig to create_clip"
        )
    cfg = ClipConfig(**{**ckpt.config("clip"), "pretrained": str(path), "device": device})
    model, preprocess, tokenizer = create_clip(cfg)
    return model, preprocess, tokenizer, cfg


def image_mean_std(model: torch.nn.Module) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The per-channel mean and std (0-1 scale) the model's preprocessing normalizes with."""
    pcfg = open_clip.get_model_preprocess_cfg(model)
    return tuple(pcfg["mean"]), tuple(pcfg["std"])


def images_to_tensor(images: np.ndarray, image_size: int, mean: tuple, std: tuple) -> torch.Tensor:
    """``[N, H, W, 3]`` uint8 RGB -> ``[N, 3, S, S]`` float normalized tensor (bilinear resize to S)."""
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise ValueError(f"images: expected [N, H, W, 3] uint8, got {images.shape} {images.dtype}")
    images = np.ascontiguousarray(images)
    if not images.flags.writeable:  # arrays loaded from .npz are read-only; torch wants to own them
        images = images.copy()
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float().div_(255.0)
    if x.shape[-2:] != (image_size, image_size):
        x = F.interpolate(
            x, size=(image_size, image_size), mode="bilinear", antialias=True, align_corners=False
        )
    m = torch.tensor(mean).view(1, 3, 1, 1)
    s = torch.tensor(std).view(1, 3, 1, 1)
    return (x - m) / s


def image_size_of(model: torch.nn.Module) -> int:
    """The square input side (pixels) of the model's image tower."""
    size = model.visual.image_size
    return int(size[0] if isinstance(size, (tuple, list)) else size)


@torch.no_grad()
def encode_images(model: torch.nn.Module, images: np.ndarray, patches: bool = False) -> dict[str, np.ndarray]:
    """Embed uint8 ``[N, H, W, 3]`` images; returns ``{"global": [N, D]}`` L2-normalized float32.

    With ``patches=True`` also ``"patch": [N, P, D]``: the image tower's spatial tokens projected into
    the joint space (not normalized). A ViT gives its patch tokens after the final norm, P =
    (side / patch)^2; a convolutional tower (open_clip's ModifiedResNet) gives its last stage at stride 16
    through the attention pool's value and output projections, P = (side / 16)^2 (``_resnet_tokens``).
    """
    mean, std = image_mean_std(model)
    device = next(model.parameters()).device
    x = images_to_tensor(images, image_size_of(model), mean, std).to(device)
    visual = model.visual
    if isinstance(visual, ModifiedResNet):
        pooled, tokens = _resnet_tokens(visual, x) if patches else (visual(x), None)
    else:
        previous = visual.output_tokens
        visual.output_tokens = patches
        try:
            out = visual(x)
        finally:
            visual.output_tokens = previous
        pooled, tokens = out if patches else (out, None)
        if patches and visual.proj is not None:
            tokens = tokens @ visual.proj
    result = {"global": F.normalize(pooled, dim=-1).float().cpu().numpy()}
    if patches:
        result["patch"] = tokens.float().cpu().numpy()
    return result


def _resnet_tokens(visual: torch.nn.Module, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(pooled [N, D], spatial tokens [N, h*w, D]) of a ModifiedResNet at stride 16: the last stage run
    on layer3's map without its 2x average pools, each cell with the positional embedding of its
    stride-32 cell, through the attention pool's value and output projections (the pool's attention
    output for a query that attends to that cell alone). So a 128 px tower gives 8 x 8 tokens, as many
    as a ViT with 16 px patches, where its last map has 4 x 4. With one block in the last stage (as
    ``ela-conv``) these are the trained weights at their trained scale, and each 2 x 2 of cells
    averages, before the block's last ReLU, to the trained stride-32 cell; later blocks of a deeper
    stage see a map twice as fine as in training."""
    out = visual.forward_intermediates(x, indices=[3])
    fmap = out["image_intermediates"][0]  # layer3's [N, C, H, W]
    for block in visual.layer4:
        fmap = _unpooled_block(block, fmap)
    c, h, w = fmap.shape[1:]
    pos = visual.attnpool.positional_embedding[1:].to(fmap.dtype)  # the stride-32 grid's, row-major
    side = math.isqrt(pos.shape[0])
    pos = F.interpolate(pos.t().reshape(1, c, side, side), size=(h, w), mode="nearest")  # 2x2 per cell
    cells = (fmap + pos).flatten(2).transpose(1, 2)
    tokens = visual.attnpool.c_proj(visual.attnpool.v_proj(cells))
    return out["image_features"], tokens


def _unpooled_block(block: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    """open_clip's Bottleneck on ``x`` without its average pools (stride 1)."""
    out = block.act2(block.bn2(block.conv2(block.act1(block.bn1(block.conv1(x))))))
    out = block.bn3(block.conv3(out))
    identity = x if block.downsample is None else block.downsample[2](block.downsample[1](x))
    return block.act3(out + identity)


@torch.no_grad()
def encode_texts(model: torch.nn.Module, tokenizer: Any, texts: list[str]) -> np.ndarray:
    """Embed strings; returns ``[N, D]`` L2-normalized float32."""
    device = next(model.parameters()).device
    features = model.encode_text(tokenizer(texts).to(device))
    return F.normalize(features, dim=-1).float().cpu().numpy()
