"""Tracked point sets: mean, gradient and variance kept up to date on fixed grids and points.

Display grids, metrics grids and candidate targets are read every step; computing their
variance from scratch each time would cost O(n_t^3) per tile. So each set is tracked: its mean
and gradient move with every change of mu (`update_mean`), its variance with every window
update by the rank-k formula var -= diag(Phi_g Z C^-1 Z^T Phi_g^T), Z = Sigma_W Phi_new^T
(`update_var`), recomputed from the window model within 1.5 l of new data (`recompute_near`)
and from scratch near removed points (`rescratch_near_removed`).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sar_viz.estimator.gp import as_points
from sar_viz.estimator.localgp.basis import HALF, PATCH, LatticeBasis, patch_reach
from sar_viz.estimator.localgp.lattice import Lattice
from sar_viz.estimator.localgp.windows import HotWindow

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
K = TypeVar("K")
V = TypeVar("V")

POINT_CACHE = b"point-cache"
"""Key of the tracked set behind `TrackedSets.points_index` (`LocalGP.points_mean_var`)."""
FACTOR_CACHE = 96
"""Axis factors kept per tracked set (see `TrackedSets._grid_factors`); ~20 KB each for the
cell-centre grid of a 100 m map against a 20-node window."""
RECOMPUTE_LENGTHSCALES = 1.5
"""Tracked variances within this many lengthscales of new data are recomputed from the
window model instead of decremented (see `TrackedSets.recompute_near`)."""


@dataclass
class TrackedSet:
    """Mean, gradient and variance of the GP kept up to date on a fixed point set.

    A grid (xs, ys) stores fields of shape (len(ys), len(xs)) (image layout); a point set stores
    fields of shape (n,). `f` holds phi^T mu per right-hand side, `gx`/`gy` its gradient.
    """

    xs: FloatArray
    ys: FloatArray
    grid: bool
    var: FloatArray
    f: FloatArray
    gx: FloatArray
    gy: FloatArray
    permanent: bool = False
    """Never dropped for a newer set (display and metrics grids)."""
    with_var: bool = True
    """The variance is kept too (False: mean and gradient only; `var` is empty)."""
    nodes_x: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    nodes_y: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    grid_factors: dict[tuple[int, int, int], tuple[slice, FloatArray, FloatArray]] = field(
        default_factory=dict, repr=False, compare=False)
    """A grid's axis factors against a window's nodes, by (axis, first node, nodes): a hot
    window takes many updates, each moving the mean and the variance of the same points
    (`TrackedSets._grid_factors`)."""
    point_factors: dict[tuple[int, int, int, int],
                        tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray]] = field(
        default_factory=dict, repr=False, compare=False)
    """The same for a point set, by the window's nodes (`TrackedSets._point_factors`)."""


def grid_axis(v: ArrayLike) -> FloatArray:
    """A grid axis as a finite contiguous float vector, or ValueError."""
    a = np.ascontiguousarray(np.asarray(v, dtype=float).ravel())
    if not np.all(np.isfinite(a)):
        raise ValueError("grid axes contain NaN or infinite values")
    return a


def _complex_keys(pts: FloatArray) -> NDArray[np.complex128]:
    """Points (n, 2) as complex numbers x + iy, exactly (both parts are copied, not computed)."""
    keys = np.empty(pts.shape[0], dtype=np.complex128)
    keys.real = pts[:, 0]
    keys.imag = pts[:, 1]
    return keys


def _grid_key(xs: FloatArray, ys: FloatArray) -> bytes:
    return b"g" + np.int64(xs.size).tobytes() + xs.tobytes() + ys.tobytes()


