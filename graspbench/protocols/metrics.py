"""Rates with intervals, and the significance rule of ``graspbench compare``."""

from __future__ import annotations

import math

Z_95 = 1.959963984540054
"""Two-sided 95 % normal quantile (Wilson interval)."""
Z_ONE_SIDED_5 = 1.6448536269514722
"""One-sided 5 % normal quantile (regression test)."""


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; (0, 1) with no trials."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def significantly_lower(
    base_successes: int, base_trials: int, new_successes: int, new_trials: int
) -> tuple[bool, float]:
    """One-sided two-proportion z-test at 5 %: is the new rate significantly below the base?

    Returns:
        Whether it is, and the z statistic (positive when the new rate is lower).
    """
    if base_trials == 0 or new_trials == 0:
        return False, 0.0
    pooled = (base_successes + new_successes) / (base_trials + new_trials)
    spread = math.sqrt(pooled * (1 - pooled) * (1 / base_trials + 1 / new_trials))
    if spread == 0:
        return False, 0.0
    z = (base_successes / base_trials - new_successes / new_trials) / spread
    return z > Z_ONE_SIDED_5, z
