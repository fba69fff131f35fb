"""The exact GP's variance on tracked grids, kept up to date by the block formula.

The variance of a grid is exact but would cost O(n^2 nx ny) from scratch, so the exact GP keeps
the last few grids it was asked for and updates them on every `add` / `remove`:
var_new = var_old -/+ |D^{-1} (k_b(x) - W^T k(x))|^2 (W = K^{-1} K_{.,b}), computed through
low-rank bases of the separable axis factors (exact to round-off): O(n k rx ry + k nx ny (rx + k))
with rx, ry ~ 37 for a 100 x 100 grid. The factor itself (L, the data) stays with
`sar_viz.estimator.gp.GaussianProcess`, which hands the update's pieces down.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_triangular

FloatArray = NDArray[np.float64]

_BASIS_RTOL = 1e-15
"""Singular values kept in a tracked grid's axis basis, relative to the largest."""

GridVarianceFn = Callable[[FloatArray, FloatArray], FloatArray]
"""The exact latent variance on a grid (xs, ys) from scratch, shape (len(ys), len(xs))."""


def axis_factors(centres: FloatArray, grid: FloatArray, lengthscale: float) -> FloatArray:
    """exp(-(g - c)^2 / 2 l^2) of shape (len(centres), len(grid)); the RBF is separable."""
    out: FloatArray = np.exp((grid[None, :] - centres[:, None]) ** 2
                             * (-0.5 / lengthscale**2))
    return out


class TrackedGrid:
    """Variance of one grid kept up to date, plus low-rank bases of its axis factors.

    exp(-(g - c)^2 / 2 l^2) sampled on the grid g, as a function of any centre c, lies (to
    round-off) in a space of small dimension r (about 37 for 100 points over 20 m at l = 1.75 m):
    Vx spans it. The update then costs O(n k rx ry) instead of O(n k nx ny).
    """

    def __init__(self, xs: FloatArray, ys: FloatArray, var: FloatArray,
                 lengthscale: float) -> None:
        self.xs, self.ys, self.var = xs, ys, var
        self.Vx = self._basis(xs, lengthscale)
        self.Vy = self._basis(ys, lengthscale)

    @staticmethod
    def _basis(g: FloatArray, ell: float) -> FloatArray:
        # Centres farther than 9 l from every grid point give factors below 1e-17: ignore them.
        c = np.linspace(g.min() - 9 * ell, g.max() + 9 * ell, max(4 * g.size, 400))
        E = np.exp((g[None, :] - c[:, None]) ** 2 * (-0.5 / ell**2))
        _, s, Vt = np.linalg.svd(E, full_matrices=False)
        r = int(np.sum(s > _BASIS_RTOL * s[0]))
        return Vt[:r].T.copy()  # (n_grid, r), orthonormal columns


class TrackedGridVariances:
    """The tracked grids of one exact GP (at most `max_grids`, least recently used dropped)."""

    def __init__(self, lengthscale: float, signal_var: float, max_grids: int) -> None:
        """The kernel's hyperparameters (a change of them starts a new set) and the bound."""
        self.lengthscale = lengthscale
        self.signal_var = signal_var
        self.max_grids = max_grids
        self._grids: OrderedDict[tuple[bytes, bytes], TrackedGrid] = OrderedDict()

    def __bool__(self) -> bool:
        return bool(self._grids)

    def variance(self, xs: FloatArray, ys: FloatArray, var_full: GridVarianceFn) -> FloatArray:
        """The tracked variance on the grid xs x ys (contiguous, finite axes); a grid not
        tracked yet starts from `var_full` (from scratch)."""
        key = (xs.tobytes(), ys.tobytes())
        if key in self._grids:
            self._grids.move_to_end(key)
        else:
            var = var_full(xs, ys)
            self._grids[key] = TrackedGrid(xs.copy(), ys.copy(), var, self.lengthscale)
            while len(self._grids) > self.max_grids:
                self._grids.popitem(last=False)
        return self._grids[key].var

    def recompute(self, var_full: GridVarianceFn) -> None:
        """Every tracked variance from scratch (after the data were replaced)."""
        for g in self._grids.values():
            g.var = var_full(g.xs, g.ys)

    def fill(self, value: float) -> None:
        """Every tracked variance set to `value` (the prior's, once no data are left)."""
        for g in self._grids.values():
            g.var = np.full(g.var.shape, value)

    def update(
        self,
        X_base: FloatArray,
        W: FloatArray,
        X_blk: FloatArray,
        D: FloatArray,
        sign: float,
    ) -> None:
        """var += sign * |D^{-1} (k_blk(x) - W^T k_base(x))|^2 on every tracked grid.

        k_blk(x) - W^T k_base(x) is the posterior covariance (given the base data) between the
        block's points and x; D is the Cholesky factor of the block's posterior covariance plus
        noise (block inverse of the factor, i.e. the variance half of a block Cholesky update).
        """
        k = X_blk.shape[0]
        ell = self.lengthscale
        # Fold D^{-1} into the weights: Z = D^{-1} C = s2 (D^{-1} k_blk(x) - (W D^{-T})^T k(x)).
        Dinv = solve_triangular(D, np.eye(k), lower=True, check_finite=False)
        Wd = W @ Dinv.T  # (nb, k)
        for g in self._grids.values():
            xs, ys, Vx, Vy = g.xs, g.ys, g.Vx, g.Vy
            ux = axis_factors(X_base[:, 0], xs, ell) @ Vx  # (nb, rx)
            uy = axis_factors(X_base[:, 1], ys, ell) @ Vy  # (nb, ry)
            # M[b] = uy^T diag(Wd[:, b]) ux, then P[b] = Vy M[b] Vx^T = sum_i Wd_ib ey_i ex_i^T.
            M = np.empty((k, Vy.shape[1], Vx.shape[1]))
            for b in range(k):
                np.matmul((uy * Wd[:, b : b + 1]).T, ux, out=M[b])
            P = Vy @ (M @ Vx.T)  # (k, ny, nx)
            kb = (
                axis_factors(X_blk[:, 1], ys, ell)[:, :, None]
                * axis_factors(X_blk[:, 0], xs, ell)[:, None, :]
            ).reshape(k, -1)
            Z = self.signal_var * (Dinv @ kb - P.reshape(k, -1))
            g.var += sign * np.einsum("ij,ij->j", Z, Z).reshape(ys.size, xs.size)
