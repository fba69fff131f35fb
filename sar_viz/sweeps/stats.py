"""The statistics of many runs: a mean over seeds with its Student-t confidence interval, and a
proportion (a yes/no outcome over runs) with its Wilson score interval.

Every figure of a sweep's summary.md and of an experiment's table is one of the two: a measured
quantity is a mean over seeds with `mean_ci` (paired differences too: the mean and interval of
per-seed differences); a yes/no outcome (mission complete, S1 rescued by a quadrotor, ...) is
a count of runs with `wilson_interval`, since a t-interval on 0/1 values leaves [0, 1] and is
meaningless for a few runs (2 of 3 gave 0.67 ± 1.4). A difference of two proportions has
Newcombe's hybrid score interval (`proportion_difference`), built from the two Wilson intervals.
A median (a benchmark's steps to first find, say) has the distribution-free interval between
two order statistics (`median_ci`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

__all__ = ["CI_LEVEL", "mean_ci", "median_ci", "proportion_difference", "wilson_interval"]

CI_LEVEL = 0.95
"""The confidence level of every interval reported."""


def mean_ci(values: list[float], level: float = CI_LEVEL) -> tuple[float, float]:
    """Mean and half-width of the Student-t confidence interval; NaNs are left out, and one
    value has no interval (NaN half-width)."""
    arr = np.asarray([v for v in values if not math.isnan(v)], float)
    if len(arr) == 0:
        return math.nan, math.nan
    if len(arr) == 1:
        return float(arr[0]), math.nan
    half = stats.t.ppf(0.5 + level / 2, len(arr) - 1) * arr.std(ddof=1) / math.sqrt(len(arr))
    return float(arr.mean()), float(half)


def wilson_interval(successes: int, trials: int,
                    level: float = CI_LEVEL) -> tuple[float, float]:
    """The Wilson score interval (low, high) of a proportion `successes` of `trials`
    (Wilson 1927; Newcombe 1998, method 3): the p whose score test at `level` does not reject,

        (p^ + z^2/2n -/+ z sqrt(p^(1 - p^)/n + z^2/4n^2)) / (1 + z^2/n),

    inside [0, 1] and not empty at 0 or n successes. No trials: (NaN, NaN)."""
    if not 0 <= successes <= trials:
        raise ValueError(f"expected 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return math.nan, math.nan
    z = float(stats.norm.ppf(0.5 + level / 2))
    n, p = float(trials), successes / trials
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    # at 0 (n) successes the bound is exactly 0 (1); rounding must not put it outside [0, 1]
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def proportion_difference(successes_a: int, trials_a: int, successes_b: int, trials_b: int,
                          level: float = CI_LEVEL) -> tuple[float, float, float]:
    """p_a - p_b and its interval (difference, low, high): Newcombe's hybrid score interval
    (Newcombe 1998, "Interval estimation for the difference between independent proportions",
    method 10) from the two Wilson intervals (l, u):

        low  = d - sqrt((p_a - l_a)^2 + (u_b - p_b)^2)
        high = d + sqrt((u_a - p_a)^2 + (p_b - l_b)^2).

    It treats the two samples as independent; runs paired by seed are positively correlated,
    for which it is conservative (wider). A sample without trials: (NaN, NaN, NaN)."""
    if trials_a == 0 or trials_b == 0:
        return math.nan, math.nan, math.nan
    pa, pb = successes_a / trials_a, successes_b / trials_b
    la, ua = wilson_interval(successes_a, trials_a, level)
    lb, ub = wilson_interval(successes_b, trials_b, level)
    d = pa - pb
    return d, d - math.hypot(pa - la, ub - pb), d + math.hypot(ua - pa, pb - lb)


def median_ci(values: list[float], level: float = CI_LEVEL) -> tuple[float, float, float]:
    """Median and the distribution-free confidence interval (median, low, high) between two
    order statistics: with x_(1) <= ... <= x_(n), [x_(k), x_(n+1-k)] for the largest k with
    2 P(B <= k - 1) <= 1 - level, B ~ Binomial(n, 1/2) (the number of values below the true
    median; Conover, "Practical Nonparametric Statistics", 3rd ed., Sec. 3.2). It holds at
    least `level` for any continuous distribution, with no resampling and no seed; fewer than 6
    values cannot reach 95 % (even [x_(1), x_(n)] holds only 1 - 2^(1-n)): then the interval is
    (NaN, NaN). NaNs are left out; no value: (NaN, NaN, NaN)."""
    arr = np.sort(np.asarray([v for v in values if not math.isnan(v)], float))
    n = len(arr)
    if n == 0:
        return math.nan, math.nan, math.nan
    median = float(np.median(arr))
    below = stats.binom.cdf(np.arange(n), n, 0.5)  # below[j] = P(B <= j)
    k = int(np.count_nonzero(2 * below <= 1 - level))  # ranks 1..k reach the level
    if k == 0:
        return median, math.nan, math.nan
    return median, float(arr[k - 1]), float(arr[n - k])
