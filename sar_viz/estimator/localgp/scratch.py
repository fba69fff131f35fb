"""Variances computed from scratch, from the data near each point.

Per tile of 2 l: the exact GP on the data within `scratch_radius_lengthscales` of the tile, or,
when those are more than a window has weights, the window model centred on the tile (the
weights outside it keep their prior variance). Used for points asked once (`LocalGP.predict`),
to start tracking a point set, and where a removal raised the variance.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cholesky, solve_triangular

from sar_viz.estimator.localgp.basis import LatticeBasis, rbf
from sar_viz.estimator.localgp.lattice import Lattice
from sar_viz.estimator.localgp.settings import LocalGPSettings
from sar_viz.estimator.localgp.store import DataStore

FloatArray = NDArray[np.float64]


class ScratchVariance:
    """Latent variance at arbitrary points from the data near them."""

    def __init__(self, basis: LatticeBasis, noise_var: float, settings: LocalGPSettings,
                 store: DataStore, lattice: Lattice) -> None:
        """`store` gives the data near a tile, `lattice` the window precision when they are
        many."""
        self.basis = basis
        self.noise_var = noise_var
        self.settings = settings
        self._store = store
        self._lattice = lattice

    def __call__(self, P: FloatArray) -> FloatArray:
        """Latent variance at P (n, 2), tile by tile (tile = 2 l)."""
        signal_var = self.basis.signal_var
        var = np.full(P.shape[0], signal_var)
        if P.shape[0] == 0 or self._store.n == 0:
            return var
        ell = self.basis.lengthscale
        tile = 2.0 * ell
        R = self.settings.scratch_radius_lengthscales * ell
        n = self.settings.window
        key = np.floor(P / tile).astype(np.int64)
        order = np.lexsort((key[:, 1], key[:, 0]))
        ks = key[order]
        cut = np.flatnonzero(np.any(ks[1:] != ks[:-1], axis=1)) + 1
        for grp in np.split(order, cut):
            tx, ty = key[grp[0]]
            x0, y0 = tx * tile, ty * tile
            D, _ = self._store.in_box(x0 - R, y0 - R, x0 + tile + R, y0 + tile + R)
            Q = P[grp]
            if D.shape[0] == 0:
                continue
            if D.shape[0] <= n * n:
                K = rbf(D, D, ell, signal_var)
                K[np.diag_indices_from(K)] += self.noise_var
                L = cholesky(K, lower=True, check_finite=False)
                V = solve_triangular(L, rbf(D, Q, ell, signal_var), lower=True,
                                     check_finite=False)
                var[grp] = signal_var - np.einsum("ij,ij->j", V, V)
            else:
                b = self.basis
                ca = int(b.node(np.array([x0 + tile / 2]))[0]) - n // 2
                cb = int(b.node(np.array([y0 + tile / 2]))[0]) - n // 2
                Pw = self._lattice.precision(ca, cb, n)
                L = cholesky(Pw, lower=True, check_finite=False)
                Phi = b.window_phi(ca, cb, n, Q)
                V = solve_triangular(L, Phi.T, lower=True, check_finite=False)
                inside = np.sum(Phi * Phi, axis=1)
                _, exq = b.patch(Q[:, 0])
                _, eyq = b.patch(Q[:, 1])
                full = b.c**2 * np.sum(exq**2, axis=1) * np.sum(eyq**2, axis=1)
                # weights outside the window keep their prior variance (they are not fixed
                # for the variance; the data near them are not in the window model)
                var[grp] = np.einsum("ij,ij->j", V, V) + (full - inside)
        out: FloatArray = np.maximum(var, 0.0)
        return out
