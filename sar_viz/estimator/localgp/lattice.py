"""The lattice's state: the mean weights mu and the data part of the precision P (its band).

Both are dense arrays over the lattice nodes with an origin, grown when data arrive outside
them. Reading the mean phi(x)^T mu at points or on a grid, adding or removing an observation's
phi phi^T / sigma_n^2 to the band, and gathering a window's P_WW all happen here; which weights
change, and by how much, is the window solver's business.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.lib.stride_tricks import as_strided, sliding_window_view
from numpy.typing import NDArray

from sar_viz.estimator.localgp.basis import BAND, HALF, PATCH, STENCIL_WIDTH, LatticeBasis

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_SW = STENCIL_WIDTH
BAND_TILE = 16
"""Side, in lattice nodes, of the tiles `band_update` groups points by (measured: 8, 16 and 32
cost the same for a region's 32 points; 16 was fastest for 64-200 points spread over 20-40 m)."""


class Lattice:
    """Dense lattice arrays with an origin that grow when data arrive outside them.

    mu: posterior mean weights (per right-hand side); band: the data part of P in half-stencil
    form, band[a, b, da, db + BAND] = P[(a, b), (a + da, b + db)] for 0 <= da <= BAND.
    """

    def __init__(self, basis: LatticeBasis, noise_var: float, ncol: int,
                 bounds_m: tuple[float, float, float, float], pad: int) -> None:
        """The lattice over `bounds_m` (x0, y0, x1, y1) plus `pad` nodes on each side, with
        `ncol` right-hand sides."""
        self.basis = basis
        self.noise_var = noise_var
        self.ncol = ncol
        h = basis.h
        lo = (int(math.floor(bounds_m[0] / h)) - pad, int(math.floor(bounds_m[1] / h)) - pad)
        hi = (int(math.ceil(bounds_m[2] / h)) + pad, int(math.ceil(bounds_m[3] / h)) + pad)
        self.origin = lo
        """First node of the initial lattice (the limit of `check_extent` is relative to it)."""
        self.initial_shape = (hi[0] - lo[0], hi[1] - lo[1])
        """Nodes of the initial lattice per axis."""
        self.a0, self.b0 = lo
        na, nb = hi[0] - lo[0], hi[1] - lo[1]
        self.mu = np.zeros((na, nb, ncol))
        self.band = np.zeros((na, nb, BAND + 1, _SW))

    @property
    def shape(self) -> tuple[int, int]:
        return self.mu.shape[0], self.mu.shape[1]

    def ensure(self, a_lo: int, a_hi: int, b_lo: int, b_hi: int) -> None:
        """Grow (with a margin) so that nodes [a_lo, a_hi) x [b_lo, b_hi) exist."""
        na, nb = self.shape
        if a_lo >= self.a0 and b_lo >= self.b0 and a_hi <= self.a0 + na and b_hi <= self.b0 + nb:
            return
        pad = 16
        new_a0 = min(self.a0, a_lo - pad)
        new_b0 = min(self.b0, b_lo - pad)
        new_a1 = max(self.a0 + na, a_hi + pad)
        new_b1 = max(self.b0 + nb, b_hi + pad)
        mu = np.zeros((new_a1 - new_a0, new_b1 - new_b0, self.ncol))
        band = np.zeros((new_a1 - new_a0, new_b1 - new_b0, BAND + 1, _SW))
        sa, sb = self.a0 - new_a0, self.b0 - new_b0
        mu[sa : sa + na, sb : sb + nb] = self.mu
        band[sa : sa + na, sb : sb + nb] = self.band
        self.mu, self.band, self.a0, self.b0 = mu, band, new_a0, new_b0

    def check_extent(self, X: FloatArray) -> None:
        """Refuse points absurdly far from the map (the lattice would have to grow without
        bound); the limit is generous: four times the initial lattice on each side."""
        b = self.basis
        na, nb = self.initial_shape
        ia, ib = b.node(X[:, 0]), b.node(X[:, 1])
        far = ((ia < self.origin[0] - 4 * na) | (ia > self.origin[0] + 5 * na)
               | (ib < self.origin[1] - 4 * nb) | (ib > self.origin[1] + 5 * nb))
        if far.any():
            p = X[np.flatnonzero(far)[0]]
            raise ValueError(f"point ({p[0]:g}, {p[1]:g}) lies far outside the map")

    # ------------------------------------------------------------------- mean weights

    def mu_block(self, a_lo: int, a_hi: int, b_lo: int, b_hi: int) -> FloatArray:
        """Copy of mu over the nodes [a_lo, a_hi) x [b_lo, b_hi); zero where not allocated."""
        out = np.zeros((a_hi - a_lo, b_hi - b_lo, self.ncol))
        na, nb = self.shape
        ia0, ia1 = max(a_lo - self.a0, 0), min(a_hi - self.a0, na)
        ib0, ib1 = max(b_lo - self.b0, 0), min(b_hi - self.b0, nb)
        if ia0 < ia1 and ib0 < ib1:
            out[ia0 + self.a0 - a_lo : ia1 + self.a0 - a_lo,
                ib0 + self.b0 - b_lo : ib1 + self.b0 - b_lo] = self.mu[ia0:ia1, ib0:ib1]
        return out

    def add_to_mu(self, a0: int, b0: int, dmu: FloatArray) -> None:
        """mu += dmu (na, nb, ncol) over the nodes from (a0, b0)."""
        n_a, n_b = dmu.shape[0], dmu.shape[1]
        self.ensure(a0, a0 + n_a, b0, b0 + n_b)
        self.mu[a0 - self.a0 : a0 - self.a0 + n_a, b0 - self.b0 : b0 - self.b0 + n_b] += dmu

    def field_at_points(self, P: FloatArray, deriv: bool = False
                        ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """phi(P)^T mu per column (n, ncol), and (if deriv) its x / y derivatives."""
        n = P.shape[0]
        out = np.zeros((n, self.ncol))
        gx = np.zeros((n, self.ncol)) if deriv else out
        gy = np.zeros((n, self.ncol)) if deriv else out
        if n == 0:
            return out, gx, gy
        b = self.basis
        ia, ex = b.patch(P[:, 0])
        ib, ey = b.patch(P[:, 1])
        na, nb = self.shape
        ar = np.arange(PATCH)
        step = 4096
        patches = self._patches()
        for s in range(0, n, step):
            sl = slice(s, s + step)
            ra, rb = ia[sl] - self.a0, ib[sl] - self.b0
            if (ra.min() >= 0 and ra.max() + PATCH <= na and rb.min() >= 0
                    and rb.max() + PATCH <= nb):
                M = patches[ra, rb]  # (m, PATCH, PATCH, ncol), one block copy per point
            else:  # a patch reaches past the lattice: its missing nodes count as zero
                A = ra[:, None, None] + ar[None, :, None]
                B = rb[:, None, None] + ar[None, None, :]
                ok = (A >= 0) & (A < na) & (B >= 0) & (B < nb)
                M = self.mu[np.clip(A, 0, na - 1), np.clip(B, 0, nb - 1)] * ok[..., None]
            # contract one axis at a time: 5-7x faster than the three-operand einsum
            Mx = np.einsum("np,npqc->nqc", ex[sl], M)
            out[sl] = b.c * np.einsum("nq,nqc->nc", ey[sl], Mx)
            if deriv:
                u = (ia[sl, None] + ar[None, :]) * b.h
                v = (ib[sl, None] + ar[None, :]) * b.h
                dex = ex[sl] * (-2.0 * (P[sl, 0:1] - u) / b.lengthscale**2)
                dey = ey[sl] * (-2.0 * (P[sl, 1:2] - v) / b.lengthscale**2)
                gx[sl] = b.c * np.einsum("nq,nqc->nc", ey[sl],
                                         np.einsum("np,npqc->nqc", dex, M))
                gy[sl] = b.c * np.einsum("nq,nqc->nc", dey, Mx)
        return out, gx, gy

    def _patches(self) -> FloatArray:
        """A read-only view of mu as every node's PATCH x PATCH block: [a, b] is mu[a : a +
        PATCH, b : b + PATCH] (gathering a point's patch is then one block copy, ~5-10x faster
        than indexing its 121 nodes one by one)."""
        na, nb = self.shape
        s0, s1, s2 = self.mu.strides
        return as_strided(self.mu, (max(na - PATCH + 1, 0), max(nb - PATCH + 1, 0), PATCH,
                                    PATCH, self.ncol), (s0, s1, s0, s1, s2), writeable=False)

    def field_on_grid(self, xs: FloatArray, ys: FloatArray
                      ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """phi^T mu per column on the grid and its derivatives, shape (len(ys), len(xs), ncol)
        (separable products)."""
        shape = (ys.size, xs.size, self.ncol)
        if xs.size == 0 or ys.size == 0:
            z = np.zeros(shape)
            return z, z.copy(), z.copy()
        b = self.basis
        a_lo, a_hi = int(b.node(xs).min()) - HALF, int(b.node(xs).max()) + HALF + 1
        b_lo, b_hi = int(b.node(ys).min()) - HALF, int(b.node(ys).max()) + HALF + 1
        M = self.mu_block(a_lo, a_hi, b_lo, b_hi)
        Ex, dEx = b.axis_and_derivative(xs, a_lo, a_hi - a_lo)
        Ey, dEy = b.axis_and_derivative(ys, b_lo, b_hi - b_lo)
        f = np.empty(shape)
        gx = np.empty(shape)
        gy = np.empty(shape)
        for k in range(self.ncol):
            MEy = M[:, :, k] @ Ey.T  # (na, ny)
            f[:, :, k] = b.c * (Ex @ MEy).T
            gx[:, :, k] = b.c * (dEx @ MEy).T
            gy[:, :, k] = b.c * (Ex @ (M[:, :, k] @ dEy.T)).T
        return f, gx, gy

    # ------------------------------------------------------------------- the band of P

    def band_update(self, X: FloatArray, sign: float) -> None:
        """band += sign phi phi^T / sigma_n^2 summed over the points, as one dense product per
        tile of the lattice.

        phi is separable (a bump is an x factor times a y factor), so over a tile's nodes
        band[a, b, da, db] = sum_i Ex_i(a) Ex_i(a + da) Ey_i(b) Ey_i(b + db - BAND): the
        product of a (k, A (BAND + 1)) and a (k, B STENCIL_WIDTH) matrix of per-axis products.
        Points are grouped by the tile (`BAND_TILE` nodes a side) of their patch's first node,
        so a group's nodes span at most BAND_TILE + PATCH - 1 per axis. Measured against one
        slice add of the 11 x 11 x 11 x 21 stencil per point (studies/speed26/band_update.py):
        32 points in an 8 m region 3.5 -> 0.55 ms, 8 points 1.1 -> 0.5 ms; the same band up to
        round-off (tests/test_localgp.py checks it against Phi^T Phi). A group's temporaries
        are ~7 KB per point and ~2.5 MB for its block (and its scaled copy)."""
        b = self.basis
        ia, ex = b.patch(X[:, 0])
        ib, ey = b.patch(X[:, 1])
        self.ensure(int(ia.min()) - BAND, int(ia.max()) + PATCH + BAND,
                    int(ib.min()) - BAND, int(ib.max()) + PATCH + BAND)
        scale = sign * b.c**2 / self.noise_var
        ta, tb = ia // BAND_TILE, ib // BAND_TILE
        order = np.lexsort((tb, ta))
        cuts = np.flatnonzero((np.diff(ta[order]) != 0) | (np.diff(tb[order]) != 0)) + 1
        offsets = np.arange(PATCH)
        for group in np.split(order, cuts):
            k = group.size
            a_lo, b_lo = int(ia[group].min()), int(ib[group].min())
            na = int(ia[group].max()) - a_lo + PATCH
            nb = int(ib[group].max()) - b_lo + PATCH
            rows = np.arange(k)[:, None]
            # each point's axis factors over the group's nodes, with room for the offsets
            fx = np.zeros((k, na + BAND))
            fx[rows, (ia[group] - a_lo)[:, None] + offsets] = ex[group]
            fy = np.zeros((k, nb + 2 * BAND))
            fy[rows, BAND + (ib[group] - b_lo)[:, None] + offsets] = ey[group]
            ax = fx[:, :na, None] * sliding_window_view(fx, BAND + 1, axis=1)[:, :na, :]
            by = fy[:, BAND : BAND + nb, None] * sliding_window_view(fy, _SW, axis=1)[:, :nb, :]
            block = (ax.reshape(k, -1).T @ by.reshape(k, -1)).reshape(na, BAND + 1, nb, _SW)
            a, c = a_lo - self.a0, b_lo - self.b0
            self.band[a : a + na, c : c + nb] += scale * block.transpose(0, 2, 1, 3)

    def precision(self, a0: int, b0: int, n: int) -> FloatArray:
        """P_WW = I + (data part) over the window's n x n nodes, from the band, in Fortran
        order: LAPACK's (potrf, scipy's cholesky) then factors it in place, where a C-ordered
        400 x 400 matrix was first copied into Fortran order (potrf 3.7 -> 1.3 ms, the same
        values in, the same factor out)."""
        self.ensure(a0, a0 + n, b0, b0 + n)
        NB = self.shape[1]
        flat_uv, rel = _window_gather(n, NB)
        base = ((a0 - self.a0) * NB + (b0 - self.b0)) * (BAND + 1) * _SW
        flat = np.zeros(n**4)
        flat[flat_uv] = np.take(self.band.reshape(-1), base + rel)
        P = flat.reshape(n * n, n * n, order="F")
        P[np.diag_indices_from(P)] += 1.0
        return P

    def memory_bytes(self) -> dict[str, int]:
        return {"band": int(self.band.nbytes), "mu": int(self.mu.nbytes)}


_GATHER: dict[tuple[int, int], tuple[IntArray, IntArray]] = {}


def _window_gather(n: int, NB: int) -> tuple[IntArray, IntArray]:
    """Flat indices into P_WW (n^2 x n^2, Fortran order) and, relative to the window's first
    node, into the flattened band of a lattice NB nodes wide, for every pair of window nodes
    within the band."""
    key = (n, NB)
    if key not in _GATHER:
        u, v, sa, sb, da, db = _window_pairs(n)
        rel = ((sa * NB + sb) * (BAND + 1) + da) * _SW + db
        _GATHER[key] = (u + v * (n * n), rel)
        while len(_GATHER) > 8:
            del _GATHER[next(iter(_GATHER))]
    return _GATHER[key]


_PAIRS: dict[int, tuple[IntArray, IntArray, IntArray, IntArray, IntArray, IntArray]] = {}


def _window_pairs(n: int) -> tuple[IntArray, IntArray, IntArray, IntArray, IntArray, IntArray]:
    """For an n x n window: flat (row, col) index pairs of P_WW within the band, and where each
    value lives in the half stencil (node a, node b relative to the window, da, db + BAND)."""
    if n not in _PAIRS:
        ga, gb = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        a, b = ga.ravel(), gb.ravel()
        da = a[None, :] - a[:, None]
        db = b[None, :] - b[:, None]
        ok = (np.abs(da) <= BAND) & (np.abs(db) <= BAND)
        u, v = np.nonzero(ok)
        dA, dB = da[u, v], db[u, v]
        fwd = dA >= 0
        src_a = np.where(fwd, a[u], a[v])
        src_b = np.where(fwd, b[u], b[v])
        sa = np.where(fwd, dA, -dA)
        sb = np.where(fwd, dB, -dB) + BAND
        _PAIRS[n] = (u.astype(np.int64), v.astype(np.int64), src_a.astype(np.int64),
                     src_b.astype(np.int64), sa.astype(np.int64), sb.astype(np.int64))
    return _PAIRS[n]
