"""IIR: the Gaussian fit, exact log densities (against scipy), Ledoit-Wolf (against sklearn), top-M."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal
from sklearn.covariance import ledoit_wolf

from ela.models.gst.iir import (
    GaussianModel,
    IIRConfig,
    fit_gaussian,
    log_density,
    select_in_domain,
    select_in_domain_with_scores,
)


def _correlated(n: int, d: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    mixing = rng.normal(size=(d, d))
    return rng.normal(size=(n, d)) @ mixing + rng.normal(size=d)


def test_fit_is_the_mle_and_log_density_matches_scipy():
    x = _correlated(300, 6, seed=0)
    model = fit_gaussian(x)
    assert model.shrinkage == 0.0  # non-singular: the sample covariance itself
    np.testing.assert_allclose(model.mean.numpy(), x.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(model.covariance.numpy(), np.cov(x.T, bias=True), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(model.precision.numpy() @ model.covariance.numpy(), np.eye(6), atol=1e-9)
    queries = _correlated(40, 6, seed=1)
    expected = multivariate_normal(x.mean(axis=0), np.cov(x.T, bias=True)).logpdf(queries)
    got = log_density(model, queries, chunk_size=7)  # several chunks
    assert isinstance(got, np.ndarray) and got.shape == (40,)
    np.testing.assert_allclose(got, expected, rtol=1e-10)


def test_tensor_in_tensor_out():
    x = torch.tensor(_correlated(100, 4, seed=2), dtype=torch.float32)
    model = fit_gaussian(x)
    scores = log_density(model, x)
    assert torch.is_tensor(scores) and scores.dtype == torch.float64 and scores.shape == (100,)
    idx, top = select_in_domain_with_scores(model, x, 5)
    assert torch.is_tensor(idx) and idx.dtype == torch.int64
    torch.testing.assert_close(top, scores[idx])


def test_singular_covariance_uses_ledoit_wolf_like_sklearn():
    x = _correlated(12, 30, seed=3)  # N < D: the sample covariance is singular
    model = fit_gaussian(x)
    expected_cov, expected_s = ledoit_wolf(x)
    assert 0.0 < model.shrinkage <= 1.0
    assert model.shrinkage == pytest.approx(expected_s, rel=1e-9)
    np.testing.assert_allclose(model.covariance.numpy(), expected_cov, rtol=1e-8, atol=1e-12)
    queries = _correlated(5, 30, seed=4)
    np.testing.assert_allclose(
        log_density(model, queries),
        multivariate_normal(x.mean(axis=0), expected_cov).logpdf(queries),
        rtol=1e-8,
    )


def test_rank_deficient_features_with_many_rows_are_detected():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(200, 3)) @ rng.normal(size=(3, 8))  # N > D, but rank 3
    model = fit_gaussian(x)
    assert model.shrinkage > 0.0
    assert np.all(np.isfinite(log_density(model, x)))


def test_fixed_and_forced_shrinkage():
    x = _correlated(50, 5, seed=6)
    forced = fit_gaussian(x, IIRConfig(shrinkage="ledoit_wolf"))
    assert forced.shrinkage == pytest.approx(ledoit_wolf(x)[1], rel=1e-9)
    fixed = fit_gaussian(x, IIRConfig(shrinkage=1.0))
    cov = np.cov(x.T, bias=True)
    np.testing.assert_allclose(fixed.covariance.numpy(), np.trace(cov) / 5 * np.eye(5), atol=1e-10)


def test_select_in_domain_keeps_the_in_domain_images():
    rng = np.random.default_rng(7)
    gold = rng.normal(size=(500, 8))
    in_domain = rng.normal(size=(30, 8))
    out_of_domain = rng.normal(size=(30, 8)) + 6.0
    pool = np.empty((60, 8))
    pool[0::2], pool[1::2] = in_domain, out_of_domain  # in-domain rows at even indices
    model = fit_gaussian(gold)
    picked = select_in_domain(model, pool, 30)
    assert sorted(picked.tolist()) == list(range(0, 60, 2))
    idx, scores = select_in_domain_with_scores(model, pool, 30)
    assert np.all(np.diff(scores) <= 0)
    np.testing.assert_array_equal(scores, log_density(model, pool)[idx])


def test_ties_keep_the_lower_index_first():
    model = fit_gaussian(_correlated(100, 3, seed=8))
    row = np.array([[0.1, 0.2, 0.3]])
    pool = np.vstack([row + 50, row, row, row + 50])
    assert select_in_domain(model, pool, 2).tolist() == [1, 2]


def test_state_dict_round_trip(tmp_path):
    model = fit_gaussian(_correlated(40, 3, seed=9))
    torch.save(model.state_dict(), tmp_path / "iir.pt")
    loaded = GaussianModel.from_state_dict(torch.load(tmp_path / "iir.pt", weights_only=True))
    x = _correlated(10, 3, seed=10)
    np.testing.assert_array_equal(log_density(loaded, x), log_density(model, x))


def test_errors_name_the_problem():
    model = fit_gaussian(_correlated(40, 3, seed=11))
    with pytest.raises(ValueError, match="expected D = 3 columns"):
        log_density(model, np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"m: expected 0 <= m <= 2"):
        select_in_domain(model, np.zeros((2, 3)), 3)
    with pytest.raises(ValueError, match="at least 2 rows"):
        fit_gaussian(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="all 5 rows are identical"):
        fit_gaussian(np.ones((5, 3)))
    with pytest.raises(ValueError, match="row 1 has NaN"):
        fit_gaussian(np.array([[0.0, 1.0], [np.nan, 0.0], [1.0, 1.0]]))
    with pytest.raises(ValueError, match="not positive definite"):
        fit_gaussian(_correlated(3, 6, seed=12), IIRConfig(shrinkage="none"))
    with pytest.raises(ValueError, match="IIRConfig.shrinkage"):
        fit_gaussian(_correlated(10, 2, seed=13), IIRConfig(shrinkage="oas"))


def test_two_rows_still_give_a_usable_model():
    model = fit_gaussian(np.array([[1.0, 2.0, 3.0], [-1.0, -2.0, -3.0]]))  # Ledoit-Wolf gives s = 0 here
    assert model.shrinkage > 0.0
    scores = log_density(model, np.array([[0.5, 1.0, 1.5], [3.0, -1.0, 0.0]]))
    assert np.all(np.isfinite(scores)) and scores[0] > scores[1]  # on the line beats off the line
