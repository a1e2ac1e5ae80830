"""Evaluation math: the VisDial retrieval metrics (§3.4.3) and box IoU with Acc@IoU (Table 4.1).

VisDial gives each question 100 answer options with one ground truth. A model scores every option
(higher = better, e.g. the log-likelihood of the option); the options are ranked by score and

- R@k is the fraction of rounds whose ground truth ranks in the top k (k = 1, 5, 10),
- MRR is the mean of 1 / rank of the ground truth,
- Mean is the mean rank of the ground truth (1 = best, 100 = worst),
- NDCG (the primary metric) scores the whole ranking against dense relevance annotations.

Ties. ``ties="stable"`` (the default) breaks equal scores by option index, lower index first, which
is what a stable descending sort of the scores gives (and what the official VisDial evaluation gives
on tie-free scores). ``ties="pessimistic"`` ranks the ground truth below every option that ties
with it, so a model that scores all options equally gets rank 100 rather than a lucky rank 1.
NDCG always uses the stable order.

All functions take torch tensors or numpy arrays (anything ``np.asarray`` reads) and return floats
or numpy arrays; they never need a GPU.
"""

from __future__ import annotations

from typing import Any

import numpy as np

NUM_OPTIONS = 100  # answer options per VisDial round
TIES = ("stable", "pessimistic")


def _as_numpy(value: Any, name: str) -> np.ndarray:
    """A float64 numpy array from a tensor (on any device) or an array-like."""
    if hasattr(value, "detach"):  # torch.Tensor without importing torch here
        value = value.detach().cpu().numpy()
    array = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        raise ValueError(
            f"{name}: expected finite values, got NaN or inf at {np.argwhere(~np.isfinite(array))[0]}"
        )
    return array


def _check_scores(scores: np.ndarray, name: str = "scores") -> None:
    if scores.ndim != 2 or scores.shape[0] == 0 or scores.shape[1] < 1:
        raise ValueError(f"{name}: expected shape [N, options] with N >= 1, got {list(scores.shape)}")


def gt_ranks(scores: Any, gt_index: Any, ties: str = "stable") -> np.ndarray:
    """The 1-based rank of each round's ground-truth option among its options.

    Args:
        scores: ``[N, O]`` option scores, higher = better (O = 100 on VisDial).
        gt_index: ``[N]`` integer index in ``0..O-1`` of the ground-truth option of each round.
        ties: ``"stable"`` or ``"pessimistic"`` (module docstring).

    Returns:
        ``[N]`` int64 ranks in ``1..O``.
    """
    if ties not in TIES:
        raise ValueError(f"ties: expected one of {TIES}, got {ties!r}")
    scores = _as_numpy(scores, "scores")
    _check_scores(scores)
    n, o = scores.shape
    index = _as_numpy(gt_index, "gt_index").reshape(-1)
    if index.shape[0] != n:
        raise ValueError(
            f"gt_index: expected shape [{n}] to match scores [{n}, {o}], got {list(index.shape)}"
        )
    if np.any(index != np.round(index)) or np.any(index < 0) or np.any(index >= o):
        bad = index[(index != np.round(index)) | (index < 0) | (index >= o)][0]
        raise ValueError(f"gt_index: expected integers in 0..{o - 1}, got {bad!r}")
    index = index.astype(np.int64)
    gt_score = scores[np.arange(n), index][:, None]
    better = (scores > gt_score).sum(axis=1)
    tied = scores == gt_score  # includes the ground truth itself
    if ties == "stable":
        tied_before = (tied & (np.arange(o)[None, :] < index[:, None])).sum(axis=1)
    else:
        tied_before = tied.sum(axis=1) - 1
    return (1 + better + tied_before).astype(np.int64)


def sparse_metrics(scores: Any, gt_index: Any, ties: str = "stable") -> dict[str, float]:
    """The single-answer VisDial metrics over N rounds.

    Args:
        scores: ``[N, 100]`` option scores, higher = better.
        gt_index: ``[N]`` ground-truth option index of each round (``0..99``).
        ties: how equal scores rank (module docstring).

    Returns:
        ``{"r@1", "r@5", "r@10", "mrr", "mean"}``: recalls and MRR as fractions in 0..1 (the paper
        prints them as percentages), ``mean`` the mean rank in 1..100 (lower = better).
    """
    ranks = gt_ranks(scores, gt_index, ties=ties).astype(np.float64)
    return {
        "r@1": float(np.mean(ranks <= 1)),
        "r@5": float(np.mean(ranks <= 5)),
        "r@10": float(np.mean(ranks <= 10)),
        "mrr": float(np.mean(1.0 / ranks)),
        "mean": float(np.mean(ranks)),
    }


