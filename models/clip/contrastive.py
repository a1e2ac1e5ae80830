"""The CLIP contrastive loss (eq. 5.2 of the dissertation) and the retrieval / zero-shot figures."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


def clip_contrastive_loss(
    image_features: torch.Tensor,
    text_features: torch.Tensor,
    logit_scale: torch.Tensor | float = 1.0,
    same_text: torch.Tensor | None = None,
) -> torch.Tensor:
    """Eq. 5.2: the mean of the image->text and text->image cross-entropies over a batch of M pairs.

    ``image_features`` and ``text_features`` are ``[M, D]``; they are L2-normalized here, so
    ``x_i . y_j`` is a cosine similarity. Pair i is (image i, text i). ``logit_scale`` multiplies the
    similarities (CLIP's learned inverse temperature, already exponentiated); 1.0 is eq. 5.2 as written.
    ``same_text`` (``[M, M]`` bool, optional) marks pairs whose captions are identical: the target is
    then spread evenly over them instead of a false negative (None = the one-hot targets of eq. 5.2).
    """
    if image_features.shape != text_features.shape:
        raise ValueError(f"image {tuple(image_features.shape)} and text {tuple(text_features.shape)} differ")
    x = F.normalize(image_features, dim=-1)
    y = F.normalize(text_features, dim=-1)
    logits = logit_scale * x @ y.t()
    if same_text is None:
        targets = torch.arange(logits.shape[0], device=logits.device)
    else:
        same = same_text.float()
        targets = same / same.sum(dim=1, keepdim=True)  # symmetric, so it serves both directions
    return 0.5 * (F.cross_entropy(logits, targets) + F.cross_entropy(logits.t(), targets))


def recall_at_k(similarity: np.ndarray, ks: tuple[int, ...] = (1, 5)) -> dict[int, float]:
    """Fraction of rows whose correct column (the diagonal) ranks in the top k, for each k.

    ``similarity`` is ``[N, N]`` with query i's match in column i; ties count against the query.
    """
    rank = _ranks(similarity)
    return {k: float((rank < k).mean()) for k in ks}


def mean_rank(similarity: np.ndarray) -> float:
    """The mean 1-based rank of each row's correct column (see recall_at_k); chance is (N + 1) / 2."""
    return float(_ranks(similarity).mean() + 1)


def _ranks(similarity: np.ndarray) -> np.ndarray:
    if similarity.ndim != 2 or similarity.shape[0] != similarity.shape[1]:
        raise ValueError(f"similarity: expected a square matrix, got {similarity.shape}")
    correct = np.diag(similarity)[:, None]
    return (similarity >= correct).sum(axis=1) - 1  # 0 = best; counts other columns scoring at least as high


def retrieval_metrics(image_emb: np.ndarray, text_emb: np.ndarray, ks: tuple[int, ...] = (1, 5)) -> dict:
    """Image->text and text->image recall@k and mean rank among the N candidates of ``[N, D]``
    normalized embeddings: ``i2t_r{k}``, ``t2i_r{k}``, ``i2t_mean_rank``, ``t2i_mean_rank``."""
    similarity = image_emb @ text_emb.T
    out = {}
    for prefix, sim in (("i2t", similarity), ("t2i", similarity.T)):
        out.update({f"{prefix}_r{k}": value for k, value in recall_at_k(sim, ks).items()})
        out[f"{prefix}_mean_rank"] = mean_rank(sim)
    return out


def zero_shot_accuracy(image_emb: np.ndarray, class_emb: np.ndarray, labels: np.ndarray) -> float:
    """Top-1 accuracy of ``argmax_c image . class_c`` against integer ``labels`` (``[N]``)."""
    predicted = np.argmax(image_emb @ class_emb.T, axis=1)
    return float((predicted == labels).mean())
