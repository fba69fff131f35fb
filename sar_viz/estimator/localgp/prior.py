"""The prior mean as right-hand-side columns (SPEC section 2).

A float prior m0 is one column, the targets y - m0. The "data" prior (the mean m of the targets)
is two columns, y and 1, solved alike: mean = m + phi^T (mu_y - m mu_1), so a change of the data
mean never invalidates a solved weight.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sar_viz.estimator.gp import PriorMean
from sar_viz.estimator.localgp.store import DataStore

FloatArray = NDArray[np.float64]


class PriorColumns:
    """Targets to columns, and per-column fields back to the mean, for one prior mean."""

    def __init__(self, prior_mean: PriorMean, store: DataStore) -> None:
        """`store` gives the data mean when `prior_mean` is "data"."""
        self.prior_mean = prior_mean
        self.ncol = 2 if prior_mean == "data" else 1
        """Right-hand sides solved: 2 for the data prior (y and 1), else 1."""
        self._store = store

    @property
    def mean_value(self) -> float:
        """The constant prior mean in use (data mean when prior_mean='data')."""
        if self.prior_mean == "data":
            return self._store.sum_y / self._store.n if self._store.n else 0.0
        return float(self.prior_mean)

    def targets(self, y: FloatArray) -> FloatArray:
        """Right-hand-side columns of targets: (y, 1) for the data prior, (y - m0) otherwise."""
        if self.ncol == 2:
            return np.column_stack([y, np.ones_like(y)])
        return (y - float(self.prior_mean))[:, None]

    def combine(self, f: FloatArray) -> FloatArray:
        """Mean from the per-column fields f[..., ncol]."""
        if self.ncol == 2:
            m = self.mean_value
            return m + f[..., 0] - m * f[..., 1]
        return float(self.prior_mean) + f[..., 0]

    def combine_grad(self, g: FloatArray) -> FloatArray:
        """Gradient of the mean from the per-column gradients g[..., ncol]."""
        if self.ncol == 2:
            return g[..., 0] - self.mean_value * g[..., 1]
        return g[..., 0]
