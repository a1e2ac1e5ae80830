"""VisDial metrics, NDCG, IoU and Acc@IoU on hand-computed cases and against reference loops."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ela.models.metrics import accuracy_at_iou, gt_ranks, iou, ndcg, ndcg_per_round, sparse_metrics


def test_sparse_metrics_hand_computed():
    scores = np.stack([-np.arange(100.0), np.arange(100.0)])  # row 0: option 0 best; row 1: option 99 best
    gt = np.array([3, 0])  # ranks 4 and 100
    m = sparse_metrics(scores, gt)
    assert m == pytest.approx(
        {"r@1": 0.0, "r@5": 0.5, "r@10": 0.5, "mrr": (1 / 4 + 1 / 100) / 2, "mean": 52.0}
    )
    assert m["mrr"] == pytest.approx(0.13)


def test_sparse_metrics_perfect_and_torch_input():
    scores = torch.zeros(3, 100)
    gt = torch.tensor([5, 50, 99])
    scores[torch.arange(3), gt] = 1.0
    assert sparse_metrics(scores, gt) == {"r@1": 1.0, "r@5": 1.0, "r@10": 1.0, "mrr": 1.0, "mean": 1.0}


def test_ties_stable_and_pessimistic():
    flat = np.zeros((1, 100))
    assert gt_ranks(flat, [7]).tolist() == [8]  # stable: options 0..6 come first
    assert gt_ranks(flat, [7], ties="pessimistic").tolist() == [100]
    scores = np.zeros((1, 100))
    scores[0, [2, 9, 40]] = 5.0  # the ground truth 9 ties with options 2 and 40 at the top
    assert gt_ranks(scores, [9]).tolist() == [2]
    assert gt_ranks(scores, [9], ties="pessimistic").tolist() == [3]
    assert sparse_metrics(scores, [9], ties="pessimistic")["mrr"] == pytest.approx(1 / 3)


def test_stable_ranks_match_a_stable_descending_sort():
    rng = np.random.default_rng(0)
    scores = rng.integers(0, 5, size=(50, 100)).astype(float)  # many ties
    gt = rng.integers(0, 100, size=50)
    order = np.argsort(-scores, axis=1, kind="stable")
    expected = [int(np.nonzero(order[i] == gt[i])[0][0]) + 1 for i in range(50)]
    assert gt_ranks(scores, gt).tolist() == expected


def test_sparse_metrics_errors():
    with pytest.raises(ValueError, match="gt_index: expected integers in 0..99"):
        sparse_metrics(np.zeros((1, 100)), [100])
    with pytest.raises(ValueError, match=r"gt_index: expected shape \[2\]"):
        sparse_metrics(np.zeros((2, 100)), [1])
    with pytest.raises(ValueError, match="scores: expected finite"):
        sparse_metrics(np.full((1, 100), np.nan), [0])
    with pytest.raises(ValueError, match="ties"):
        sparse_metrics(np.zeros((1, 100)), [0], ties="optimistic")


def test_ndcg_hand_computed_small():
    relevance = np.array([[1.0, 0.5, 0.0, 0.0]])
    scores = np.array([[0.8, 0.9, 0.1, 0.0]])  # ranked: option 1, option 0, ...; k = 2
    dcg = 0.5 / math.log2(2) + 1.0 / math.log2(3)
    ideal = 1.0 / math.log2(2) + 0.5 / math.log2(3)
    assert ndcg(scores, relevance) == pytest.approx(dcg / ideal)
    assert ndcg(scores, relevance) == pytest.approx(0.859719, abs=1e-6)
    assert ndcg(np.array([[0.9, 0.8, 0.1, 0.0]]), relevance) == pytest.approx(1.0)


def test_ndcg_only_counts_the_top_k():
    relevance = np.array([[1.0, 0.0, 0.0, 0.0]])  # k = 1
    assert ndcg(np.array([[0.5, 0.0, 0.0, 0.9]]), relevance) == 0.0  # the relevant one is second: cut off
    two = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0]])
    per_round = ndcg_per_round(np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0.5]]), two)
    assert per_round.tolist() == [1.0, 1.0]


def _official_visdial_ndcg(scores: torch.Tensor, relevance: torch.Tensor) -> float:
    """The VisDial challenge evaluation's NDCG, written as its per-row loop."""
    values = []
    for s, rel in zip(scores, relevance, strict=True):
        k = int((rel != 0).sum())
        rankings = torch.tensor(np.argsort(-s.numpy(), kind="stable"))[:k]
        best = torch.sort(rel, descending=True).indices[:k]
        discounts = torch.log2(torch.arange(k, dtype=torch.float64) + 2)
        values.append(float((rel[rankings] / discounts).sum() / (rel[best] / discounts).sum()))
    return float(np.mean(values))


