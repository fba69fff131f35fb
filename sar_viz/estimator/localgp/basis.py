"""The lattice factorization of the RBF kernel: Gaussian bumps on a global lattice.

k(a, b) ~ sum_u phi_u(a) phi_u(b), phi_u(x) = c exp(-|x - u|^2 / l^2), c^2 = 2 sigma_f^2 h^2 /
(pi l^2), with a bump cut at (HALF + 1/2) h per axis. Everything here is per axis: a bump is the
product of two axis factors, so a point's patch is the outer product of two PATCH-vectors and a
grid's factors are two matrices (see the package docstring for the accuracy of the lattice).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

LATTICE_PER_LENGTHSCALE = 1.0 / 0.6
"""Lattice steps per lengthscale: h = 0.6 l. The quadrature error of the kernel is then ~1e-4
relative, which moves the posterior mean by < 2e-3 m on the terrain GP (h = l / 2 would give
< 1e-5 m for 1.7x the weights per window; tests/test_localgp.py bounds the lattice model)."""
HALF = 5
"""A point touches the lattice weights within HALF steps (per axis) of its nearest node, i.e.
bumps are cut at (HALF + 1/2) h = 3.3 l, where they are below 2e-5 of their peak."""
PATCH = 2 * HALF + 1
"""Side of a point's patch of weights."""
BAND = 2 * HALF
"""Weights more than BAND steps apart (per axis) share no data: P is zero between them."""
STENCIL_WIDTH = 2 * BAND + 1
"""Width of the precision stencil's second offset axis (db in [-BAND, BAND])."""


@dataclass(frozen=True)
class LatticeBasis:
    """The lattice factorization of the RBF kernel (see the package docstring)."""

    lengthscale: float
    """l [input units]."""
    signal_var: float
    """sigma_f^2 [target units^2]."""
    h: float
    """Lattice spacing [input units]."""

    @cached_property
    def c(self) -> float:
        """The bumps' scale (once: it is read ~200 times a step on `large_area`)."""
        return math.sqrt(2.0 * self.signal_var * self.h**2 / (math.pi * self.lengthscale**2))

    def node(self, x: FloatArray) -> IntArray:
        """Index of the nearest lattice node along one axis."""
        return np.rint(x / self.h).astype(np.int64)

    def patch(self, x: FloatArray) -> tuple[IntArray, FloatArray]:
        """(first node index (n,), factors exp(-(x - u)^2 / l^2) over the patch (n, PATCH))."""
        i0 = self.node(x) - HALF
        u = (i0[:, None] + np.arange(PATCH)[None, :]) * self.h
        return i0, np.exp(-((x[:, None] - u) ** 2) / self.lengthscale**2)

    def axis(self, x: FloatArray, a0: int, n: int) -> FloatArray:
        """Factors of the points x against the nodes a0 .. a0 + n - 1, zero outside each
        point's patch: shape (len(x), n). The same cut and the same arithmetic as `patch`, so
        both agree exactly. Up to about two patches wide it is evaluated densely (len(x) * n
        exponentials, cheaper than scattering the patches); wider, the patches are scattered."""
        if n <= 2 * PATCH:
            return self._dense(x, a0, n)[0]
        i0, ex = self.patch(x)
        out = np.zeros((x.size, n + 2 * PATCH))
        # scatter each point's patch into columns (i0 - a0) .. (i0 - a0 + 12), clipped
        cols = np.clip(i0 - a0, -PATCH, n) + PATCH
        rows = np.arange(x.size)[:, None]
        out[rows, cols[:, None] + np.arange(PATCH)[None, :]] = ex
        return out[:, PATCH : PATCH + n]

    def _dense(self, x: FloatArray, a0: int, n: int) -> tuple[FloatArray, FloatArray]:
        """(factors as `axis`, evaluated densely; offsets x - u of the points from the nodes)."""
        nodes = a0 + np.arange(n)
        d = x[:, None] - nodes[None, :] * self.h
        e: FloatArray = np.exp(-(d**2) / self.lengthscale**2)
        e[np.abs(nodes[None, :] - self.node(x)[:, None]) > HALF] = 0.0
        return e, d

    def axis_and_derivative(self, x: FloatArray, a0: int, n: int
                            ) -> tuple[FloatArray, FloatArray]:
        """`axis` and `daxis` from one dense evaluation."""
        e, d = self._dense(x, a0, n)
        return e, e * (-2.0 * d / self.lengthscale**2)

    def daxis(self, x: FloatArray, a0: int, n: int) -> FloatArray:
        """d/dx of `axis` (for gradients of the mean)."""
        return self.axis_and_derivative(x, a0, n)[1]

    def window_phi(self, a0: int, b0: int, n: int, X: FloatArray) -> FloatArray:
        """Phi of the points X restricted to the n x n nodes from (a0, b0), (k, n^2); node
        (a0 + i, b0 + j) is column i * n + j."""
        Ex = self.c * self.axis(X[:, 0], a0, n)
        Ey = self.axis(X[:, 1], b0, n)
        return (Ex[:, :, None] * Ey[:, None, :]).reshape(X.shape[0], -1)


def patch_reach(nodes: IntArray, a0: int, n: int) -> slice:
    """The (sorted) grid nodes whose patch overlaps [a0, a0 + n), as a slice."""
    lo = int(np.searchsorted(nodes, a0 - HALF, side="left"))
    hi = int(np.searchsorted(nodes, a0 + n - 1 + HALF, side="right"))
    return slice(lo, hi)


def rbf(A: FloatArray, B: FloatArray, ell: float, s2: float) -> FloatArray:
    """The exact RBF kernel k(A, B) = s2 exp(-|a - b|^2 / 2 ell^2) (paper Eq. 9)."""
    d2 = (A[:, None, 0] - B[None, :, 0]) ** 2 + (A[:, None, 1] - B[None, :, 1]) ** 2
    return s2 * np.exp(d2 * (-0.5 / ell**2))
