"""The window solver: keeps the mean weights mu the solution of P mu = eta, window by window.

Block Gauss-Seidel with large blocks (see the package docstring): a window's weights are solved
exactly with the weights around it held fixed (`solve_window`, or `refresh` with a hot
window's Sigma_W); new observations enter a hot window by the exact rank-k Kalman / Woodbury
update (`kalman`); large innovations are carried on to the neighbouring windows (`propagate`).
`incremental` and `bulk` apply one processed batch of changes (from the update queue) to the
data store, the precision band, the hot windows, mu and the tracked sets, in an order that
keeps them all describing the same data.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_solve, cholesky

from sar_viz.estimator.localgp.basis import BAND, HALF, LATTICE_PER_LENGTHSCALE, LatticeBasis
from sar_viz.estimator.localgp.lattice import Lattice
from sar_viz.estimator.localgp.prior import PriorColumns
from sar_viz.estimator.localgp.settings import LocalGPSettings
from sar_viz.estimator.localgp.store import DataStore
from sar_viz.estimator.localgp.tracked import TrackedSets
from sar_viz.estimator.localgp.windows import HotWindow, HotWindows, rank_update

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

EdgeChange = tuple[float, float, float, float]
"""Bound on a window's mean change on each side: (low x, high x, low y, high y)."""


