"""The statistics module against scipy.stats on fixed-seed fixtures, the verdicts on constructed cases."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from ela.models.stats import (
    Finding,
    Interval,
    bootstrap_ci,
    compare,
    compare_seeds,
    compare_unpaired,
    hierarchical_bootstrap,
    mcnemar_exact,
    mean_of_seeds,
    paired_bootstrap,
    paired_permutation_test,
    sign_test,
    unpaired_bootstrap,
    unpaired_permutation_test,
    verdict,
    wilson_interval,
)

# Monte Carlo tolerance on interval ends: over 20 seeds both implementations' ends vary by a standard
# deviation of about 0.007 here (the interval is about 0.55 wide), so 0.03 is over 4 of them.
ENDS_ATOL = 0.03


def mean_diff(x, y, axis=-1):
    return np.mean(x - y, axis=axis)


def diff_of_means(x, y, axis=-1):
    return np.mean(x, axis=axis) - np.mean(y, axis=axis)


@pytest.fixture
def skewed() -> np.ndarray:
    return np.random.default_rng(7).exponential(size=40)  # skewed, so BCa and percentile differ


@pytest.fixture
def arms() -> tuple[np.ndarray, np.ndarray]:
    gen = np.random.default_rng(11)
    b = gen.normal(0.5, 0.2, size=50)
    return b + gen.normal(0.05, 0.2, size=50), b


@pytest.mark.parametrize("method", ["percentile", "bca"])
def test_bootstrap_ci_matches_scipy(skewed, method):
    ref = stats.bootstrap((skewed,), np.mean, method=method, n_resamples=10_000, rng=np.random.default_rng(0))
    point, low, high = bootstrap_ci(skewed, method=method, seed=0)
    assert point == pytest.approx(skewed.mean())
    assert low == pytest.approx(ref.confidence_interval.low, abs=ENDS_ATOL)
    assert high == pytest.approx(ref.confidence_interval.high, abs=ENDS_ATOL)
    assert low < point < high


def test_bca_of_a_median_matches_scipy(skewed):
    # a statistic other than the mean takes the general (O(n**2)) jackknife path
    ref = stats.bootstrap((skewed,), np.median, n_resamples=5_000, rng=np.random.default_rng(1))
    _, low, high = bootstrap_ci(skewed, np.median, n_resamples=5_000, seed=1)
    assert (low, high) == pytest.approx(tuple(ref.confidence_interval), abs=0.06)


def test_bootstrap_ci_is_seeded_and_degenerate_inputs_collapse(skewed):
    assert bootstrap_ci(skewed, seed=3) == bootstrap_ci(skewed, seed=3)
    assert bootstrap_ci(skewed, seed=3) != bootstrap_ci(skewed, seed=4)
    assert bootstrap_ci([0.7] * 9) == Interval(0.7, 0.7, 0.7)
    assert bootstrap_ci([2.0]) == Interval(2.0, 2.0, 2.0)


def test_paired_bootstrap_matches_scipy(arms):
    a, b = arms
    ref = stats.bootstrap((a, b), mean_diff, paired=True, n_resamples=10_000, rng=np.random.default_rng(0))
    point, low, high = paired_bootstrap(a, b, seed=0)
    assert point == pytest.approx(a.mean() - b.mean())
    # the paired interval is about 0.11 wide here, its ends' Monte Carlo spread about 0.002
    assert (low, high) == pytest.approx(tuple(ref.confidence_interval), abs=0.01)


def scipy_paired_p(a, b, n_resamples, seed=0):
    return stats.permutation_test(
        (a, b), mean_diff, permutation_type="samples", n_resamples=n_resamples, vectorized=True,
        rng=np.random.default_rng(seed),
    ).pvalue  # fmt: skip


def test_permutation_test_exact_equals_scipy():
    gen = np.random.default_rng(5)
    a, b = gen.normal(0.3, 1.0, size=12), gen.normal(0.0, 1.0, size=12)
    result = paired_permutation_test(a, b)
    assert result.exact
    assert result.effect == pytest.approx(np.mean(a - b))
    assert result.p_value == scipy_paired_p(a, b, np.inf)
    # binary outcomes: many tied differences, and zero differences that flip to themselves
    a, b = gen.integers(0, 2, size=14), gen.integers(0, 2, size=14)
    assert paired_permutation_test(a, b).p_value == scipy_paired_p(a, b, np.inf)
    assert paired_permutation_test(a, a).p_value == 1.0


def test_permutation_test_monte_carlo_matches_scipy():
    gen = np.random.default_rng(12)
    b = gen.normal(0.5, 0.2, size=50)
    a = b + gen.normal(0.03, 0.2, size=50)
    result = paired_permutation_test(a, b, n_resamples=20_000, seed=0)
    assert not result.exact
    ref = scipy_paired_p(a, b, 20_000)
    assert 0.02 < ref < 0.5  # a p-value away from the edges, where Monte Carlo error is largest
    assert result.p_value == pytest.approx(ref, abs=0.015)  # Monte Carlo sd about 0.003 each


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mcnemar_equals_binomtest(seed):
    gen = np.random.default_rng(seed)
    a, b = gen.random(30) < 0.7, gen.random(30) < 0.4
    result = mcnemar_exact(a, b)
    assert result.wins == np.sum(a & ~b) and result.losses == np.sum(~a & b)
    assert result.ties == np.sum(a == b)
    assert result.p_value == stats.binomtest(result.wins, result.wins + result.losses).pvalue


@pytest.mark.parametrize(("k", "n"), [(0, 20), (1, 20), (7, 20), (20, 20), (3, 160)])
def test_wilson_interval_equals_scipy(k, n):
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    got = wilson_interval(k, n)
    assert got.point == k / n
    assert got.low == pytest.approx(ci.low, abs=1e-12) and got.high == pytest.approx(ci.high, abs=1e-12)
    assert got.low <= got.point <= got.high and got.high > got.low  # a width at 0 and n too
    with pytest.raises(ValueError, match="21 of 20"):
        wilson_interval(21, 20)


def test_sign_test_equals_binomtest():
    gen = np.random.default_rng(3)
    a, b = gen.normal(0.2, 1.0, size=31).round(1), gen.normal(0.0, 1.0, size=31).round(1)
    result = sign_test(a, b)
    assert result.wins + result.losses + result.ties == 31
    assert result.p_value == stats.binomtest(result.wins, result.wins + result.losses).pvalue
    assert sign_test([1, 1], [1, 1]) == (0, 0, 2, 1.0)
    assert sign_test([1, 1, 1], [0, 0, 0]).p_value == 0.25
    # beyond 2**53 scipy's float sums may round differently; ours is correctly rounded
    big = sign_test(np.r_[np.ones(120), np.zeros(180)], np.r_[np.zeros(120), np.ones(180)])
    assert big.p_value == pytest.approx(stats.binomtest(120, 300).pvalue, rel=1e-12)


def test_hierarchical_bootstrap_with_one_seed_is_the_unit_bootstrap(skewed):
    ref = stats.bootstrap(
        (skewed,), np.mean, method="percentile", n_resamples=10_000, rng=np.random.default_rng(0)
    )
    point, low, high = hierarchical_bootstrap([skewed], seed=0)
    assert point == pytest.approx(skewed.mean())
    assert (low, high) == pytest.approx(tuple(ref.confidence_interval), abs=ENDS_ATOL)


def test_hierarchical_bootstrap_carries_the_seed_spread():
    gen = np.random.default_rng(2)
    per_seed = [offset + gen.normal(0.0, 0.01, size=n) for offset, n in [(0.0, 30), (1.0, 50), (2.0, 40)]]
    point, low, high = hierarchical_bootstrap(per_seed, seed=0)
    assert point == pytest.approx(np.mean([s.mean() for s in per_seed]))  # each seed weighs the same
    pooled = bootstrap_ci(np.concatenate(per_seed), method="percentile")
    # three seeds 1.0 apart: the interval spans them, the units' bootstrap alone is 5 times narrower
    assert high - low > 1.5 > 5 * (pooled.high - pooled.low)
    # with no unit noise it is the bootstrap of the seed means
    seed_means = np.array([0.1, 0.4, 0.3, 0.9, 0.5])
    ref = stats.bootstrap(
        (seed_means,), np.mean, method="percentile", n_resamples=10_000, rng=np.random.default_rng(0)
    )
    _, low, high = hierarchical_bootstrap([np.full(7, m) for m in seed_means], seed=0)
    assert (low, high) == pytest.approx(tuple(ref.confidence_interval), abs=0.02)


def test_mean_of_seeds_matches_student_t():
    values = np.array([0.31, 0.35, 0.29, 0.40])
    low, high = stats.t.interval(0.95, 3, loc=values.mean(), scale=stats.sem(values))
    assert mean_of_seeds(values) == pytest.approx((values.mean(), low, high), rel=1e-12)


def test_verdicts_on_constructed_intervals():
    assert verdict(0.1, 0.3, +1) == "reproduced"
    assert verdict(0.1, 0.3, -1) == "contradicted"
    assert verdict(-0.3, -0.1, -1) == "reproduced"
    assert verdict(-0.3, -0.1, +1) == "contradicted"
    assert verdict(-0.1, 0.3, +1) == verdict(0.0, 0.3, +1) == verdict(0.0, 0.0, -1) == "inconclusive"
    # a side needs the test too: an interval that excludes 0 with p above 1 - confidence is not enough
    assert verdict(0.1, 0.3, +1, p_value=0.03) == "reproduced"
    assert verdict(0.1, 0.3, +1, p_value=0.077) == verdict(-0.3, -0.1, +1, p_value=0.2) == "inconclusive"
    assert verdict(0.1, 0.3, +1, p_value=0.08, confidence=0.9) == "reproduced"


def test_a_few_paired_binary_units_cannot_reproduce_on_the_bootstrap_alone():
    # 4 discordant pairs all for a: the bootstrap interval excludes 0, the exact McNemar p is 0.125
    a = np.r_[np.ones(4), np.ones(6), np.zeros(6)].astype(bool)
    b = np.r_[np.zeros(4), np.ones(6), np.zeros(6)].astype(bool)
    finding = compare(a, b, +1, test="mcnemar")
    assert finding.low > 0 and finding.p_value == pytest.approx(0.125)
    assert finding.verdict == "inconclusive"


def test_compare_gives_the_verdict_the_data_supports():
    gen = np.random.default_rng(4)
    b = gen.random(200)
    positive = compare(b + 0.1 + gen.normal(0, 0.05, 200), b, +1)
    assert positive.verdict == "reproduced" and positive.effect == pytest.approx(0.1, abs=0.01)
    assert positive.low > 0 and positive.p_value < 1e-3 and positive.n == 200
    assert compare(b + 0.1 + gen.normal(0, 0.05, 200), b, -1).verdict == "contradicted"
    negative = compare(b - 0.1 + gen.normal(0, 0.05, 200), b, +1)
    assert negative.verdict == "contradicted" and negative.high < 0
    noise = compare(b + gen.normal(0, 0.05, 200), b, +1)
    assert noise.verdict == "inconclusive" and noise.low < 0 < noise.high and noise.p_value > 0.05
    success_a, success_b = gen.random(300) < 0.8, gen.random(300) < 0.5
    binary = compare(success_a, success_b, +1, test="mcnemar")
    assert binary.verdict == "reproduced"
    assert binary.p_value == mcnemar_exact(success_a, success_b).p_value


def test_compare_seeds_pools_the_seeds():
    gen = np.random.default_rng(6)
    b = [gen.random(60) for _ in range(3)]
    a = [x + 0.2 + gen.normal(0, 0.05, 60) for x in b]
    finding = compare_seeds(a, b, +1)
    assert finding.verdict == "reproduced" and finding.seeds == 3 and finding.n == 180
    assert finding.effect == pytest.approx(np.mean([np.mean(x - y) for x, y in zip(a, b, strict=True)]))
    assert finding.p_value == 2 / 10_001  # no replicate reaches 0: the smallest bootstrap p
    noise = compare_seeds([x + gen.normal(0, 0.05, 60) for x in b], b, -1)
    assert noise.verdict == "inconclusive" and noise.p_value > 0.05


def test_unpaired_bootstrap_matches_scipy():
    gen = np.random.default_rng(21)
    a, b = (gen.random(120) < 0.6) * 1.0, (gen.random(70) < 0.4) * 1.0  # two proportions, two sizes
    ref = stats.bootstrap((a, b), diff_of_means, method="percentile", n_resamples=10_000, vectorized=True,
                          rng=np.random.default_rng(0))  # fmt: skip
    point, low, high = unpaired_bootstrap(a, b, seed=0)
    assert point == pytest.approx(a.mean() - b.mean())
    # the interval is about 0.29 wide, its ends' Monte Carlo spread about 0.004
    assert (low, high) == pytest.approx(tuple(ref.confidence_interval), abs=0.015)
    assert unpaired_bootstrap(a, b, seed=0) == unpaired_bootstrap(a, b, seed=0)
    assert unpaired_bootstrap([1.0, 1.0], [0.0]) == Interval(1.0, 1.0, 1.0)


def test_unpaired_permutation_test_matches_scipy():
    gen = np.random.default_rng(10)
    a, b = gen.normal(0.4, 1.0, size=60), gen.normal(0.0, 1.0, size=45)
    result = unpaired_permutation_test(a, b, n_resamples=20_000, seed=0)
    ref = stats.permutation_test((a, b), diff_of_means, permutation_type="independent", n_resamples=20_000,
                                 vectorized=True, rng=np.random.default_rng(0)).pvalue  # fmt: skip
    assert 0.02 < ref < 0.5 and not result.exact
    assert result.effect == pytest.approx(a.mean() - b.mean())
    assert result.p_value == pytest.approx(ref, abs=0.015)
    assert unpaired_permutation_test([1.0, 2.0], [1.0, 2.0], n_resamples=99).p_value == 1.0


def test_compare_unpaired_gives_the_verdict_the_data_supports():
    kept, dropped = np.r_[np.ones(80), np.zeros(20)], np.r_[np.ones(30), np.zeros(50)]
    finding = compare_unpaired(kept, dropped, +1)
    assert finding.verdict == "reproduced" and finding.n == 180 and finding.p_value < 0.01
    assert finding.effect == pytest.approx(0.8 - 30 / 80)
    assert compare_unpaired(dropped, kept, +1).verdict == "contradicted"
    assert compare_unpaired(kept, kept[::-1], +1).verdict == "inconclusive"


def test_finding_to_dict_is_json_ready():
    finding = Finding(0.1, 0.05, 0.15, 0.001, 200, 1, "reproduced")
    row = finding.to_dict()
    assert row == {
        "effect": 0.1, "low": 0.05, "high": 0.15, "p_value": 0.001, "n": 200, "direction": 1,
        "verdict": "reproduced", "confidence": 0.95, "seeds": 1,
    }  # fmt: skip
    assert json.loads(json.dumps(row)) == row
    assert isinstance(compare([1.0, 2.0, 3.0], [0.0, 1.0, 2.5], +1).to_dict()["effect"], float)
    numpy_row = Finding(np.float64(0.1), 0.0, 0.2, 0.5, np.int64(3), 1, "inconclusive").to_dict()
    assert type(numpy_row["effect"]) is float and type(numpy_row["n"]) is int


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: paired_bootstrap([1.0, 2.0], [1.0]),
            r"^b: expected the same number of units as a \(2\), got 1",
        ),
        (lambda: compare([1.0, 2.0], [1.0, 2.0, 3.0], +1), r"^b: expected the same number of units"),
        (lambda: paired_permutation_test([], []), r"^a: expected a non-empty 1-D array"),
        (lambda: bootstrap_ci([]), r"^values: expected a non-empty 1-D array"),
        (lambda: bootstrap_ci([[1.0, 2.0]]), r"^values: expected a non-empty 1-D array .* shape \(1, 2\)"),
        (lambda: bootstrap_ci([1.0, float("nan")]), r"^values: expected finite values"),
        (lambda: bootstrap_ci([1.0, 2.0], method="basic"), r"^method: expected one of"),
        (lambda: bootstrap_ci([1.0, 2.0], confidence=95), r"^confidence: expected a level in \(0, 1\)"),
        (lambda: sign_test([1.0], []), r"^b: expected a non-empty 1-D array"),
        (
            lambda: mcnemar_exact([1, 0, 2], [1, 0, 1]),
            r"^a: expected binary outcomes \(0/1 or bool\), got 2.0 at unit 2$",
        ),
        (lambda: compare([1.0], [0.0], 0), r"^direction: expected \+1 \(a > b\) or -1"),
        (lambda: compare([1.0], [0.0], 1, test="t"), r"^test: expected one of"),
        (lambda: hierarchical_bootstrap([]), r"^per_seed: expected one array .* got none"),
        (lambda: hierarchical_bootstrap([[1.0], []]), r"^per_seed\[1\]: expected a non-empty 1-D array"),
        (lambda: mean_of_seeds([0.3]), r"^seed_values: expected at least 2 seeds"),
        (
            lambda: compare_seeds([[1.0]], [[1.0], [2.0]], 1),
            r"^b_per_seed: expected as many seeds as a_per_seed",
        ),
        (
            lambda: compare_seeds([[1.0, 2.0]], [[1.0]], 1),
            r"^b_per_seed\[0\]: expected the same number of units",
        ),
    ],
)
def test_input_errors_name_the_argument(call, message):
    with pytest.raises(ValueError, match=message):
        call()