class TrackedSets:
    """The tracked point sets of one model (at most `max_tracked` that are not permanent)."""

    def __init__(self, basis: LatticeBasis, lattice: Lattice, max_tracked: int,
                 scratch_var: Callable[[FloatArray], FloatArray]) -> None:
        """`lattice` starts a set's mean and gradient, `scratch_var` its variance (and
        recomputes it near removed points)."""
        self.basis = basis
        self.max_tracked = max_tracked
        self._lattice = lattice
        self._scratch_var = scratch_var
        self._ncol = lattice.ncol
        self._sets: OrderedDict[bytes, TrackedSet] = OrderedDict()
        # the point cache's points as complex keys x + iy, sorted (NumPy orders complex
        # numbers lexicographically: real part, then imaginary), and each one's row
        self._pc_keys = np.zeros(0, dtype=np.complex128)
        self._pc_rows = np.zeros(0, dtype=np.int64)

    # ---------------------------------------------------------------- starting sets

    def grid(self, xs: FloatArray, ys: FloatArray) -> TrackedSet | None:
        """The tracked grid xs x ys, if it is tracked."""
        return self._sets.get(_grid_key(xs, ys))

    def track_grid(self, xs: ArrayLike, ys: ArrayLike, permanent: bool = False,
                   with_var: bool = True) -> TrackedSet:
        """Start (or keep) tracking mean, gradient and variance on the grid xs x ys."""
        xs_, ys_ = grid_axis(xs), grid_axis(ys)
        key = _grid_key(xs_, ys_)
        t = self._sets.get(key)
        if t is not None and (t.with_var or not with_var):
            self._sets.move_to_end(key)
            t.permanent = t.permanent or permanent
            return t
        f, gx, gy = self._lattice.field_on_grid(xs_, ys_)
        if with_var:
            P = np.stack(np.meshgrid(xs_, ys_), axis=-1).reshape(-1, 2)
            var = self._scratch_var(P).reshape(ys_.size, xs_.size)
        else:
            var = np.zeros((0, 0))
        t = TrackedSet(xs_, ys_, True, var, f, gx, gy, permanent, with_var,
                       self.basis.node(xs_), self.basis.node(ys_))
        self._store(key, t)
        return t

    def track_points(self, P: ArrayLike, permanent: bool = False) -> TrackedSet:
        """Start (or keep) tracking mean, gradient and variance at the points P (n, 2)."""
        pts = np.ascontiguousarray(as_points(P, "P"))
        key = b"p" + pts.tobytes()
        t = self._sets.get(key)
        if t is not None:
            self._sets.move_to_end(key)
            t.permanent = t.permanent or permanent
            return t
        f, gx, gy = self._lattice.field_at_points(pts, deriv=True)
        t = TrackedSet(pts[:, 0].copy(), pts[:, 1].copy(), False, self._scratch_var(pts), f,
                       gx, gy, permanent, True, self.basis.node(pts[:, 0]),
                       self.basis.node(pts[:, 1]))
        self._store(key, t)
        return t

    def points_index(self, pts: FloatArray) -> tuple[TrackedSet, IntArray]:
        """(the point cache, indices of pts in it): points asked for repeatedly, also as
        changing subsets, share one tracked set; the missing ones are added.

        A point is found by a sorted search of its complex key x + iy (equal exactly when
        both coordinates are, as a dict of (x, y) pairs would find it): the candidate targets
        are ~1000-2500 points asked for at every assignment, where one dict look-up each
        cost ~1.5 ms a call on `large_area`."""
        t = self._sets.get(POINT_CACHE)
        if t is None:
            self._pc_keys = np.zeros(0, dtype=np.complex128)
            self._pc_rows = np.zeros(0, dtype=np.int64)
        keys = _complex_keys(pts)
        found, idx = self._pc_lookup(keys)
        if not found.all():
            new = np.unique(np.ascontiguousarray(pts[~found]), axis=0)
            f, gx, gy = self._lattice.field_at_points(new, deriv=True)
            var = self._scratch_var(new)
            if t is None:
                t = TrackedSet(new[:, 0].copy(), new[:, 1].copy(), False, var, f, gx, gy, True,
                               True, self.basis.node(new[:, 0]), self.basis.node(new[:, 1]))
                base = 0
            else:
                base = t.xs.size
                t = TrackedSet(np.concatenate([t.xs, new[:, 0]]),
                               np.concatenate([t.ys, new[:, 1]]),
                               False, np.concatenate([t.var, var]), np.concatenate([t.f, f]),
                               np.concatenate([t.gx, gx]), np.concatenate([t.gy, gy]), True,
                               True, np.concatenate([t.nodes_x, self.basis.node(new[:, 0])]),
                               np.concatenate([t.nodes_y, self.basis.node(new[:, 1])]))
            all_keys = np.concatenate([self._pc_keys, _complex_keys(new)])
            all_rows = np.concatenate([self._pc_rows, base + np.arange(new.shape[0])])
            order = np.argsort(all_keys, kind="stable")
            self._pc_keys, self._pc_rows = all_keys[order], all_rows[order]
            self._sets[POINT_CACHE] = t
            found, idx = self._pc_lookup(keys)
        return self._sets[POINT_CACHE], idx

    def _pc_lookup(self, keys: NDArray[np.complex128]) -> tuple[NDArray[np.bool_], IntArray]:
        """(which keys the point cache holds, their rows there; 0 where not held)."""
        if self._pc_keys.size == 0:
            return np.zeros(keys.size, dtype=bool), np.zeros(keys.size, dtype=np.int64)
        pos = np.minimum(np.searchsorted(self._pc_keys, keys), self._pc_keys.size - 1)
        found = self._pc_keys[pos] == keys
        return found, np.where(found, self._pc_rows[pos], 0)

    def _store(self, key: bytes, t: TrackedSet) -> None:
        self._sets[key] = t
        transient = [k for k, v in self._sets.items() if not v.permanent]
        while len(transient) > self.max_tracked:
            del self._sets[transient.pop(0)]

    # ------------------------------------------------------------- keeping them current

    def _grid_factors(self, t: TrackedSet, axis: int, a0: int, n: int
                      ) -> tuple[slice, FloatArray, FloatArray]:
        """(the grid coordinates on `axis` (0: x, 1: y) whose patch reaches the nodes
        [a0, a0 + n), their axis factors and derivatives against those nodes): the arrays
        `basis.axis_and_derivative` gives, computed once per set and window side (read only)."""
        key = (axis, a0, n)
        hit = t.grid_factors.get(key)
        if hit is None:
            nodes, coords = (t.nodes_x, t.xs) if axis == 0 else (t.nodes_y, t.ys)
            sl = patch_reach(nodes, a0, n)
            E, dE = self.basis.axis_and_derivative(coords[sl], a0, n)
            hit = (sl, E, dE)
            _remember(t.grid_factors, key, hit)
        return hit

    def _point_factors(self, t: TrackedSet, a0: int, na: int, b0: int, nb: int
                       ) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """(the points whose patch overlaps the nodes [a0, a0 + na) x [b0, b0 + nb), their x
        factors and derivatives, their y factors and derivatives), cached like
        `_grid_factors`."""
        key = (a0, na, b0, nb)
        hit = t.point_factors.get(key)
        if hit is None:
            sel = np.flatnonzero((t.nodes_x + HALF >= a0) & (t.nodes_x - HALF < a0 + na)
                                 & (t.nodes_y + HALF >= b0) & (t.nodes_y - HALF < b0 + nb))
            Ex, dEx = self.basis.axis_and_derivative(t.xs[sel], a0, na)
            Ey, dEy = self.basis.axis_and_derivative(t.ys[sel], b0, nb)
            hit = (sel, Ex, dEx, Ey, dEy)
            _remember(t.point_factors, key, hit)
        return hit

    def update_mean(self, a_lo: int, b_lo: int, dmu: FloatArray) -> None:
        """Add the effect of a change dmu (na, nb, ncol) of the weights at nodes from
        (a_lo, b_lo) to every tracked set."""
        b = self.basis
        na, nb = dmu.shape[0], dmu.shape[1]
        for t in self._sets.values():
            if t.grid:
                sx, Ex, dEx = self._grid_factors(t, 0, a_lo, na)
                sy, Ey, dEy = self._grid_factors(t, 1, b_lo, nb)
                if sx.stop <= sx.start or sy.stop <= sy.start:
                    continue
                for k in range(self._ncol):
                    MEy = dmu[:, :, k] @ Ey.T
                    t.f[sy, sx, k] += b.c * (Ex @ MEy).T
                    t.gx[sy, sx, k] += b.c * (dEx @ MEy).T
                    t.gy[sy, sx, k] += b.c * (Ex @ (dmu[:, :, k] @ dEy.T)).T
            else:
                sel, Ex, dEx, Ey, dEy = self._point_factors(t, a_lo, na, b_lo, nb)
                if sel.size == 0:
                    continue
                for k in range(self._ncol):
                    EM = Ex @ dmu[:, :, k]
                    t.f[sel, k] += b.c * np.sum(EM * Ey, axis=1)
                    t.gx[sel, k] += b.c * np.sum((dEx @ dmu[:, :, k]) * Ey, axis=1)
                    t.gy[sel, k] += b.c * np.sum(EM * dEy, axis=1)

    def update_var(self, w: HotWindow, Z: FloatArray, Cinv: FloatArray) -> None:
        """var -= diag(Phi_g Z C^-1 Z^T Phi_g^T) for the tracked points near window w."""
        b = self.basis
        n = w.n
        k = Z.shape[1]
        Zm = Z.reshape(n, n, k)
        # up to two patches wide `axis` is the factors of `axis_and_derivative`: cached
        dense = n <= 2 * PATCH
        for t in self._sets.values():
            if not t.with_var:
                continue
            if t.grid:
                if dense:
                    sx, Ex, _ = self._grid_factors(t, 0, w.a0, n)
                    sy, Ey, _ = self._grid_factors(t, 1, w.b0, n)
                else:
                    sx = patch_reach(t.nodes_x, w.a0, n)
                    sy = patch_reach(t.nodes_y, w.b0, n)
                    Ex, Ey = b.axis(t.xs[sx], w.a0, n), b.axis(t.ys[sy], w.b0, n)
                if sx.stop <= sx.start or sy.stop <= sy.start:
                    continue
                Q = np.stack([b.c * (Ey @ (Ex @ Zm[:, :, j]).T) for j in range(k)], axis=-1)
                t.var[sy, sx] -= np.einsum("yxj,jl,yxl->yx", Q, Cinv, Q)
            else:
                if dense:
                    sel, Ex, _, Ey, _ = self._point_factors(t, w.a0, n, w.b0, n)
                else:
                    sel = np.flatnonzero(
                        (t.nodes_x + HALF >= w.a0) & (t.nodes_x - HALF < w.a0 + n)
                        & (t.nodes_y + HALF >= w.b0) & (t.nodes_y - HALF < w.b0 + n))
                    Ex, Ey = b.axis(t.xs[sel], w.a0, n), b.axis(t.ys[sel], w.b0, n)
                if sel.size == 0:
                    continue
                Q = np.stack([b.c * np.sum((Ex @ Zm[:, :, j]) * Ey, axis=1) for j in range(k)],
                             axis=-1)
                t.var[sel] -= np.einsum("pj,jl,pl->p", Q, Cinv, Q)

    def recompute_near(self, w: HotWindow, X: FloatArray) -> None:
        """Tracked variances close to new data, recomputed from the window model.

        The rank-k decrement carries the window model's error of the state *before* the update
        (outside weights held fixed: the variance of a prior-dominated point is underestimated
        by up to ~1e-4), which does not cancel where the new data make the variance small, so
        there the (accurate) updated window variance replaces it. Points whose patch is not
        inside the window keep the decrement."""
        b = self.basis
        r = RECOMPUTE_LENGTHSCALES * b.lengthscale
        n = w.n
        lo_x, hi_x = (w.a0 + HALF - 0.5) * b.h, (w.a0 + n - 1 - HALF + 0.5) * b.h
        lo_y, hi_y = (w.b0 + HALF - 0.5) * b.h, (w.b0 + n - 1 - HALF + 0.5) * b.h
        x0, x1 = max(float(X[:, 0].min()) - r, lo_x), min(float(X[:, 0].max()) + r, hi_x)
        y0, y1 = max(float(X[:, 1].min()) - r, lo_y), min(float(X[:, 1].max()) + r, hi_y)
        if x0 > x1 or y0 > y1:
            return
        for t in self._sets.values():
            if not t.with_var:
                continue
            if t.grid:
                jx = np.flatnonzero((t.xs >= x0) & (t.xs <= x1))
                jy = np.flatnonzero((t.ys >= y0) & (t.ys <= y1))
                if jx.size == 0 or jy.size == 0:
                    continue
                Ex = b.c * b.axis(t.xs[jx], w.a0, n)
                Ey = b.axis(t.ys[jy], w.b0, n)
                # var(x, y) = sum Ex[x,a] Ey[y,b] S[a,b,c,d] Ex[x,c] Ey[y,d], as GEMMs
                T1 = (Ex @ w.sigma.reshape(n, n**3)).reshape(jx.size, n, n, n)  # [x, b, c, d]
                T2 = np.matmul(Ex[:, None, None, :], T1)[:, :, 0, :]  # [x, b, d]
                V = np.sum((Ey[None, :, :] @ T2) * Ey[None, :, :], axis=2).T  # [y, x]
                # squared distance of each grid point [y, x] to the nearest new datum (the
                # axes broadcast: no meshgrid)
                d2 = np.min((t.xs[jx][None, :, None] - X[None, None, :, 0]) ** 2
                            + (t.ys[jy][:, None, None] - X[None, None, :, 1]) ** 2, axis=-1)
                near = d2 <= r * r
                sub = t.var[np.ix_(jy, jx)]
                sub[near] = V[near]
                t.var[np.ix_(jy, jx)] = sub
            else:
                sel = np.flatnonzero((t.xs >= x0) & (t.xs <= x1) & (t.ys >= y0) & (t.ys <= y1))
                if sel.size == 0:
                    continue
                P = np.column_stack([t.xs[sel], t.ys[sel]])
                d2 = np.min(np.sum((P[:, None, :] - X[None, :, :]) ** 2, axis=-1), axis=1)
                sel, P = sel[d2 <= r * r], P[d2 <= r * r]
                if sel.size == 0:
                    continue
                Phi = w.phi(b, P)
                # two operands: BLAS for Phi Sigma (the three-operand einsum loops in C, ~20x)
                t.var[sel] = np.einsum("ij,ij->i", Phi @ w.sigma, Phi)

    def rescratch_near_removed(self, X: FloatArray) -> None:
        """Tracked variances near removed points, recomputed from scratch (a removal raises
        the variance; the rank-k downdate is not used, see `WindowSolver.incremental`)."""
        r = 2.0 * self.basis.lengthscale + (HALF + 0.5) * self.basis.h
        x0, x1 = float(X[:, 0].min()) - r, float(X[:, 0].max()) + r
        y0, y1 = float(X[:, 1].min()) - r, float(X[:, 1].max()) + r
        self.rescratch_box(x0, y0, x1, y1)

    def rescratch_box(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Tracked variances inside [x0, x1] x [y0, y1], recomputed from scratch."""
        for t in self._sets.values():
            if not t.with_var:
                continue
            if t.grid:
                jx = np.flatnonzero((t.xs >= x0) & (t.xs <= x1))
                jy = np.flatnonzero((t.ys >= y0) & (t.ys <= y1))
                if jx.size and jy.size:
                    P = np.stack(np.meshgrid(t.xs[jx], t.ys[jy]), axis=-1).reshape(-1, 2)
                    t.var[np.ix_(jy, jx)] = self._scratch_var(P).reshape(jy.size, jx.size)
            else:
                sel = np.flatnonzero((t.xs >= x0) & (t.xs <= x1) & (t.ys >= y0) & (t.ys <= y1))
                if sel.size:
                    t.var[sel] = self._scratch_var(np.column_stack([t.xs[sel], t.ys[sel]]))

    def memory_bytes(self) -> int:
        return int(sum(t.var.nbytes + t.f.nbytes + t.gx.nbytes + t.gy.nbytes
                       for t in self._sets.values()))


def _remember(cache: dict[K, V], key: K, value: V) -> None:
    """cache[key] = value, the oldest entry dropped beyond `FACTOR_CACHE`."""
    if len(cache) >= FACTOR_CACHE:
        del cache[next(iter(cache))]
    cache[key] = value
