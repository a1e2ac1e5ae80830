"""Probes of frozen CLIP features: a linear probe (multinomial logistic regression) and zero-shot
attribute accuracy over per-item prompt sets. Pure torch / numpy; the figures every pretraining reports
(workers/clip/probes.py) and that ``ela probe-clip`` compares architectures by.

The linear probe follows CLIP's own protocol (Radford et al. 2021, §3.2): features are standardized
with the training set's statistics, an L2-regularized softmax regression is fitted full-batch with
L-BFGS, and the L2 strength is chosen on a seeded validation split of the training set, then refitted
on all of it. Zero init and full-batch L-BFGS are deterministic on CPU; the seed only draws that split.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

DEFAULT_L2 = (1e-4, 1e-3, 1e-2, 1e-1)  # the L2 strengths tried (weight decay on the weights, not the bias)


def fit_softmax(
    x: np.ndarray, y: np.ndarray, n_classes: int, l2: float, max_iter: int = 200
) -> tuple[np.ndarray, np.ndarray]:
    """Minimize ``mean cross-entropy(x W + b, y) + l2 / 2 * |W|^2`` from zero with full-batch L-BFGS.

    ``x`` [N, D] float, ``y`` [N] int in ``[0, n_classes)``; returns ``(W [D, C], b [C])`` float32.
    """
    xt = torch.as_tensor(np.ascontiguousarray(x), dtype=torch.float32)
    yt = torch.as_tensor(np.asarray(y), dtype=torch.long)
    w = torch.zeros(xt.shape[1], n_classes, requires_grad=True)
    b = torch.zeros(n_classes, requires_grad=True)
    optimizer = torch.optim.LBFGS(
        [w, b],
        lr=1.0,
        max_iter=max_iter,
        history_size=20,
        line_search_fn="strong_wolfe",
        tolerance_grad=1e-7,
        tolerance_change=1e-10,
    )

    def closure() -> torch.Tensor:
        optimizer.zero_grad()
        loss = F.cross_entropy(xt @ w + b, yt) + 0.5 * l2 * (w * w).sum()
        loss.backward()
        return loss

    threads = torch.get_num_threads()
    # one intra-op thread: these small products gain nothing from more and lose 10-80x on shared cores
    torch.set_num_threads(1)
    try:
        with torch.enable_grad():  # callers often run under torch.no_grad()
            optimizer.step(closure)
    finally:
        torch.set_num_threads(threads)
    return w.detach().numpy(), b.detach().numpy()


def linear_probe(
    train_x: np.ndarray,
    train_y: Sequence,
    test_x: np.ndarray,
    test_y: Sequence,
    l2: float | Sequence[float] = DEFAULT_L2,
    seed: int = 0,
    val_fraction: float = 0.2,
    max_iter: int = 200,
) -> dict:
    """Top-1 accuracy on ``test`` of a softmax regression fitted on frozen features ``train_x``.

    ``*_x``: [N, D] features; ``*_y``: [N] labels of any sortable kind (ints, strings, bools). A test
    label never seen in training counts as wrong. ``l2``: one strength, or several to choose from on a
    ``val_fraction`` split of the training set drawn with ``seed``. Returns ``acc``; ``majority``, the
    accuracy on test of always answering the most frequent TRAIN label; ``chance`` (1 / training
    classes); ``n`` (test items), ``n_train``, ``n_classes`` and the ``l2`` used.
    """
    train_x, test_x = _features("train_x", train_x), _features("test_x", test_x)
    train_y, test_y = np.asarray(list(train_y)), np.asarray(list(test_y))
    if len(train_x) != len(train_y) or len(test_x) != len(test_y) or not len(train_x) or not len(test_x):
        raise ValueError(
            f"linear_probe: train {len(train_x)} features / {len(train_y)} labels, test {len(test_x)} / "
            f"{len(test_y)}; want equal counts, at least one of each"
        )
    if train_x.shape[1] != test_x.shape[1]:
        raise ValueError(f"linear_probe: train features are {train_x.shape[1]}-D, test {test_x.shape[1]}-D")
    classes = sorted(set(train_y.tolist()))
    index = {c: i for i, c in enumerate(classes)}
    y_train = np.array([index[c] for c in train_y.tolist()])
    y_test = np.array([index.get(c, -1) for c in test_y.tolist()])
    counts = Counter(y_train.tolist())
    majority = max(counts, key=lambda c: (counts[c], -c))  # ties: the first class in sorted order
    out = {
        "majority": float((y_test == majority).mean()),
        "chance": 1.0 / len(classes),
        "n": len(test_x),
        "n_train": len(train_x),
        "n_classes": len(classes),
    }
    if len(classes) < 2:  # nothing to fit: the probe is the majority answer
        return {"acc": out["majority"], **out, "l2": 0.0}
    mean, std = train_x.mean(axis=0), train_x.std(axis=0) + 1e-6
    train_z, test_z = (train_x - mean) / std, (test_x - mean) / std
    strengths = [float(l2)] if np.isscalar(l2) else [float(s) for s in l2]
    best = strengths[0]
    if len(strengths) > 1:
        best = _choose_l2(train_z, y_train, len(classes), strengths, seed, val_fraction, max_iter)
    w, b = fit_softmax(train_z, y_train, len(classes), best, max_iter)
    predicted = np.argmax(test_z @ w + b, axis=1)
    return {"acc": float((predicted == y_test).mean()), **out, "l2": best}


def _choose_l2(
    x: np.ndarray,
    y: np.ndarray,
    n_classes: int,
    strengths: list[float],
    seed: int,
    fraction: float,
    max_iter: int,
) -> float:
    """The strength with the best accuracy on a seeded validation split (ties: the strongest)."""
    order = np.random.default_rng(seed).permutation(len(x))
    n_val = int(round(fraction * len(x)))
    if n_val < 1 or n_val >= len(x):
        return max(strengths)
    val, fit = order[:n_val], order[n_val:]
    scores = []
    for strength in strengths:
        w, b = fit_softmax(x[fit], y[fit], n_classes, strength, max_iter)
        scores.append((float((np.argmax(x[val] @ w + b, axis=1) == y[val]).mean()), strength))
    return max(scores)[1]


def _features(name: str, x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float32)
    if x.ndim != 2:
        raise ValueError(f"linear_probe: {name} must be [N, D] features, got shape {x.shape}")
    return x


def zero_shot_attribute(
    image_emb: np.ndarray, prompt_emb: np.ndarray, groups: Sequence[int], labels: Sequence[int]
) -> float:
    """Top-1 accuracy of choosing each image's attribute among the prompts of its own group.

    ``image_emb`` [N, D] and ``prompt_emb`` [G, K, D] are L2-normalized; ``prompt_emb[g, k]`` is the
    prompt of attribute value k for group g (e.g. "a photo of a {colour k} {noun g}"); ``groups`` [N]
    names each image's group (its true noun) and ``labels`` [N] its true value k. Returns a fraction.
    """
    image_emb, prompt_emb = np.asarray(image_emb), np.asarray(prompt_emb)
    groups, labels = np.asarray(groups, dtype=np.int64), np.asarray(labels, dtype=np.int64)
    if prompt_emb.ndim != 3 or image_emb.ndim != 2 or prompt_emb.shape[2] != image_emb.shape[1]:
        raise ValueError(
            f"zero_shot_attribute: image_emb {image_emb.shape} must be [N, D] and prompt_emb "
            f"{prompt_emb.shape} [G, K, D]"
        )
    if not len(image_emb) or len(groups) != len(image_emb) or len(labels) != len(image_emb):
        raise ValueError(
            f"zero_shot_attribute: {len(image_emb)} images, {len(groups)} groups, {len(labels)} labels; "
            "want equal counts, at least one"
        )
    scores = np.einsum("nd,nkd->nk", image_emb, prompt_emb[groups])
    return float((np.argmax(scores, axis=1) == labels).mean())
