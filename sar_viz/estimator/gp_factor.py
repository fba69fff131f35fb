"""The exact GP's Cholesky factor, grown in place (`GrowingFactor`).

`sar_viz.estimator.gp.GaussianProcess` extends its factor block-wise on every addition,
[[L, 0], [B^T, D]], and compacts it on every removal. Copying the n x n factor into a grown one
cost ~0.5 ms at n = 1200 on each addition, so the factor lies in a buffer with room for more
rows: an addition writes only its own rows, and the buffer is copied into a larger one (25 %
more room) only when it is full. The triangular solves read the factor where it lies.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dtrtrs

FloatArray = NDArray[np.float64]

_ROOM = 1.25
"""A new buffer holds this many times the rows it is made for."""


class GrowingFactor:
    """A lower-triangular factor L (n, n): the top-left block of a C-ordered buffer, or a
    Fortran-ordered array as `scipy.linalg.cholesky` gives it (a fit's). A second buffer (the
    spare) takes the factor when it is compacted or outgrows its buffer, so that memory is
    reused instead of allocated (the page faults of a fresh n^2 array cost 20 ms at n = 2000)."""

    def __init__(self) -> None:
        self._buf: FloatArray = np.zeros((0, 0))
        """L is `_buf[:n, :n]`; the rest is room to grow and is never read."""
        self._spare: FloatArray = np.zeros((0, 0))
        self.n = 0

    @property
    def L(self) -> FloatArray:
        """The factor (n, n), a view whose rows are the buffer's."""
        return self._buf[: self.n, : self.n]

    def clear(self) -> None:
        """No factor (the spare buffer is kept)."""
        self._buf, self.n = np.zeros((0, 0)), 0

    def replace(self, L: FloatArray) -> None:
        """A new factor, taken as it is (no copy)."""
        self._buf, self.n = L, L.shape[0]

    def append(self, B: FloatArray, D: FloatArray) -> None:
        """Extend to [[L, 0], [B^T, D]] for k new points (B (n, k), D (k, k) lower):
        in place while the buffer has room, O(n k); else into the spare, O(n^2)."""
        n, m = self.n, self.n + D.shape[0]
        if self._buf.shape[0] < m:
            old = self._buf
            self._take_spare(m)[:n, :n] = old[:n, :n]
        L = self._buf
        L[:n, n:m] = 0.0
        L[n:m, :n] = B.T
        L[n:m, n:m] = D
        self.n = m

    def compact(self, m: int) -> tuple[FloatArray, FloatArray]:
        """For a removal: (the current factor, an (m, m) view of the spare buffer, which is
        the factor from now on). The caller fills the second from the first."""
        old = self.L
        new = self._take_spare(m)[:m, :m]
        self.n = m
        return old, new

    def _take_spare(self, m: int) -> FloatArray:
        """The spare buffer, with room for an (m, m) factor, becomes the factor's buffer and
        the factor's the spare; the caller fills it."""
        buf = self._spare
        if buf.shape[0] < m:
            side = int(m * _ROOM) + 8
            buf = np.empty((side, side))
        self._spare, self._buf = self._buf, buf
        return buf

    def solve(self, rhs: FloatArray, trans: bool = False) -> FloatArray:
        """L^-1 rhs, or L^-T rhs with `trans` (rhs (n,) or (n, k)).

        LAPACK's trtrs as scipy's `solve_triangular` calls it, so the numbers are the same: a
        Fortran-ordered factor as it is; else L's rows, read as the columns of the upper-
        triangular L^T with the buffer's row length as leading dimension, which is what scipy
        does for a C-ordered factor, less the copy it would make of one that is a view into a
        larger buffer."""
        L = self.L
        if L.flags.f_contiguous:
            x, info = dtrtrs(L, rhs, lower=1, trans=1 if trans else 0)
        else:
            x, info = dtrtrs(self._buf.T[:, : self.n], rhs, lower=0, trans=0 if trans else 1)
        if info != 0:
            raise LinAlgError(f"triangular solve failed (LAPACK trtrs info {info})")
        out: FloatArray = x
        return out
