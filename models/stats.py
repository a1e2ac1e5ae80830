"""Statistics for the findings reports: intervals, paired tests and pooling over training seeds.

An *evaluation unit* is one thing a metric is measured on: a dialog round (GST), a record (PROGrasp),
a trial (CLIP-RT). Each function takes one number per unit (the unit's NDCG, 1/0 success, ...), and
two *arms* (e.g. student and teacher) are *paired* when element i of both arrays is measured on the
same unit i. The paired functions work on the differences ``a - b``, so a positive effect means arm
``a`` scored higher.

- ``bootstrap_ci``: the interval of a statistic (default the mean) over units, percentile or BCa.
- ``wilson_interval``: the interval of a success rate from its count (a chart's error bars).
- ``paired_bootstrap``: the interval of the mean difference of two paired arms.
- ``paired_permutation_test``: the sign-flip test of a zero mean difference (exact for small n).
- ``sign_test`` / ``mcnemar_exact``: exact binomial tests on the wins and losses of paired outcomes.
- ``hierarchical_bootstrap`` / ``mean_of_seeds``: intervals pooled over training seeds.
- ``compare`` / ``compare_seeds``: one directional claim tested, as a ``Finding`` with a verdict.
- ``unpaired_bootstrap`` / ``unpaired_permutation_test`` / ``compare_unpaired``: the same for two
  *independent* samples (different units, e.g. the silver answers a filter kept and those it dropped).

Every random function takes a ``seed``; the same seed gives the same interval and p-value. Inputs
are anything ``np.asarray`` reads (torch tensors too); an empty, non-1-D or non-finite array, or
paired arrays of different lengths, raise ``ValueError`` naming the argument.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from math import comb
from typing import Any, NamedTuple

import numpy as np
from scipy.special import ndtr, ndtri
from scipy.stats import t as student_t

from ela.models.metrics import _as_numpy

CONFIDENCE = 0.95  # the level of every interval in the findings reports
METHODS = ("percentile", "bca")
TESTS = ("permutation", "sign", "mcnemar")
VERDICTS = ("reproduced", "contradicted", "inconclusive")
_BATCH = 2_000_000  # floats drawn per chunk of resamples: bounds memory at about 16 MB
_TIE = 100 * np.finfo(np.float64).eps  # relative slack so that sums equal in exact arithmetic tie

Statistic = Callable[..., Any]  # statistic(values, axis=-1) -> values reduced along axis, like np.mean


class Interval(NamedTuple):
    """A point estimate and its confidence interval, in the unit of the metric."""

    point: float
    low: float
    high: float


class PermutationResult(NamedTuple):
    """The paired permutation test: the observed mean difference and its two-sided p-value."""

    effect: float
    p_value: float
    exact: bool  # True: all 2**n sign flips enumerated; False: Monte Carlo


class SignTestResult(NamedTuple):
    """An exact sign test: units where ``a`` beat ``b``, where it lost, ties, and the two-sided p."""

    wins: int
    losses: int
    ties: int
    p_value: float


def _units(values: Any, name: str) -> np.ndarray:
    """A non-empty 1-D float64 array of finite per-unit values, or ValueError naming ``name``."""
    array = _as_numpy(values, name)
    if array.ndim != 1 or array.size == 0:
        raise ValueError(
            f"{name}: expected a non-empty 1-D array of per-unit values, got shape {array.shape}"
        )
    return array


def _paired(a: Any, b: Any, names: tuple[str, str] = ("a", "b")) -> np.ndarray:
    """The per-unit differences ``a - b`` of two paired arms; ValueError if their lengths differ."""
    a, b = _units(a, names[0]), _units(b, names[1])
    if a.shape != b.shape:
        raise ValueError(
            f"{names[1]}: expected the same number of units as {names[0]} ({a.size}), got {b.size}"
        )
    return a - b


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected a level in (0, 1), got {confidence!r}")


def _check_resamples(n_resamples: int) -> None:
    if n_resamples < 1:
        raise ValueError(f"n_resamples: expected at least 1, got {n_resamples!r}")


def _percentile_interval(point: float, replicates: np.ndarray, levels: Any) -> Interval:
    """``Interval(point, low, high)`` with the ends at the two fractions ``levels`` of the replicates."""
    low, high = np.percentile(replicates, 100 * np.asarray(levels))
    return Interval(point, float(low), float(high))


def _resampled(values: np.ndarray, count: int, statistic: Statistic, rng: np.random.Generator) -> np.ndarray:
    """``count`` bootstrap replicates of ``statistic`` over ``values``, drawn in memory-bounded chunks."""
    n = values.size
    per_chunk = max(1, _BATCH // n)
    out = [
        np.asarray(statistic(values[rng.integers(0, n, (m, n))], axis=-1), dtype=np.float64)
        for m in [per_chunk] * (count // per_chunk) + [count % per_chunk]
        if m
    ]
    return np.concatenate(out)


def _jackknife(values: np.ndarray, statistic: Statistic) -> np.ndarray:
    """The n leave-one-out values of ``statistic`` (closed form for the mean, else O(n**2))."""
    n = values.size
    if statistic is np.mean:
        return (values.sum() - values) / (n - 1)
    keep = ~np.eye(n, dtype=bool)
    rows = max(1, _BATCH // n)
    return np.concatenate(
        [
            np.asarray(statistic(values[np.nonzero(keep[i : i + rows])[1]].reshape(-1, n - 1), axis=-1))
            for i in range(0, n, rows)
        ]
    )


def _bca_levels(
    values: np.ndarray, statistic: Statistic, point: float, replicates: np.ndarray, alpha: float
) -> np.ndarray:
    """The two percentile levels of the BCa interval (Efron & Tibshirani 1993, eq. 14.9-14.15)."""
    count = replicates.size
    below = (np.count_nonzero(replicates < point) + np.count_nonzero(replicates <= point)) / (2 * count)
    # a point outside every replicate gives an infinite bias correction; clip to one replicate's worth
    z0 = ndtri(np.clip(below, 0.5 / count, 1 - 0.5 / count))
    leave_one_out = _jackknife(values, statistic)
    u = leave_one_out.mean() - leave_one_out
    spread = np.sum(u**2)
    accel = np.sum(u**3) / (6 * spread**1.5) if spread > 0 else 0.0
    z = ndtri(np.array([alpha / 2, 1 - alpha / 2]))
    return ndtr(z0 + (z0 + z) / (1 - accel * (z0 + z)))


def bootstrap_ci(
    values: Any,
    statistic: Statistic = np.mean,
    *,
    confidence: float = CONFIDENCE,
    n_resamples: int = 10_000,
    method: str = "bca",
    seed: int = 0,
) -> Interval:
    """The bootstrap confidence interval of a statistic over evaluation units.

    Args:
        values: ``[n]`` one value per unit (e.g. per-round NDCG, 1/0 success).
        statistic: reduces an array along ``axis`` like ``np.mean`` or ``np.median``; called as
            ``statistic(resamples, axis=-1)`` on ``[m, n]`` batches of resamples.
        confidence: the two-sided level, 0.95 for a 95% interval.
        n_resamples: bootstrap replicates drawn.
        method: ``"bca"`` (bias-corrected and accelerated, the default) or ``"percentile"``.
        seed: seeds the resampling.

    Returns:
        ``Interval(point, low, high)``: the statistic on ``values`` and the interval's ends, in the
        unit of ``values``. A constant ``values`` (one unit, or all equal) gives ``low == high == point``.
    """
    values = _units(values, "values")
    _check_confidence(confidence)
    _check_resamples(n_resamples)
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    point = float(statistic(values, axis=-1))
    replicates = _resampled(values, n_resamples, statistic, np.random.default_rng(seed))
    if np.ptp(replicates) == 0:
        return Interval(point, point, point)
    alpha = 1 - confidence
    levels = [alpha / 2, 1 - alpha / 2]
    if method == "bca":
        levels = _bca_levels(values, statistic, point, replicates, alpha)
    return _percentile_interval(point, replicates, levels)


def wilson_interval(successes: int, n: int, *, confidence: float = CONFIDENCE) -> Interval:
    """The Wilson score interval of a success rate, ``successes`` of ``n`` trials: no resampling, and
    an interval of positive width at 0 and at n (where a bootstrap of 1/0 outcomes collapses)."""
    _check_confidence(confidence)
    if n < 1 or not 0 <= successes <= n or int(successes) != successes:
        raise ValueError(f"wilson_interval: expected 0 <= successes <= n and n >= 1, got {successes} of {n}")
    z, p = float(ndtri(0.5 + confidence / 2)), successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return Interval(p, max(0.0, centre - half), min(1.0, centre + half))


def paired_bootstrap(
    a: Any,
    b: Any,
    *,
    confidence: float = CONFIDENCE,
    n_resamples: int = 10_000,
    method: str = "bca",
    seed: int = 0,
) -> Interval:
    """The bootstrap interval of the mean difference ``mean(a - b)`` of two arms on the same units.

    Args:
        a, b: ``[n]`` the two arms' per-unit values, element i of both measured on unit i.
        confidence, n_resamples, method, seed: as in ``bootstrap_ci``.

    Returns:
        ``Interval(point, low, high)`` of ``mean(a) - mean(b)``, in the unit of the metric.
    """
    return bootstrap_ci(
        _paired(a, b), confidence=confidence, n_resamples=n_resamples, method=method, seed=seed
    )


def paired_permutation_test(
    a: Any, b: Any, *, n_resamples: int = 10_000, max_exact_n: int = 16, seed: int = 0
) -> PermutationResult:
    """The paired (sign-flip) permutation test of ``mean(a - b) == 0``, two-sided.

    Under the null the two arms are exchangeable on each unit, so each difference's sign is a fair
    coin. The p-value is the fraction of sign flips whose mean difference is at least as far from 0
    as the observed one: all ``2**n`` flips when ``n <= max_exact_n``, else ``n_resamples`` random
    flips with the observed one counted in, ``(hits + 1) / (n_resamples + 1)``.

    Args:
        a, b: ``[n]`` the two arms' per-unit values on the same units.
        n_resamples: random sign flips drawn when the test is not exact.
        max_exact_n: the largest n that enumerates every flip (2**16 flips by default).
        seed: seeds the random flips.

    Returns:
        ``PermutationResult(effect, p_value, exact)``: ``mean(a - b)``, its two-sided p-value, and
        whether every flip was enumerated.
    """
    diff = _paired(a, b)
    _check_resamples(n_resamples)
    n = diff.size
    observed = abs(float(diff.mean()))
    exact = n <= max_exact_n
    if exact:  # row k flips the units whose bit is set in k
        batches = [1 - 2 * ((np.arange(2**n)[:, None] >> np.arange(n)) & 1)]
    else:
        rng, per_chunk = np.random.default_rng(seed), max(1, _BATCH // n)
        batches = (
            1 - 2 * rng.integers(0, 2, (min(per_chunk, n_resamples - start), n))
            for start in range(0, n_resamples, per_chunk)
        )
    hits = sum(int(np.count_nonzero(np.abs(signs @ diff / n) >= observed * (1 - _TIE))) for signs in batches)
    p_value = hits / 2**n if exact else (hits + 1) / (n_resamples + 1)
    return PermutationResult(float(diff.mean()), float(p_value), exact)


def _binomial_two_sided(wins: int, losses: int) -> float:
    """The exact two-sided p of ``wins`` among ``wins + losses`` fair coin flips, in exact integers."""
    n = wins + losses
    tail = sum(comb(n, i) for i in range(min(wins, losses) + 1))
    return min(1.0, 2 * tail / 2**n)  # int / int is correctly rounded however large


def sign_test(a: Any, b: Any) -> SignTestResult:
    """The exact sign test of paired outcomes: are wins of ``a`` over ``b`` as likely as losses?

    Ties (``a == b``) are dropped; the wins among the remaining units are Binomial(n, 1/2) under the
    null, and the two-sided p sums both tails (1.0 when there are no wins or losses at all).

    Args:
        a, b: ``[n]`` the two arms' per-unit values on the same units (any ordered scale).

    Returns:
        ``SignTestResult(wins, losses, ties, p_value)``.
    """
    diff = _paired(a, b)
    wins, losses = int(np.count_nonzero(diff > 0)), int(np.count_nonzero(diff < 0))
    return SignTestResult(wins, losses, diff.size - wins - losses, _binomial_two_sided(wins, losses))


def mcnemar_exact(a: Any, b: Any) -> SignTestResult:
    """The exact McNemar test of paired binary outcomes (e.g. success of two arms on the same trials).

    Only the discordant units count: ``wins`` where ``a`` succeeded and ``b`` failed, ``losses`` the
    other way; under the null each discordant unit is a fair coin (the sign test on 1/0 outcomes).

    Args:
        a, b: ``[n]`` 1/0 (or True/False) outcomes of the two arms on the same units.

    Returns:
        ``SignTestResult(wins, losses, ties, p_value)``; ``ties`` counts the concordant units.
    """
    for name, values in (("a", a), ("b", b)):
        array = _units(values, name)
        if not np.all((array == 0) | (array == 1)):
            unit = int(np.flatnonzero((array != 0) & (array != 1))[0])
            raise ValueError(
                f"{name}: expected binary outcomes (0/1 or bool), got {array[unit]} at unit {unit}"
            )
    return sign_test(a, b)


def hierarchical_bootstrap(
    per_seed: Sequence[Any],
    statistic: Statistic = np.mean,
    *,
    confidence: float = CONFIDENCE,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> Interval:
    """The two-level bootstrap over training seeds: resample seeds, then units within each seed.

    The estimate is the mean over seeds of each seed's statistic, so every seed weighs the same
    whatever its number of units. Resampling both levels puts the seed-to-seed spread (training
    noise) and the unit-to-unit spread (evaluation noise) into the interval. For a paired claim, pass
    each seed's per-unit differences ``a_s - b_s``.

    Args:
        per_seed: one ``[n_s]`` array of per-unit values for each training seed (lengths may differ).
        statistic: per-seed reduction, as in ``bootstrap_ci``.
        confidence, n_resamples, seed: as in ``bootstrap_ci``.

    Returns:
        ``Interval(point, low, high)`` (a percentile interval), in the unit of the values.
    """
    _check_confidence(confidence)
    point, replicates = _hierarchical(per_seed, statistic, n_resamples, seed)
    return _percentile_interval(point, replicates, [(1 - confidence) / 2, (1 + confidence) / 2])


def _hierarchical(
    per_seed: Sequence[Any], statistic: Statistic, n_resamples: int, seed: int
) -> tuple[float, np.ndarray]:
    """The point estimate and the ``[n_resamples]`` replicates of ``hierarchical_bootstrap``."""
    _check_resamples(n_resamples)
    if len(per_seed) == 0:
        raise ValueError("per_seed: expected one array of per-unit values per seed, got none")
    seeds = [_units(values, f"per_seed[{i}]") for i, values in enumerate(per_seed)]
    point = float(np.mean([statistic(values, axis=-1) for values in seeds]))
    rng = np.random.default_rng(seed)
    chosen = rng.integers(0, len(seeds), (n_resamples, len(seeds)))  # seed drawn into each slot
    totals = np.zeros(n_resamples)
    for slot in range(len(seeds)):
        for s, values in enumerate(seeds):
            rows = np.flatnonzero(chosen[:, slot] == s)
            if rows.size:
                totals[rows] += _resampled(values, rows.size, statistic, rng)
    return point, totals / len(seeds)


def mean_of_seeds(seed_values: Any, *, confidence: float = CONFIDENCE) -> Interval:
    """The mean of one number per training seed, with its Student-t interval.

    Args:
        seed_values: ``[S]`` one value per seed (e.g. each seed's mean NDCG), ``S >= 2``.
        confidence: the two-sided level.

    Returns:
        ``Interval(mean, mean - t * se, mean + t * se)`` with ``se = std(ddof=1) / sqrt(S)`` and
        ``t`` the Student-t quantile on ``S - 1`` degrees of freedom.
    """
    values = _units(seed_values, "seed_values")
    _check_confidence(confidence)
    if values.size < 2:
        raise ValueError(f"seed_values: expected at least 2 seeds for an interval, got {values.size}")
    mean = float(values.mean())
    half = float(
        student_t.ppf(0.5 + confidence / 2, values.size - 1) * values.std(ddof=1) / np.sqrt(values.size)
    )
    return Interval(mean, mean - half, mean + half)


def verdict(
    low: float, high: float, direction: int, p_value: float | None = None, confidence: float = 0.95
) -> str:
    """``reproduced`` if the interval ``[low, high]`` excludes 0 on the side of ``direction`` (+1: the
    claim says ``a > b``; -1: ``a < b``), ``contradicted`` if it excludes 0 on the other side,
    ``inconclusive`` if it contains 0 or, with ``p_value``, if the test does not reject "no
    difference" at ``1 - confidence`` (with few units a bootstrap interval can exclude 0 while the
    exact test's p is large: the two must agree before a verdict takes a side)."""
    if direction not in (1, -1):
        raise ValueError(f"direction: expected +1 (a > b) or -1 (a < b), got {direction!r}")
    if (low > 0 or high < 0) and (p_value is None or p_value <= 1.0 - confidence):
        return "reproduced" if (low > 0) == (direction > 0) else "contradicted"
    return "inconclusive"


@dataclass(frozen=True)
class Finding:
    """One directional claim measured on two paired arms."""

    effect: float  # mean(a - b), in the unit of the metric
    low: float  # the interval's lower end
    high: float  # the interval's upper end
    p_value: float  # two-sided, of no difference
    n: int  # evaluation units, summed over seeds
    direction: int  # +1: the claim says a > b; -1: a < b
    verdict: str  # one of VERDICTS
    confidence: float = CONFIDENCE  # the interval's level
    seeds: int = 1  # training seeds pooled

    def to_dict(self) -> dict[str, float | int | str]:
        """The fields as plain JSON-ready Python values (numpy scalars converted)."""
        return {k: v.item() if isinstance(v, np.generic) else v for k, v in asdict(self).items()}


def compare(
    a: Any,
    b: Any,
    direction: int,
    *,
    test: str = "permutation",
    confidence: float = CONFIDENCE,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> Finding:
    """Tests the claim that arm ``a`` beats (``direction=+1``) or trails (``-1``) arm ``b``.

    Args:
        a, b: ``[n]`` the two arms' per-unit values on the same units (one training seed).
        direction: +1 if the claim says ``a > b`` (higher is better), -1 if ``a < b`` (e.g. fewer
            questions asked, a smaller drop under attack).
        test: the p-value's test: ``"permutation"`` (sign-flip), ``"sign"`` or ``"mcnemar"`` (1/0).
        confidence, n_resamples, seed: the BCa interval's and the permutation test's settings.

    Returns:
        ``Finding`` with the mean difference, its interval (paired BCa bootstrap), the p-value, n
        and the verdict (see ``verdict``: it takes a side only when the interval and the test agree;
        with few units a bootstrap interval is too narrow and can exclude 0 where the exact p is large).
    """
    if test not in TESTS:
        raise ValueError(f"test: expected one of {TESTS}, got {test!r}")
    verdict(0.0, 0.0, direction)  # checks direction before the work
    diff = _paired(a, b)
    effect, low, high = bootstrap_ci(diff, confidence=confidence, n_resamples=n_resamples, seed=seed)
    if test == "permutation":
        p_value = paired_permutation_test(a, b, n_resamples=n_resamples, seed=seed).p_value
    else:
        p_value = (sign_test if test == "sign" else mcnemar_exact)(a, b).p_value
    return Finding(
        effect,
        low,
        high,
        p_value,
        diff.size,
        direction,
        verdict(low, high, direction, p_value, confidence),
        confidence,
    )


def unpaired_bootstrap(
    a: Any, b: Any, *, confidence: float = CONFIDENCE, n_resamples: int = 10_000, seed: int = 0
) -> Interval:
    """The percentile bootstrap interval of ``mean(a) - mean(b)`` for two independent samples.

    Each sample is resampled on its own (its size kept), so the interval carries both samples' spread;
    on 1/0 outcomes it is the interval of a difference of two proportions.

    Args:
        a, b: ``[n_a]`` and ``[n_b]`` per-unit values of two samples of different units (any sizes).
        confidence, n_resamples, seed: as in ``bootstrap_ci``.

    Returns:
        ``Interval(point, low, high)`` of ``mean(a) - mean(b)``, in the unit of the values.
    """
    a, b = _units(a, "a"), _units(b, "b")
    _check_confidence(confidence)
    _check_resamples(n_resamples)
    point = float(a.mean() - b.mean())
    rng = np.random.default_rng(seed)
    replicates = _resampled(a, n_resamples, np.mean, rng) - _resampled(b, n_resamples, np.mean, rng)
    if np.ptp(replicates) == 0:
        return Interval(point, point, point)
    return _percentile_interval(point, replicates, [(1 - confidence) / 2, (1 + confidence) / 2])


def unpaired_permutation_test(
    a: Any, b: Any, *, n_resamples: int = 10_000, seed: int = 0
) -> PermutationResult:
    """The two-sample permutation test of ``mean(a) == mean(b)``, two-sided, by Monte Carlo.

    Under the null the pooled units are exchangeable between the samples: each resample deals them
    out again at random (sizes kept), and the p-value is ``(hits + 1) / (n_resamples + 1)`` with hits
    the resamples whose ``|mean(a) - mean(b)|`` is at least the observed one.

    Args:
        a, b: ``[n_a]`` and ``[n_b]`` per-unit values of two independent samples.
        n_resamples, seed: the random relabellings drawn and their seed.

    Returns:
        ``PermutationResult(effect, p_value, exact=False)`` with ``effect = mean(a) - mean(b)``.
    """
    a, b = _units(a, "a"), _units(b, "b")
    _check_resamples(n_resamples)
    pooled, n_a = np.concatenate([a, b]), a.size
    observed = abs(float(a.mean() - b.mean()))
    rng, per_chunk = np.random.default_rng(seed), max(1, _BATCH // pooled.size)
    hits = 0
    for start in range(0, n_resamples, per_chunk):
        dealt = rng.permuted(
            np.broadcast_to(pooled, (min(per_chunk, n_resamples - start), pooled.size)), axis=1
        )
        gaps = np.abs(dealt[:, :n_a].mean(axis=1) - dealt[:, n_a:].mean(axis=1))
        hits += int(np.count_nonzero(gaps >= observed * (1 - _TIE)))
    return PermutationResult(float(a.mean() - b.mean()), (hits + 1) / (n_resamples + 1), False)


def compare_unpaired(
    a: Any,
    b: Any,
    direction: int,
    *,
    confidence: float = CONFIDENCE,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> Finding:
    """``compare`` for two independent samples: the claim that sample ``a``'s mean beats (``+1``) or
    trails (``-1``) sample ``b``'s.

    Args:
        a, b: ``[n_a]`` and ``[n_b]`` per-unit values (e.g. 1/0: is the answer right) of different
            units; pool several training seeds by concatenating their units.
        direction: as in ``compare``.
        confidence, n_resamples, seed: as in ``unpaired_bootstrap``.

    Returns:
        ``Finding`` with ``mean(a) - mean(b)``, its ``unpaired_bootstrap`` interval, the
        ``unpaired_permutation_test`` p-value, ``n = n_a + n_b`` and the verdict.
    """
    verdict(0.0, 0.0, direction)
    effect, low, high = unpaired_bootstrap(a, b, confidence=confidence, n_resamples=n_resamples, seed=seed)
    p_value = unpaired_permutation_test(a, b, n_resamples=n_resamples, seed=seed).p_value
    n = _units(a, "a").size + _units(b, "b").size
    side = verdict(low, high, direction, p_value, confidence)
    return Finding(effect, low, high, p_value, n, direction, side, confidence)


def compare_seeds(
    a_per_seed: Sequence[Any],
    b_per_seed: Sequence[Any],
    direction: int,
    *,
    confidence: float = CONFIDENCE,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> Finding:
    """``compare`` pooled over training seeds with the two-level bootstrap.

    Args:
        a_per_seed, b_per_seed: for each training seed, the two arms' ``[n_s]`` per-unit values on
            the same units (seed s of both arms shares the evaluation units).
        direction: as in ``compare``.
        confidence, n_resamples, seed: as in ``hierarchical_bootstrap``.

    Returns:
        ``Finding`` whose effect is the mean over seeds of ``mean(a_s - b_s)``, its interval the
        hierarchical percentile interval, and its p-value the bootstrap one, consistent with the
        interval (not exact): twice the smaller share of replicates on either side of 0, counted
        as ``(k + 1) / (n_resamples + 1)`` so that it is never 0.
    """
    verdict(0.0, 0.0, direction)
    if len(a_per_seed) != len(b_per_seed):
        raise ValueError(
            f"b_per_seed: expected as many seeds as a_per_seed ({len(a_per_seed)}), got {len(b_per_seed)}"
        )
    _check_confidence(confidence)
    diffs = [
        _paired(a, b, (f"a_per_seed[{i}]", f"b_per_seed[{i}]"))
        for i, (a, b) in enumerate(zip(a_per_seed, b_per_seed, strict=True))
    ]
    effect, replicates = _hierarchical(diffs, np.mean, n_resamples, seed)
    _, low, high = _percentile_interval(effect, replicates, [(1 - confidence) / 2, (1 + confidence) / 2])
    far_side = min(np.count_nonzero(replicates <= 0), np.count_nonzero(replicates >= 0))
    p_value = min(1.0, 2 * (int(far_side) + 1) / (n_resamples + 1))
    n = sum(d.size for d in diffs)
    return Finding(
        effect,
        low,
        high,
        p_value,
        n,
        direction,
        verdict(low, high, direction, p_value, confidence),
        confidence,
        len(diffs),
    )
