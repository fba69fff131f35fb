"""The statistics of many runs: a mean over seeds with its Student-t confidence interval.

Every figure of a sweep's summary.md and of an experiment's table is a mean over seeds with
this interval (paired differences too: the mean and interval of per-seed differences).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

__all__ = ["CI_LEVEL", "mean_ci"]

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
