"""CLIP-RT (PAPER.md §5.3.2): a CLIP model that scores language actions against the robot's context.

The context of a step is ``c = f(v) + g(ℓ')`` (eq. 5.3): the image embedding plus the embedding of the
instruction ℓ inside the prompt of Figure 5.2 (``models/cliprt/loss.py``'s :data:`CLIPRT_PROMPT`). An action
is ``z = g(u)``, the text embedding of the language supervision u. Pairs are scored by the cosine of
ĉ and ẑ times a learned scale plus a learned bias (the sigmoid's logit; ``models/cliprt/loss.py``'s
docstring says why), and trained with the contrastive imitation loss of eq. 5.4.

The backbone is any open_clip architecture built by :func:`ela.models.clip.model.create_clip`; weights come
from an open_clip tag, a local checkpoint or nowhere. The CLIP-RT-Action ablation (§5.4.4) only
changes the text of each action: ``action_text="opaque"`` encodes "action 17" instead of language.
Checkpoints (``models/checkpoint.py``, kind "cliprt") hold the weights, both configs and the policy's
action vocabulary (one ``{"id", "text", "delta"}`` per language action, handed over as data by the
worker that trained it); :func:`cliprt_from_checkpoint` starts a new run from one (every weight, the
logit scale and the bias).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ela.models.checkpoint import Checkpoint, CheckpointError, load_checkpoint
from ela.models.checkpoint import save_checkpoint as write_checkpoint
from ela.models.clip.model import (
    ClipConfig,
    _diff_keys,
    create_clip,
    image_mean_std,
    image_size_of,
    images_to_tensor,
    model_config_of,
    weights_follow,
)
from ela.models.cliprt.loss import contrastive_imitation_loss, format_prompt
from ela.platform.checks import at_least

KIND = "cliprt"  # the checkpoint kind of a CLIP-RT policy
ACTION_TEXT_STYLES = ("language", "opaque")
FUSIONS = ("add", "film")  # CLIPRTConfig.fusion
MAX_LOGIT_SCALE = 100.0  # clamp on the exp-scale during training, as in CLIP


@dataclass
class CLIPRTConfig:
    clip: ClipConfig = field(default_factory=ClipConfig)  # the backbone (architecture, weights, sizes)
    action_text: str = "language"  # "language": encode each action's text; "opaque": "action <id>"
    # exp-scale of the cosines at construction; 0 keeps the backbone's
    logit_scale_init: float = at_least(0, default=10.0)
    logit_bias_init: float = -10.0  # bias of the logits at construction (SigLIP's init; 0 = eq. 5.4)
    # how the context joins image and instruction: "add" is eq. 5.3, c = f(v) + g(l'); "film" (a
    # deviation from the paper) lets the instruction scale and shift the image's features,
    # c = f(v) * (1 + W_g g(l')) + W_b g(l') + g(l'), starting as eq. 5.3 (W = 0)
    fusion: str = "add"


def opaque_action_text(action_id: int) -> str:
    """The CLIP-RT-Action text of an action: an id token without meaning, "action 17"."""
    return f"action {int(action_id)}"


def check_config(cfg: CLIPRTConfig) -> None:
    """Raise ValueError naming the field when ``cfg`` holds a value CLIPRT cannot use."""
    if cfg.action_text not in ACTION_TEXT_STYLES:
        raise ValueError(
            f"CLIPRTConfig.action_text={cfg.action_text!r}: expected one of {list(ACTION_TEXT_STYLES)}"
        )
    if not (cfg.logit_scale_init == 0 or 0 < cfg.logit_scale_init <= MAX_LOGIT_SCALE):
        raise ValueError(
            f"CLIPRTConfig.logit_scale_init={cfg.logit_scale_init!r}: expected 0 (keep) or in (0, "
            f"{MAX_LOGIT_SCALE}]"
        )
    if cfg.fusion not in FUSIONS:
        raise ValueError(f"CLIPRTConfig.fusion={cfg.fusion!r}: expected one of {list(FUSIONS)}")
    if not math.isfinite(cfg.logit_bias_init):
        raise ValueError(f"CLIPRTConfig.logit_bias_init={cfg.logit_bias_init!r}: expected a finite number")


class CLIPRT(nn.Module):
    """The CLIP-RT policy model: context and action encoders over one CLIP backbone, eq. 5.3 and 5.4.

    ``CLIPRT(ClipConfig(...))`` or ``CLIPRT(CLIPRTConfig(...))``. The backbone is built (and its
    weights loaded) by ``create_clip``, so an unknown architecture or a missing or mismatched
    checkpoint raises there, naming it. The model starts in eval mode on ``cfg.clip.device``.
    """

    def __init__(self, cfg: CLIPRTConfig | ClipConfig):
        super().__init__()
        if isinstance(cfg, ClipConfig):
            cfg = CLIPRTConfig(clip=cfg)
        check_config(cfg)
        self.cfg = cfg
        self.clip, _, self.tokenizer = create_clip(cfg.clip)
        if cfg.logit_scale_init:
            self.clip.logit_scale.data.fill_(math.log(cfg.logit_scale_init))
        # open_clip's CLIP has no bias (SigLIP models do); add one so eq. 5.4 can shift its sigmoid.
        if getattr(self.clip, "logit_bias", None) is None:
            self.logit_bias_param = nn.Parameter(torch.tensor(float(cfg.logit_bias_init)))
        else:
            self.clip.logit_bias.data.fill_(cfg.logit_bias_init)
            self.logit_bias_param = None
        self.mean, self.std = image_mean_std(self.clip)
        self.image_size = image_size_of(self.clip)
        self.film = None  # the "film" fusion's map from g(l') to a scale and a shift of f(v)
        if cfg.fusion == "film":
            width = int(model_config_of(cfg.clip)["embed_dim"])
            self.film = nn.Linear(width, 2 * width)
            nn.init.zeros_(self.film.weight)
            nn.init.zeros_(self.film.bias)
        self.to(cfg.clip.device)
        self.eval()

    # --- the parts of eq. 5.3 --------------------------------------------------------------------

    @property
    def device(self) -> torch.device:
        return self.clip.logit_scale.device

    @property
    def logit_scale(self) -> torch.Tensor:
        """The multiplier of the cosines (a scalar tensor, exp of the backbone's log-scale)."""
        return self.clip.logit_scale.exp().reshape(())

    @property
    def logit_bias(self) -> torch.Tensor:
        """The bias added to the scaled cosines (a scalar tensor)."""
        bias = self.logit_bias_param if self.logit_bias_param is not None else self.clip.logit_bias
        return bias.reshape(())

    def pixels(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """uint8 ``[N, H, W, 3]`` RGB (array or tensor) -> the ``[N, 3, S, S]`` normalized input.

        A float tensor of shape ``[N, 3, S, S]`` is taken as already normalized and passed through.
        """
        if isinstance(images, torch.Tensor):
            if images.is_floating_point():
                if images.ndim != 4 or tuple(images.shape[1:]) != (3, self.image_size, self.image_size):
                    raise ValueError(
                        f"images: a float tensor must be normalized [N, 3, {self.image_size}, "
                        f"{self.image_size}], got {list(images.shape)}"
                    )
                return images.to(self.device)
            images = images.cpu().numpy()
        return images_to_tensor(np.asarray(images), self.image_size, self.mean, self.std).to(self.device)

    def tokens(self, texts: list[str]) -> torch.Tensor:
        """Strings -> ``[N, L]`` token ids on the model's device."""
        if isinstance(texts, str) or not all(isinstance(t, str) for t in texts):
            raise ValueError(f"texts: expected a list of strings, got {texts!r:.80}")
        return self.tokenizer(list(texts)).to(self.device)

    def prompt_tokens(self, instructions: list[str]) -> torch.Tensor:
        """Instructions ℓ -> tokens of the prompt ℓ' (Figure 5.2)."""
        if isinstance(instructions, str):
            raise ValueError(f"instructions: expected a list of strings, got the string {instructions!r}")
        return self.tokens([format_prompt(text) for text in instructions])

    def action_texts(self, texts: list[str], ids: list[int] | None = None) -> list[str]:
        """The strings encoded for actions: ``texts`` as given ("language"), or "action <id>" ("opaque").

        ``ids`` are the vocabulary ids of the actions; only "opaque" reads them, and needs them.
        """
        if self.cfg.action_text == "language":
            return list(texts)
        if ids is None:
            raise ValueError("ids: action_text='opaque' encodes each action's vocabulary id; none were given")
        ids = list(ids)
        if len(ids) != len(texts):
            raise ValueError(f"ids: expected {len(texts)} action ids (one per text), got {len(ids)}")
        return [opaque_action_text(i) for i in ids]

    def encode_image(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """f(v): ``[N, D]`` image embeddings (not normalized)."""
        return self.clip.encode_image(self.pixels(images))

    def encode_instructions(self, instructions: list[str]) -> torch.Tensor:
        """g(ℓ'): ``[N, D]`` embeddings of the prompted instructions (not normalized)."""
        return self.clip.encode_text(self.prompt_tokens(instructions))

    def encode_context(self, images: np.ndarray | torch.Tensor, instructions: list[str]) -> torch.Tensor:
        """c = f(v) + g(ℓ') (eq. 5.3): ``[N, D]`` for N images and their N instructions."""
        image = self.encode_image(images)
        if len(instructions) != image.shape[0]:
            raise ValueError(
                f"instructions: expected {image.shape[0]} (one per image), got {len(instructions)}"
            )
        return self.fuse(image, self.encode_instructions(instructions))

    def fuse(self, image: torch.Tensor, instruction: torch.Tensor) -> torch.Tensor:
        """The context of ``[N, D]`` image and instruction embeddings: their sum (eq. 5.3), or with
        ``fusion="film"`` the image's features scaled and shifted by the instruction, plus it.

        With the sum, ĉ·ẑ ranks actions by an image vote plus an instruction vote (|c| is the same for
        every action), so the instruction cannot change what the image votes for; the film fusion can."""
        if self.film is None:
            return image + instruction
        scale, shift = self.film(instruction).chunk(2, dim=-1)
        return image * (1 + scale) + shift + instruction

    def encode_actions(self, texts: list[str], ids: list[int] | None = None) -> torch.Tensor:
        """z = g(u) (eq. 5.3): ``[K, D]`` embeddings of K actions (texts per :meth:`action_texts`)."""
        return self.clip.encode_text(self.tokens(self.action_texts(texts, ids)))

    def similarity(self, context: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``[N, K]`` logits ``scale · ĉ·ẑ + bias``; their sigmoid is the probability of a pair (eq. 5.4)."""
        c_hat = F.normalize(context, dim=-1)
        z_hat = F.normalize(action, dim=-1)
        return self.logit_scale * (c_hat @ z_hat.T) + self.logit_bias

    # --- eq. 5.4 ---------------------------------------------------------------------------------

    def forward(
        self,
        pixels: torch.Tensor,
        prompt_tokens: torch.Tensor,
        action_tokens: torch.Tensor,
        action_ids: torch.Tensor,
    ) -> torch.Tensor:
        """The loss of eq. 5.4 from model inputs (what DDP wraps); see :meth:`batch_inputs`."""
        context = self.fuse(self.clip.encode_image(pixels), self.encode_unique_text(prompt_tokens))
        action = self.encode_unique_text(action_tokens)
        return contrastive_imitation_loss(context, action, action_ids, self.logit_scale, self.logit_bias)

    def encode_unique_text(self, tokens: torch.Tensor) -> torch.Tensor:
        """g(·) of ``[N, L]`` tokens, running the text tower once per distinct row (a mini-batch
        repeats its instruction and its few language actions); same values and gradients."""
        unique, inverse = torch.unique(tokens, dim=0, return_inverse=True)
        return self.clip.encode_text(unique)[inverse]

    def batch_inputs(self, batch: dict[str, Any]) -> tuple[torch.Tensor, ...]:
        """A mini-batch dict -> the arguments of :meth:`forward`.

        ``batch``: ``images`` uint8 ``[M, H, W, 3]``, ``instructions`` M strings, ``supervisions`` M
        strings (the language action u_i, possibly a paraphrase), ``action_ids`` M ints (a_i).
        """
        missing = {"images", "instructions", "supervisions", "action_ids"} - set(batch)
        if missing:
            raise ValueError(f"batch: missing keys {sorted(missing)}")
        ids = torch.as_tensor(np.asarray(batch["action_ids"], dtype=np.int64), device=self.device)
        supervisions = self.action_texts(batch["supervisions"], ids.tolist())
        return (
            self.pixels(batch["images"]),
            self.prompt_tokens(batch["instructions"]),
            self.tokens(supervisions),
            ids,
        )

    def loss(self, batch: dict[str, Any]) -> torch.Tensor:
        """Eq. 5.4 on a mini-batch dict (keys as in :meth:`batch_inputs`); a differentiable scalar."""
        return self(*self.batch_inputs(batch))

    def clamp_logit_scale(self) -> None:
        """Keep the exp-scale in [1, MAX_LOGIT_SCALE] after an optimizer step."""
        with torch.no_grad():
            self.clip.logit_scale.clamp_(0.0, math.log(MAX_LOGIT_SCALE))


# --- checkpoints -------------------------------------------------------------------------------------


def check_actions(actions: Sequence[dict], where: str = "actions") -> list[dict]:
    """``actions`` as a list if it is a policy's action vocabulary: at least one ``{"id": int >= 0,
    "text": str, "delta": [7 values]}``, ids and texts unique; else ValueError naming ``where``."""
    actions = list(actions) if isinstance(actions, Sequence) and not isinstance(actions, str) else None
    if not actions:
        raise ValueError(f"{where}: expected a non-empty list of {{id, text, delta}} actions")
    for i, a in enumerate(actions):
        ok = isinstance(a, dict) and {"id", "text", "delta"} <= set(a)
        if not ok or isinstance(a["id"], bool) or not isinstance(a["id"], int) or a["id"] < 0:
            raise ValueError(f"{where}[{i}]: expected {{id: int >= 0, text, delta}}, got {a!r:.80}")
        if not isinstance(a["text"], str) or len(a["delta"]) != 7:
            raise ValueError(f"{where}[{i}] (id {a['id']}): expected a text and a 7-element delta")
    for key in ("id", "text"):
        values = [a[key] for a in actions]
        if len(set(values)) != len(values):
            twice = sorted({v for v in values if values.count(v) > 1}, key=str)
            raise ValueError(f"{where}: {key}s {twice!r} appear more than once")
    return actions


def save_cliprt(model: CLIPRT, path: str | Path, actions: Sequence[dict], meta: dict | None = None) -> Path:
    """Write a CLIP-RT policy checkpoint to ``path`` atomically: the weights, the CLIPRTConfig, the
    open_clip model config and ``actions``, the K language actions the policy picks from
    (:func:`check_actions`; the order is the order of its scores).

    ``meta`` (JSON-like: str, numbers, lists, dicts) is stored as given in the checkpoint's
    ``extra``, e.g. the learner config and the epoch. The backbone's ``pretrained`` source is kept in
    ``extra["backbone_pretrained"]``; the stored config has it cleared, since the file holds the weights.
    """
    cfg = replace(model.cfg, clip=replace(model.cfg.clip, pretrained="", device="cpu"))
    configs = {"cliprt": cfg, "open_clip": model_config_of(cfg.clip)}
    extra = {**(meta or {}), "backbone_pretrained": model.cfg.clip.pretrained}
    actions = check_actions(actions, f"save_cliprt {str(path)!r}: actions")
    return write_checkpoint(path, KIND, model.state_dict(), configs, actions, extra)


def read_cliprt(path: str | Path) -> Checkpoint:
    """The CLIP-RT checkpoint at ``path`` (``torch.load(weights_only=True)``), checked for its kind;
    FileNotFoundError or CheckpointError (a ValueError) naming the file otherwise."""
    ckpt = load_checkpoint(path)
    if ckpt.kind != KIND:
        hint = (
            " (a CLIP backbone checkpoint goes in ClipConfig.pretrained instead)"
            if ckpt.kind == "clip"
            else ""
        )
        raise CheckpointError(
            f"CLIP-RT checkpoint {str(path)!r} holds a {ckpt.kind!r} model, expected {KIND!r}{hint}"
        )
    check_actions(ckpt.vocabulary or [], f"CLIP-RT checkpoint {str(path)!r}: its action vocabulary")
    return ckpt


def config_from_dict(data: dict) -> CLIPRTConfig:
    """Rebuild a CLIPRTConfig from its ``asdict`` form (as stored in checkpoints)."""
    return CLIPRTConfig(**{**data, "clip": ClipConfig(**data["clip"])})


def check_fits(cfg: CLIPRTConfig, path: str | Path) -> Checkpoint:
    """The CLIP-RT checkpoint at ``path``, checked to fit ``cfg``: the same open_clip model config
    (architecture, image size, context length) and the same ``action_text``.

    Raises FileNotFoundError for a missing file and ValueError (naming the file and what differs)
    for another format or kind, another architecture or another action text.
    """
    ckpt = read_cliprt(path)
    saved = config_from_dict(ckpt.config("cliprt"))
    expected = model_config_of(cfg.clip)
    if ckpt.config("open_clip") != expected:
        diff = sorted(_diff_keys(ckpt.config("open_clip"), expected))
        raise ValueError(
            f"CLIP-RT checkpoint {str(path)!r} was built for {saved.clip.name!r} (image_size="
            f"{saved.clip.image_size}), which differs from ClipConfig.name={cfg.clip.name!r} "
            f"(image_size={cfg.clip.image_size}) at {diff}"
        )
    if saved.action_text != cfg.action_text:
        raise ValueError(
            f"CLIP-RT checkpoint {str(path)!r} was trained with action_text={saved.action_text!r}, "
            f"but CLIPRTConfig.action_text={cfg.action_text!r}"
        )
    if saved.fusion != cfg.fusion and saved.fusion != "add":
        raise ValueError(
            f"CLIP-RT checkpoint {str(path)!r} was trained with fusion={saved.fusion!r}, but "
            f"CLIPRTConfig.fusion={cfg.fusion!r} (only an 'add' checkpoint starts another fusion)"
        )
    return ckpt


def cliprt_from_checkpoint(cfg: CLIPRTConfig, path: str | Path) -> CLIPRT:
    """A CLIPRT built as ``cfg`` holding every weight of the checkpoint at ``path``, its logit scale
    and bias included (``cfg.clip.pretrained`` is not loaded: the file has the weights). Checked by
    :func:`check_fits`; the model is on ``cfg.clip.device``. A ``fusion="film"`` config may start from
    an eq. 5.3 (``"add"``) checkpoint: its film layer then starts at zero, the checkpoint's policy."""
    ckpt = check_fits(cfg, path)
    with weights_follow():
        model = CLIPRT(replace(cfg, clip=replace(cfg.clip, pretrained="")))
    if config_from_dict(ckpt.config("cliprt")).fusion == cfg.fusion:
        return ckpt.load_into(model)
    # an eq. 5.3 checkpoint under the film fusion: all of its weights; the film layer keeps its zero
    # init, so the model starts as the checkpoint's policy
    film, model.film = model.film, None
    ckpt.load_into(model)
    model.film = film
    return model


def rebuild_cliprt(ckpt: Checkpoint, device: str = "cpu") -> CLIPRT:
    """The CLIPRT a checkpoint read by :func:`read_cliprt` describes, with its weights, on ``device``."""
    cfg = config_from_dict(ckpt.config("cliprt"))
    with weights_follow():
        model = CLIPRT(replace(cfg, clip=replace(cfg.clip, pretrained="", device=device)))
    return ckpt.load_into(model)


def load_cliprt(path: str | Path, device: str = "cpu") -> CLIPRT:
    """Rebuild a CLIPRT from a checkpoint alone (no download: the weights are in the file)."""
    return rebuild_cliprt(read_cliprt(path), device)


def state_hash(model: nn.Module) -> str:
    """A sha256 hex digest over the model's state dict (names, dtypes and bytes), to compare replicas."""
    digest = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        digest.update(name.encode())
        digest.update(str(tensor.dtype).encode())
        digest.update(tensor.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()