def _dcg(relevance_in_order: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Σ_{i≤k} rel_i / log2(i + 1) per row, i 1-based, with a per-row cut-off k."""
    positions = np.arange(1, relevance_in_order.shape[1] + 1)
    discounted = relevance_in_order / np.log2(positions + 1)[None, :]
    discounted[positions[None, :] > k[:, None]] = 0.0
    return discounted.sum(axis=1)


def ndcg_per_round(scores: Any, relevance: Any) -> np.ndarray:
    """NDCG of each densely annotated round (the VisDial protocol), ``[N]`` in 0..1.

    k is the number of options with nonzero relevance in that round; the gain of an option is its
    relevance; DCG sums rel_i / log2(i + 1) over the top k options ranked by score (ties: stable),
    and is divided by the DCG of the top k in the ideal order (relevance descending).
    """
    scores = _as_numpy(scores, "scores")
    _check_scores(scores)
    relevance = _as_numpy(relevance, "relevance")
    if relevance.shape != scores.shape:
        raise ValueError(
            f"relevance: expected shape {list(scores.shape)} like scores, got {list(relevance.shape)}"
        )
    if np.any(relevance < 0):
        raise ValueError(f"relevance: expected values >= 0, got {relevance[relevance < 0][0]!r}")
    k = (relevance != 0).sum(axis=1)
    if np.any(k == 0):
        raise ValueError(
            f"relevance: row {int(np.argmax(k == 0))} has no option of nonzero relevance; "
            "NDCG is undefined there"
        )
    order = np.argsort(-scores, axis=1, kind="stable")
    ranked = np.take_along_axis(relevance, order, axis=1)
    ideal = -np.sort(-relevance, axis=1)
    return _dcg(ranked, k) / _dcg(ideal, k)


def ndcg(scores: Any, relevance: Any) -> float:
    """Mean NDCG over N densely annotated rounds, a float in 0..1.

    Args:
        scores: ``[N, 100]`` option scores of the annotated round of each dialog, higher = better.
        relevance: ``[N, 100]`` dense relevance of each option (VisDial: 0, 0.5 or 1), at least one
            nonzero per row.
    """
    return float(np.mean(ndcg_per_round(scores, relevance)))


def _as_boxes(value: Any, name: str) -> np.ndarray:
    boxes = _as_numpy(value, name)
    if boxes.shape[-1:] != (4,) or boxes.ndim > 2:
        raise ValueError(f"{name}: expected [x1, y1, x2, y2] of shape [4] or [N, 4], got {list(boxes.shape)}")
    flat = boxes.reshape(-1, 4)
    bad = (flat[:, 2] < flat[:, 0]) | (flat[:, 3] < flat[:, 1])
    if np.any(bad):
        raise ValueError(f"{name}: expected x2 >= x1 and y2 >= y1, got {flat[bad][0].tolist()}")
    return boxes


def _iou_broadcast(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of boxes in broadcastable arrays ``[..., 4]``; 0 where the union has zero area."""
    width = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0.0, None)
    height = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0.0, None)
    inter = width * height
    area_a = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
    area_b = (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    union = area_a + area_b - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def iou(box_a: Any, box_b: Any) -> float | np.ndarray:
    """Intersection over union of axis-aligned boxes ``[x1, y1, x2, y2]`` (pixels, x2/y2 exclusive).

    Area is (x2 - x1) · (y2 - y1). Two ``[4]`` boxes give a float; ``[N, 4]`` and ``[M, 4]`` give
    the ``[N, M]`` matrix of all pairs (a ``[4]`` side counts as N or M = 1). Boxes whose union has
    zero area (two degenerate boxes) have IoU 0.
    """
    a, b = _as_boxes(box_a, "box_a"), _as_boxes(box_b, "box_b")
    single = a.ndim == 1 and b.ndim == 1
    result = _iou_broadcast(a.reshape(-1, 4)[:, None, :], b.reshape(-1, 4)[None, :, :])
    return float(result[0, 0]) if single else result


def accuracy_at_iou(pred_boxes: Any, gt_boxes: Any, threshold: float = 0.5) -> float:
    """Acc@threshold of Table 4.1: the fraction (0..1) of examples whose predicted box has an IoU with
    its ground-truth box greater than ``threshold`` (strictly, as §4.5.1 words it).

    Args:
        pred_boxes: ``[N, 4]`` predicted boxes \\hat r, one per example.
        gt_boxes: ``[N, 4]`` target boxes r*, paired with ``pred_boxes`` row by row.
        threshold: IoU threshold in 0..1 (0.5 and 0.9 in the paper).
    """
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold: expected a value in 0..1, got {threshold!r}")
    pred, gt = (
        _as_boxes(pred_boxes, "pred_boxes").reshape(-1, 4),
        _as_boxes(gt_boxes, "gt_boxes").reshape(-1, 4),
    )
    if pred.shape != gt.shape or pred.shape[0] == 0:
        raise ValueError(
            f"pred_boxes/gt_boxes: expected the same shape [N, 4] with N >= 1, got {list(pred.shape)} "
            f"and {list(gt.shape)}"
        )
    pairwise = _iou_broadcast(pred, gt)
    return float(np.mean(pairwise > threshold))
