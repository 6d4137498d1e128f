"""Rates with intervals, and the paired tests of ``graspbench compare``."""

from __future__ import annotations

import math

import numpy as np

Z_95 = 1.959963984540054
"""Two-sided 95 % normal quantile (Wilson interval)."""


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; (0, 1) with no trials."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar test on the discordant pairs of a paired binary comparison.

    Under the null hypothesis (both arms succeed equally often) each discordant pair is
    equally likely to favour either arm, so ``only_a`` is Binomial(only_a + only_b, 1/2).

    Args:
        only_a: Pairs that only arm A won.
        only_b: Pairs that only arm B won.

    Returns:
        The two-sided p-value (1 with no discordant pair).
    """
    n = only_a + only_b
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(only_a, only_b) + 1)) / 2**n
    return min(1.0, 2 * tail)


def paired_difference_interval(
    only_a: int, only_b: int, pairs: int, z: float = Z_95
) -> tuple[float, float]:
    """Interval of p_B - p_A from paired binary outcomes (Bonett and Price's adjusted Wald).

    Bonett and Price (2012) add one success to each discordant cell and two pairs; unlike the
    plain Wald interval it keeps a positive width when no pair is discordant, and its
    coverage stays close to the nominal level in small samples.

    Args:
        only_a: Pairs that only arm A won.
        only_b: Pairs that only arm B won.
        pairs: All pairs (concordant ones included).
        z: Normal quantile (default: two-sided 95 %).

    Returns:
        (low, high), clipped to [-1, 1]; (-1, 1) with no pairs.
    """
    if pairs == 0:
        return -1.0, 1.0
    a = (only_a + 1) / (pairs + 2)
    b = (only_b + 1) / (pairs + 2)
    half = z * math.sqrt(max(a + b - (b - a) ** 2, 0.0) / (pairs + 2))
    return max(-1.0, b - a - half), min(1.0, b - a + half)


def mean_interval(values: list[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """Mean of ``values`` with its Student-t interval (NaN ends with fewer than 2 values)."""
    from scipy.stats import t

    n = len(values)
    if n == 0:
        return 0.0, 0.0, 0.0
    mean = sum(values) / n
    if n < 2:
        return mean, math.nan, math.nan
    sd = math.sqrt(sum((x - mean) ** 2 for x in values) / (n - 1))
    half = float(t.ppf(0.5 + confidence / 2, n - 1)) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


def signed_rank_p(differences: list[float]) -> float:
    """Two-sided Wilcoxon signed-rank test of paired differences (zeros dropped).

    Exact for up to 50 non-zero differences without ties, the normal approximation
    otherwise (SciPy's choice); 1 if every difference is zero.
    """
    from scipy.stats import wilcoxon

    if not any(differences):
        return 1.0
    return float(wilcoxon(differences, zero_method="wilcox", alternative="two-sided").pvalue)


BOOTSTRAP_RESAMPLES = 2000
"""Resamples of a paired bootstrap interval."""
BOOTSTRAP_SEED = 20261218
"""Fixed seed of the bootstrap's generator, so a report is the same on every call."""


def ratio_interval(
    numerators: list[float], denominators: list[float], confidence: float = 0.95
) -> tuple[float, float, float]:
    """sum(numerators) / sum(denominators) with a paired percentile-bootstrap interval.

    Units (trials or rounds) are resampled with their pair of values, so the interval
    holds what the pairing knows. NaN when the denominators sum to 0.
    """
    num, den = np.asarray(numerators, float), np.asarray(denominators, float)
    if len(num) == 0 or den.sum() == 0:
        return math.nan, math.nan, math.nan
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    picks = rng.integers(0, len(num), size=(BOOTSTRAP_RESAMPLES, len(num)))
    totals = den[picks].sum(axis=1)
    ratios = num[picks].sum(axis=1)[totals > 0] / totals[totals > 0]
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(ratios, [tail, 100 - tail])
    return float(num.sum() / den.sum()), float(low), float(high)
