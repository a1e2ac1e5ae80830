"""CLIP-RT's contrastive imitation loss (eq. 5.4) and its instruction prompt (Figure 5.2).

CLIP-RT scores a context c_i = f(v_i) + g(ℓ_i) (image and instruction embeddings, eq. 5.3) against
language actions z_j = g(u_j). Eq. 5.4 is a binary cross-entropy over all M × M pairs of a
mini-batch, with σ of the cosine similarity as the probability that the pair is positive:

    L_CIL = -1/M² Σ_i Σ_j [ y_ij log σ(s_ij) + (1 - y_ij) log(1 - σ(s_ij)) ],
    s_ij  = logit_scale · ĉ_i · ẑ_j + logit_bias,

y_ij = 1 when i = j or when u_i and u_j share the same low-level action (a_i = a_j), else 0.
Eq. 5.4 writes σ(ĉ_i · ẑ_j), which is ``logit_scale = 1`` and ``logit_bias = 0``; a learned scale
and bias (the SigLIP parametrisation, e.g. scale 10 and bias -10 at initialisation) let the
sigmoid reach confident values, since a cosine alone only spans σ(-1)..σ(1) ≈ 0.27..0.73.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

CLIPRT_PROMPT = "What motion should the robot arm perform to complete the instruction {instruction}?"


def format_prompt(instruction: str) -> str:
    """The text CLIP-RT encodes for an instruction ℓ: :data:`CLIPRT_PROMPT` with ℓ filled in.

    Surrounding whitespace of ``instruction`` is dropped; the text is otherwise kept as given.
    """
    if not isinstance(instruction, str) or not instruction.strip():
        raise ValueError(f"instruction: expected a non-empty string, got {instruction!r}")
    return CLIPRT_PROMPT.format(instruction=instruction.strip())


def cil_labels(action_ids: torch.Tensor) -> torch.Tensor:
    """The ``[M, M]`` float labels y_ij of eq. 5.4: 1 where i = j or action_ids[i] == action_ids[j]."""
    if action_ids.ndim != 1:
        raise ValueError(f"action_ids: expected [M] integer ids, got shape {list(action_ids.shape)}")
    same = action_ids[:, None] == action_ids[None, :]
    return (same | torch.eye(len(action_ids), dtype=torch.bool, device=action_ids.device)).float()


def contrastive_imitation_loss(
    context: torch.Tensor,
    action: torch.Tensor,
    action_ids: torch.Tensor,
    logit_scale: float | torch.Tensor,
    logit_bias: float | torch.Tensor | None = None,
) -> torch.Tensor:
    """Eq. 5.4: the mean sigmoid binary cross-entropy over the M × M context/action pairs.

    Args:
        context: ``[M, D]`` context embeddings c_i = f(v_i) + g(ℓ_i), unnormalized.
        action: ``[M, D]`` language-action embeddings z_j = g(u_j), unnormalized.
        action_ids: ``[M]`` integer id of the low-level action a_i behind each u_i; equal ids make
            a pair positive.
        logit_scale: the multiplier of the cosine similarities (a float or a scalar tensor; pass
            ``model.logit_scale.exp()`` for open_clip's log-parametrised scale). 1 is eq. 5.4 as printed.
        logit_bias: added to the scaled similarities; None = 0.

    Returns:
        The scalar loss (mean over M² pairs), differentiable w.r.t. the embeddings, scale and bias.
    """
    if context.ndim != 2 or action.shape != context.shape or context.shape[0] == 0:
        raise ValueError(
            f"context/action: expected the same shape [M, D] with M >= 1, got {list(context.shape)} and "
            f"{list(action.shape)}"
        )
    if action_ids.shape != (context.shape[0],) or action_ids.is_floating_point():
        raise ValueError(
            f"action_ids: expected [{context.shape[0]}] integer ids, got shape {list(action_ids.shape)} "
            f"dtype {action_ids.dtype}"
        )
    c_hat = F.normalize(context, dim=-1)
    z_hat = F.normalize(action, dim=-1)
    logits = logit_scale * (c_hat @ z_hat.T)
    if logit_bias is not None:
        logits = logits + logit_bias
    labels = cil_labels(action_ids.to(context.device)).to(logits.dtype)
    return F.binary_cross_entropy_with_logits(logits, labels, reduction="mean")
