"""The probes of frozen CLIP features: the linear probe against numpy references, zero-shot attributes."""

from __future__ import annotations

import numpy as np
import pytest

from ela.models.clip.probes import fit_softmax, linear_probe, zero_shot_attribute


def _clusters(n: int, classes: int, dim: int, seed: int, weights=None, spread: float = 4.0):
    """Gaussian clusters of unit variance whose means lie ``spread`` apart on random directions."""
    rng = np.random.default_rng(seed)
    means = rng.normal(size=(classes, dim))
    means *= spread / np.linalg.norm(means, axis=1, keepdims=True)
    y = rng.choice(classes, size=n, p=weights)
    return (means[y] + rng.normal(size=(n, dim))).astype(np.float32), y


MEANS_SEED = 3  # train and test share the cluster means; only the draws differ


def _split(n_train: int, n_test: int, classes: int, dim: int, weights=None):
    x, y = _clusters(n_train + n_test, classes, dim, MEANS_SEED, weights)
    return x[:n_train], y[:n_train], x[n_train:], y[n_train:]


def test_separable_clusters_are_probed_above_95_percent_and_majority_is_the_class_frequency():
    weights = [0.4, 0.15, 0.15, 0.15, 0.15]  # class 0 is the most frequent in train
    train_x, train_y, test_x, test_y = _split(2000, 1000, 5, 64, weights)
    out = linear_probe(train_x, train_y, test_x, test_y)
    assert out["acc"] > 0.95
    assert out["majority"] == pytest.approx(float((test_y == 0).mean()))  # scored on TEST
    assert 0.35 < out["majority"] < 0.45
    assert out["chance"] == pytest.approx(0.2)
    assert (out["n"], out["n_train"], out["n_classes"]) == (1000, 2000, 5)
    assert out["l2"] in (1e-4, 1e-3, 1e-2, 1e-1)


def test_random_labels_are_probed_near_chance():
    rng = np.random.default_rng(0)
    train_x, test_x = rng.normal(size=(2000, 64)), rng.normal(size=(1000, 64))
    train_y, test_y = rng.integers(0, 4, 2000), rng.integers(0, 4, 1000)
    out = linear_probe(train_x, train_y, test_x, test_y)
    assert out["chance"] == 0.25
    assert 0.19 < out["acc"] < 0.31  # 1000 test items: chance +- 4 standard errors


def test_the_probe_is_deterministic_under_a_seed_and_the_seed_draws_only_the_validation_split():
    train_x, train_y, test_x, test_y = _split(600, 300, 6, 32)
    a = linear_probe(train_x, train_y, test_x, test_y, seed=1)
    assert a == linear_probe(train_x, train_y, test_x, test_y, seed=1)
    one = linear_probe(train_x, train_y, test_x, test_y, l2=1e-2, seed=1)
    assert one == linear_probe(train_x, train_y, test_x, test_y, l2=1e-2, seed=2)  # no split, no randomness
    assert one["l2"] == 1e-2


def test_fit_softmax_reaches_the_minimum_a_numpy_gradient_descent_finds():
    x, y = _clusters(200, 3, 5, seed=4, spread=1.5)
    l2 = 1e-2
    w, b = fit_softmax(x, y, 3, l2)
    # reference: plain full-batch gradient descent on the same strongly convex objective, float64
    rw, rb = np.zeros((5, 3)), np.zeros(3)
    onehot = np.eye(3)[y]
    for _ in range(20000):
        logits = x @ rw + rb
        p = np.exp(logits - logits.max(axis=1, keepdims=True))
        p /= p.sum(axis=1, keepdims=True)
        rw -= 0.5 * (x.T @ (p - onehot) / len(x) + l2 * rw)
        rb -= 0.5 * (p - onehot).mean(axis=0)
    np.testing.assert_allclose(w, rw, atol=2e-3)
    np.testing.assert_allclose(b, rb, atol=2e-3)


def test_labels_of_any_kind_unseen_test_labels_and_a_single_training_class():
    x = np.array([[0.0], [0.1], [1.0], [1.1]])
    out = linear_probe(x, ["left", "left", "right", "right"], x, ["left", "left", "right", "front"])
    assert out["acc"] == 0.75  # "front" was never seen: wrong
    assert out["majority"] == 0.5  # the tie goes to the first sorted class, "left"
    single = linear_probe(x, [True] * 4, x[:2], [True, False])
    assert (single["acc"], single["majority"], single["chance"]) == (0.5, 0.5, 1.0)
    with pytest.raises(ValueError, match="train 4 features / 3 labels"):
        linear_probe(x, [1, 2, 3], x, [1, 2, 3, 4])
    with pytest.raises(ValueError, match="train features are 1-D, test 2-D"):
        linear_probe(x, [0, 0, 1, 1], np.zeros((2, 2)), [0, 1])


def test_zero_shot_attribute_chooses_among_the_prompts_of_each_images_own_group():
    e = np.eye(4, dtype=np.float32)
    # group 0's prompts are e0 (value 0) and e1 (value 1); group 1's are e2 and e3
    prompts = np.stack([[e[0], e[1]], [e[2], e[3]]])
    images = np.stack([e[1], e[2], e[3], 0.6 * e[0] + 0.8 * e[3]])
    groups = [0, 1, 1, 0]
    # the last image is nearer e3 (group 1), but only group 0's prompts count: value 0
    assert zero_shot_attribute(images, prompts, groups, [1, 0, 1, 0]) == 1.0
    assert zero_shot_attribute(images, prompts, groups, [0, 0, 1, 1]) == 0.5
    with pytest.raises(ValueError, match="prompt_emb"):
        zero_shot_attribute(images, prompts[0], groups, [0, 0, 0, 0])