def test_ndcg_matches_the_official_loop_on_visdial_shapes():
    rng = np.random.default_rng(1)
    relevance = rng.choice([0.0, 0.0, 0.0, 0.5, 1.0], size=(20, 100))
    relevance[:, 0] = 1.0  # every row has a relevant option
    scores = rng.normal(size=(20, 100))
    expected = _official_visdial_ndcg(torch.tensor(scores), torch.tensor(relevance))
    assert ndcg(torch.tensor(scores), relevance) == pytest.approx(expected, rel=1e-12)


def test_ndcg_errors():
    with pytest.raises(ValueError, match="row 1 has no option of nonzero relevance"):
        ndcg(np.zeros((2, 100)), np.vstack([np.ones(100), np.zeros(100)]))
    with pytest.raises(ValueError, match="relevance: expected shape"):
        ndcg(np.zeros((2, 100)), np.ones((2, 99)))


def test_iou_hand_computed():
    assert iou([0, 0, 2, 2], [1, 1, 3, 3]) == pytest.approx(1 / 7)
    assert iou([0, 0, 2, 2], [0, 0, 2, 2]) == 1.0
    assert iou([0, 0, 1, 1], [1, 0, 2, 1]) == 0.0  # sharing an edge only
    assert iou([0, 0, 10, 10], [5, 5, 20, 20]) == pytest.approx(25 / (100 + 225 - 25))
    assert iou([3, 3, 3, 3], [3, 3, 3, 3]) == 0.0  # zero-area union


def test_iou_batched():
    a = np.array([[0, 0, 2, 2], [10, 10, 12, 12]])
    b = torch.tensor([[1.0, 1, 3, 3], [0, 0, 2, 2], [10, 10, 11, 11]])
    m = iou(a, b)
    assert m.shape == (2, 3)
    np.testing.assert_allclose(m, [[1 / 7, 1.0, 0.0], [0.0, 0.0, 0.25]])
    assert iou(a[0], b).shape == (1, 3)


def test_iou_rejects_bad_boxes():
    with pytest.raises(
        ValueError, match=r"box_a: expected x2 >= x1 and y2 >= y1, got \[2.0, 0.0, 1.0, 1.0\]"
    ):
        iou([2, 0, 1, 1], [0, 0, 1, 1])
    with pytest.raises(ValueError, match="box_b: expected"):
        iou([0, 0, 1, 1], [0, 0, 1])


def test_accuracy_at_iou():
    gt = np.array([[0, 0, 10, 10]] * 4)
    pred = np.array(
        [
            [0, 0, 10, 10],  # IoU 1
            [0, 0, 10, 9.5],  # IoU 0.95
            [0, 0, 10, 5],  # IoU exactly 0.5: not greater, so a miss at 0.5
            [20, 20, 30, 30],  # IoU 0
        ]
    )
    assert accuracy_at_iou(pred, gt, 0.5) == 0.5
    assert accuracy_at_iou(pred, gt, 0.9) == 0.5
    assert accuracy_at_iou(pred, gt, 0.49) == 0.75
    with pytest.raises(ValueError, match="the same shape"):
        accuracy_at_iou(pred[:2], gt)
    with pytest.raises(ValueError, match="threshold"):
        accuracy_at_iou(pred, gt, 1.5)