class WindowSolver:
    """Applies batches of changes to the model and keeps mu solved near them."""

    def __init__(self, basis: LatticeBasis, noise_var: float, settings: LocalGPSettings,
                 store: DataStore, lattice: Lattice, prior: PriorColumns,
                 windows: HotWindows, tracked: TrackedSets, stats: dict[str, int]) -> None:
        """The parts it updates: `store` (the data), `lattice` (mu and the band), `windows`
        (the hot windows' covariances), `tracked` (the tracked sets); `prior` turns targets
        into right-hand sides; `stats` counts the expensive operations."""
        self.basis = basis
        self.noise_var = noise_var
        self.settings = settings
        self._store = store
        self._lattice = lattice
        self._prior = prior
        self._windows = windows
        self._tracked = tracked
        self._stats = stats
        self._ncol = prior.ncol
        self._pending_propagation: list[tuple[int, int, EdgeChange]] = []
        self._last_edge_change: EdgeChange = (0.0, 0.0, 0.0, 0.0)
        self._node_axis_cache: FloatArray | None = None

    # ------------------------------------------------------------------ window steps

    def _window_residual(self, a0: int, b0: int, n: int
                         ) -> tuple[FloatArray, int, FloatArray, FloatArray]:
        """r_W = eta_W - (P mu)_W for the window nodes, from the data near it.

        Returns (r (n^2, ncol), number of data touching W, their axis factors vs W)."""
        b = self.basis
        X, yd = self._store.touching(a0, a0 + n, b0, b0 + n)
        mu_w = self._lattice.mu_block(a0, a0 + n, b0, b0 + n)
        r = -mu_w.reshape(n * n, self._ncol)
        if X.shape[0] == 0:
            return r, 0, np.zeros((0, n)), np.zeros((0, n))
        # the full mean at these data, separably over the window plus twice the patch reach
        M = self._lattice.mu_block(a0 - BAND, a0 + n + BAND, b0 - BAND, b0 + n + BAND)
        Fx = b.axis(X[:, 0], a0 - BAND, n + 2 * BAND)
        Fy = b.axis(X[:, 1], b0 - BAND, n + 2 * BAND)
        f = np.stack([b.c * np.sum((Fx @ M[:, :, k]) * Fy, axis=1) for k in range(self._ncol)],
                     axis=1)
        resid = (self._prior.targets(yd) - f) / self.noise_var
        Ex = b.c * Fx[:, BAND : BAND + n]
        Ey = Fy[:, BAND : BAND + n]
        for k in range(self._ncol):
            r[:, k] += ((Ex * resid[:, k : k + 1]).T @ Ey).ravel()
        return r, X.shape[0], Ex, Ey

    def _apply_dmu(self, a0: int, b0: int, n: int, dmu_flat: FloatArray) -> None:
        """mu_W += dmu, with the tracked sets and other windows told."""
        dmu = dmu_flat.reshape(n, n, self._ncol)
        self._lattice.add_to_mu(a0, b0, dmu)
        self._tracked.update_mean(a0, b0, dmu)
        # |phi^T dmu| <= c (sum_p exp(-(p h)^2 / l^2))^2 max|dmu| ~ c pi (l / h)^2 max|dmu|,
        # with max|dmu| over the part of the change that couples to the other window
        k = self.basis.c * math.pi * LATTICE_PER_LENGTHSCALE**2
        amax = np.abs(dmu).max(axis=2)
        for w in self._windows:
            if (w.a0, w.b0) == (a0, b0):
                continue
            i0, i1 = max(w.a0 - BAND - a0, 0), min(w.a0 + w.n + BAND - a0, n)
            j0, j1 = max(w.b0 - BAND - b0, 0), min(w.b0 + w.n + BAND - b0, n)
            if i0 < i1 and j0 < j1:
                w.dirt_m += k * float(amax[i0:i1, j0:j1].max())

    def solve_window(self, a0: int, b0: int, n: int) -> float:
        """One exact Gauss-Seidel step on the window (weights outside held fixed).

        Chooses the data-space form (push-through, O(m^3) for m data touching W) when the
        window has few data, else the weight-space form (O(n^6 / 3)). Returns max |d mu|."""
        r, m, Ex, Ey = self._window_residual(a0, b0, n)
        if m == 0:
            dmu = r  # P_WW = I
        elif m < n * n:
            # delta = P^-1 r = r - Phi^T (Phi Phi^T + s I)^-1 Phi r   (Woodbury, s = noise var)
            Kw = (Ex @ Ex.T) * (Ey @ Ey.T)
            Kw[np.diag_indices_from(Kw)] += self.noise_var
            L = cholesky(Kw, lower=True, check_finite=False)
            rm = r.reshape(n, n, self._ncol)
            Phr = np.stack([np.sum((Ex @ rm[:, :, k]) * Ey, axis=1) for k in range(self._ncol)],
                           axis=1)
            beta = cho_solve((L, True), Phr, check_finite=False)
            dmu = r.copy()
            for k in range(self._ncol):
                dmu[:, k] -= ((Ex * beta[:, k : k + 1]).T @ Ey).ravel()
        else:
            P = self._lattice.precision(a0, b0, n)
            dmu = cho_solve((cholesky(P, lower=True, check_finite=False), True), r,
                            check_finite=False)
        self._stats["bulk_solves"] += 1
        self._apply_dmu(a0, b0, n, dmu)
        self._last_edge_change = self._edge_change(dmu, n)
        return float(np.abs(dmu).max()) if dmu.size else 0.0

    def _edge_change(self, dmu_flat: FloatArray, n: int) -> EdgeChange:
        """Bound on the mean change on each side (low x, high x, low y, high y) of a window
        from a weight change dmu: the largest |dmu| in the outer HALF + 1 rings of that side."""
        if dmu_flat.size == 0:
            return (0.0, 0.0, 0.0, 0.0)
        # the mean change itself at the window's nodes (separable), worst column per column
        E = self._node_axis(n)
        d = dmu_flat.reshape(n, n, self._ncol)
        f = np.abs(np.stack([self.basis.c * (E @ d[:, :, k] @ E.T) for k in range(self._ncol)],
                            axis=-1))
        if self._ncol == 2:  # the data-mean column enters scaled by the prior mean
            a = f[:, :, 0] + abs(self._prior.mean_value) * f[:, :, 1]
        else:
            a = f[:, :, 0]
        r = 2
        return (float(a[:r].max()), float(a[-r:].max()),
                float(a[:, :r].max()), float(a[:, -r:].max()))

    def _node_axis(self, n: int) -> FloatArray:
        """Axis factors of the window's own node positions against its nodes (n, n)."""
        if self._node_axis_cache is None or self._node_axis_cache.shape[0] != n:
            nodes = np.arange(n, dtype=np.float64) * self.basis.h
            self._node_axis_cache = self.basis.axis(nodes, 0, n)
        return self._node_axis_cache

    def propagate(self, a0: int, b0: int, edge: EdgeChange) -> None:
        """Gauss-Seidel steps on the windows next to (a0, b0) on each side where the mean
        changed by more than `propagate_tol` near the edge, repeated outwards (at most
        `max_propagation` steps per update). Only large innovations (a datum far from what the
        map predicted) reach that far; ordinary updates stay inside their window."""
        st = self.settings
        n = st.window
        step = n - 2 * HALF - 1
        todo = [(a0, b0, edge)]
        seen = {(a0, b0)}
        solves = 0
        while todo and solves < st.max_propagation:
            ca, cb, e = todo.pop(0)
            for side, (da, db) in enumerate(((-step, 0), (step, 0), (0, -step), (0, step))):
                if e[side] <= st.propagate_tol:
                    continue
                key = (ca + da, cb + db)
                if key in seen or solves >= st.max_propagation:
                    continue
                seen.add(key)
                self.solve_window(key[0], key[1], n)
                self._stats["propagations"] += 1
                solves += 1
                todo.append((key[0], key[1], self._last_edge_change))

    def _note_edge(self, w: HotWindow, dmu: FloatArray) -> None:
        """Queue a propagation from w if dmu moved the mean near its edge."""
        edge = self._edge_change(dmu, w.n)
        if max(edge) > self.settings.propagate_tol:
            self._pending_propagation.append((w.a0, w.b0, edge))

    def refresh(self, w: HotWindow) -> None:
        """Make mu_W the exact window solution again (one Gauss-Seidel step with Sigma_W)."""
        self._windows.fold_pending(w)
        r, _, _, _ = self._window_residual(w.a0, w.b0, w.n)
        dmu = w.sigma @ r
        self._apply_dmu(w.a0, w.b0, w.n, dmu)
        self._note_edge(w, dmu)
        w.dirt_m = 0.0
        self._stats["refreshes"] += 1

    def kalman(self, w: HotWindow, X: FloatArray, T: FloatArray, signs: FloatArray) -> None:
        """Add (sign +1) or remove (sign -1) observations in the hot window w: exact rank-k
        update of Sigma_W and of mu_W (Woodbury / Kalman), innovations against the full mean."""
        Phi = w.phi(self.basis, X)  # (k, n^2)
        Z = w.sigma @ Phi.T  # (n^2, k)
        C = Phi @ Z + np.diag(signs * self.noise_var)
        f, _, _ = self._lattice.field_at_points(X)
        Cinv = np.asarray(np.linalg.inv(C), dtype=np.float64)
        G = Z @ Cinv
        dmu = G @ (T - f)
        self._apply_dmu(w.a0, w.b0, w.n, dmu)
        self._note_edge(w, dmu)
        rank_update(w.sigma, G, Z)
        self._tracked.update_var(w, Z, Cinv)
        self._tracked.recompute_near(w, X)
        self._stats["kalman_updates"] += 1

    # --------------------------------------------------------------- applying batches

    def _clusters(self, X: FloatArray) -> list[IntArray]:
        """Greedy clusters of points within a window's inner half-width of a seed point (a
        robot's footprint is one cluster)."""
        r = 0.5 * (self.settings.window - 2 * self.settings.inner_margin) * self.basis.h
        left = np.arange(X.shape[0])
        out: list[IntArray] = []
        while left.size:
            d = np.max(np.abs(X[left] - X[left[0]]), axis=1)
            take = d <= r
            out.append(left[take])
            left = left[~take]
        return out

    def incremental(self, X: FloatArray, y: FloatArray, ids: IntArray, signs: FloatArray,
                    now: int) -> None:
        """Small batches (removals, target changes, additions, in this order) made in the
        `update` call `now`: points grouped by the hot window that takes them; per group, in
        this order, so that the data store, the band and every window covariance always
        describe the same data: refresh the owner if its neighbourhood changed, store the
        group's changes, update the band, fold them into the other hot windows' covariances,
        Kalman-update the owner (mean weights, covariance, tracked variances)."""
        b = self.basis
        ia, ib = b.node(X[:, 0]), b.node(X[:, 1])
        groups: dict[tuple[int, int], list[int]] = {}
        for cl in self._clusters(X):
            w = self._windows.owner(ia[cl], ib[cl], now)
            groups.setdefault((w.a0, w.b0), []).extend(int(i) for i in cl)
        T = self._prior.targets(y)
        for (a0, b0), idx in groups.items():
            sel = np.asarray(idx)
            rem, add = sel[signs[sel] < 0], sel[signs[sel] > 0]
            chg = sel[signs[sel] == 0]
            if rem.size:
                # Downdating a covariance by rank-k is unstable (errors grow ~10x per batch of
                # replacements), so removals rebuild: drop every hot window the removed
                # points touch; the owner is rebuilt from the band without them.
                self._store.apply(X[rem], y[rem], ids[rem], signs[rem])
                self._lattice.band_update(X[rem], -1.0)
                ra, rb = b.node(X[rem, 0]), b.node(X[rem, 1])
                self._windows.drop_touching(int(ra.min()) - HALF, int(ra.max()) + HALF + 1,
                                            int(rb.min()) - HALF, int(rb.max()) + HALF + 1)
                self._windows.drop_with_pending_removals()
            w_or_none = self._windows.get((a0, b0))
            w = w_or_none if w_or_none is not None else self._windows.build(a0, b0)
            self._windows.materialize(w)
            self._windows.use((a0, b0))
            w.last_used = now
            if w.dirt_m == math.inf or w.dirt_m > self.settings.refresh_tol:
                # a window never solved (new, or rebuilt after a removal) always is
                self.refresh(w)
            else:
                self._windows.fold_pending(w)
            if rem.size:
                self._tracked.rescratch_near_removed(X[rem])
            if chg.size:
                # eta_W changes by Phi^T dT / s: mu_W (the exact window solution) by Sigma_W of it
                old = self._store.apply(X[chg], y[chg], ids[chg], signs[chg])
                dT = self._prior.targets(y[chg]) - self._prior.targets(old)
                Phi = w.phi(b, X[chg])
                self._apply_dmu(w.a0, w.b0, w.n, w.sigma @ (Phi.T @ dT) / self.noise_var)
            if add.size == 0:
                continue
            self._store.apply(X[add], y[add], ids[add], signs[add])
            self._lattice.band_update(X[add], 1.0)
            ia_add, ib_add = ia[add], ib[add]
            X_add, s_add = X[add], signs[add]
            # the node box the points' patches reach, once for all the windows told
            reach = (int(ia_add.min()) - HALF, int(ia_add.max()) + HALF + 1,
                     int(ib_add.min()) - HALF, int(ib_add.max()) + HALF + 1)
            for key, other in self._windows.items():
                if other is not w and not self._windows.defer(other, X_add, s_add, ia_add,
                                                              ib_add, now, reach):
                    self._windows.drop(key)
            self.kalman(w, X[add], T[add], signs[add])
        while self._pending_propagation:
            a0, b0, edge = self._pending_propagation.pop(0)
            self.propagate(a0, b0, edge)

    def bulk(self, X: FloatArray, y: FloatArray, ids: IntArray, signs: FloatArray) -> None:
        """Many changes at once: store them, update the band, drop the windows they touch,
        then Gauss-Seidel sweeps over windows tiling the points' bounding box."""
        self._store.apply(X, y, ids, signs)
        for s in (-1.0, 1.0):
            part = signs == s
            if part.any():
                self._lattice.band_update(X[part], s)
        b = self.basis
        n = self.settings.window
        m = self.settings.inner_margin
        ia, ib = b.node(X[:, 0]), b.node(X[:, 1])
        a_lo, a_hi = int(ia.min()) - HALF - m, int(ia.max()) + HALF + m + 1
        b_lo, b_hi = int(ib.min()) - HALF - m, int(ib.max()) + HALF + m + 1
        self._windows.drop_touching(a_lo - BAND, a_hi + BAND, b_lo - BAND, b_hi + BAND)
        # windows overlapping by 2 HALF + 1 nodes: every weight is solved in some window
        # with at least HALF nodes of margin on the side facing its neighbour
        stride = n - 2 * HALF - 1
        starts_a = list(range(a_lo - HALF, a_hi - HALF, stride))
        starts_b = list(range(b_lo - HALF, b_hi - HALF, stride))
        order = [(a, c) for a in starts_a for c in starts_b]
        for sweep in range(self.settings.bulk_sweeps):
            change = 0.0
            for a0, b0 in (order if sweep % 2 == 0 else order[::-1]):
                change = max(change, self.solve_window(a0, b0, n))
            if change * b.c * math.pi * LATTICE_PER_LENGTHSCALE**2 < 1e-4:
                break
        # variances of the tracked sets from scratch inside the box
        self._tracked.rescratch_box((a_lo - HALF) * b.h, (b_lo - HALF) * b.h,
                                    (a_hi + HALF) * b.h, (b_hi + HALF) * b.h)
