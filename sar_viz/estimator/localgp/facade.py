"""`LocalGP`: the local GP's public API, a thin facade over its parts.

It validates inputs, wires the parts together (each gets the settings and the collaborators it
needs, nothing more) and routes calls down to them:

- `DataStore` (store.py): the processed observations, by id and by place;
- `Lattice` (lattice.py): the mean weights mu and the precision band, read as phi^T mu;
- `PriorColumns` (prior.py): the prior mean as right-hand-side columns;
- `ScratchVariance` (scratch.py): variances from the data near a point;
- `TrackedSets` (tracked.py): mean, gradient and variance kept current on fixed point sets;
- `HotWindows` (windows.py): the windows whose covariance is kept;
- `WindowSolver` (solver.py): applies a batch of changes and keeps mu solved near them;
- `UpdateQueue` (queue.py): holds changes until their region is due.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sar_viz.estimator.gp import PriorMean, as_points
from sar_viz.estimator.localgp.basis import BAND, HALF, LATTICE_PER_LENGTHSCALE, LatticeBasis, rbf
from sar_viz.estimator.localgp.lattice import Lattice
from sar_viz.estimator.localgp.prior import PriorColumns
from sar_viz.estimator.localgp.queue import UpdateQueue
from sar_viz.estimator.localgp.scratch import ScratchVariance
from sar_viz.estimator.localgp.settings import LocalGPSettings
from sar_viz.estimator.localgp.solver import WindowSolver
from sar_viz.estimator.localgp.store import DataStore
from sar_viz.estimator.localgp.tracked import TrackedSet, TrackedSets, grid_axis
from sar_viz.estimator.localgp.windows import HotWindows

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class LocalGP:
    """GP regression with an RBF kernel on 2-D inputs whose cost is bounded by the local data.

    Same meaning as `sar_viz.estimator.gp.GaussianProcess` (the exact reference): latent mean and
    variance, analytic gradient of the mean, incremental add / remove by id.
    """

    def __init__(
        self,
        lengthscale: float,
        signal_var: float,
        noise_var: float,
        prior_mean: PriorMean = 0.0,
        bounds_m: tuple[float, float, float, float] = (0.0, 0.0, 20.0, 20.0),
        settings: LocalGPSettings | None = None,
    ) -> None:
        for name, v in (("lengthscale", lengthscale), ("signal_var", signal_var),
                        ("noise_var", noise_var)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        if not (prior_mean == "data" or isinstance(prior_mean, int | float)):
            raise ValueError(f"prior_mean must be a float or 'data', got {prior_mean!r}")
        if isinstance(prior_mean, int | float) and not math.isfinite(prior_mean):
            raise ValueError("prior_mean must be finite")
        self.settings = settings or LocalGPSettings()
        if self.settings.window <= 2 * self.settings.inner_margin:
            raise ValueError("LocalGPSettings.window must exceed 2 * inner_margin")
        self.lengthscale = float(lengthscale)
        self.signal_var = float(signal_var)
        self.noise_var = float(noise_var)
        self.prior_mean: PriorMean = prior_mean if prior_mean == "data" else float(prior_mean)
        self.basis = LatticeBasis(self.lengthscale, self.signal_var,
                                  self.lengthscale / LATTICE_PER_LENGTHSCALE)
        self.version = 0
        """Increments on every change of the model's data (processed changes)."""
        self.stats = {"window_builds": 0, "refreshes": 0, "kalman_updates": 0, "bulk_solves": 0,
                      "folds": 0, "propagations": 0}
        """Counters of the expensive operations (for benchmarks)."""
        st, basis, noise = self.settings, self.basis, self.noise_var
        self._store = DataStore(basis)
        self._prior = PriorColumns(self.prior_mean, self._store)
        self._lattice = Lattice(basis, noise, self._prior.ncol, bounds_m, BAND + st.window)
        self._scratch = ScratchVariance(basis, noise, st, self._store, self._lattice)
        self._tracked = TrackedSets(basis, self._lattice, st.max_tracked, self._scratch)
        self._windows = HotWindows(basis, noise, st, self._lattice, self.stats)
        self._solver = WindowSolver(basis, noise, st, self._store, self._lattice, self._prior,
                                    self._windows, self._tracked, self.stats)
        self._queue = UpdateQueue(basis, st, self._store)

    # ------------------------------------------------------------------ data access

    @property
    def n(self) -> int:
        return self._store.n

    @property
    def X(self) -> FloatArray:
        """Training inputs (n, 2) of the model (a copy, bucket order)."""
        return self._store.all()[0]

    @property
    def y(self) -> FloatArray:
        """Training targets (n,) of the model, in the order of `X`."""
        return self._store.all()[1]

    @property
    def ids(self) -> IntArray:
        """Id of each training point, in the order of `X`."""
        return self._store.all()[2]

    def data(self) -> tuple[FloatArray, FloatArray]:
        """(xy (n, 2), targets (n,)): copies of the model's training data."""
        X, y, _ = self._store.all()
        return X, y

    @property
    def mean_value(self) -> float:
        """The constant prior mean in use (data mean when prior_mean='data')."""
        return self._prior.mean_value

    # ---------------------------------------------------------------- point queries

    def predict_mean(self, Xs: ArrayLike) -> FloatArray:
        """Posterior mean at Xs (m, 2): O(PATCH^2) per point."""
        P = as_points(Xs, "Xs")
        return self._prior.combine(self._lattice.field_at_points(P)[0])

    def grad_mean(self, Xs: ArrayLike) -> FloatArray:
        """Gradient of the posterior mean (m, 2): O(PATCH^2) per point."""
        P = as_points(Xs, "Xs")
        _, gx, gy = self._lattice.field_at_points(P, deriv=True)
        return np.column_stack([self._prior.combine_grad(gx), self._prior.combine_grad(gy)])

    def predict(self, Xs: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Posterior mean and latent variance at Xs (m, 2). The variance is computed from the
        data near each point (see `LocalGPSettings.scratch_radius_lengthscales`)."""
        P = as_points(Xs, "Xs")
        return self._prior.combine(self._lattice.field_at_points(P)[0]), self._scratch(P)

    # ----------------------------------------------------------------- grid queries

    def grid_mean_grad(self, xs: ArrayLike, ys: ArrayLike
                       ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(mean, grad_x, grad_y) on the grid xs x ys, shape (len(ys), len(xs)) (row = y).
        From the tracked grid if there is one, else two separable products."""
        xs_, ys_ = grid_axis(xs), grid_axis(ys)
        t = self._tracked.grid(xs_, ys_)
        if t is not None:
            f, gx, gy = t.f, t.gx, t.gy
        else:
            f, gx, gy = self._lattice.field_on_grid(xs_, ys_)
        prior = self._prior
        return prior.combine(f), prior.combine_grad(gx), prior.combine_grad(gy)

    def grid_products(self, xs: ArrayLike, ys: ArrayLike
                      ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(mean, std, grad_x, grad_y) on the grid xs x ys, each (len(ys), len(xs)). The grid is
        tracked from its first request on (its variance is then updated incrementally)."""
        t = self.track_grid(xs, ys)
        prior = self._prior
        return (prior.combine(t.f), np.sqrt(np.maximum(t.var, 0.0)),
                prior.combine_grad(t.gx), prior.combine_grad(t.gy))

    def grid_std(self, xs: ArrayLike, ys: ArrayLike) -> FloatArray:
        """The std alone on the grid xs x ys (tracked from its first request on)."""
        t = self.track_grid(xs, ys)
        std: FloatArray = np.sqrt(np.maximum(t.var, 0.0))
        return std

    def grid_average_mean(self, xs: ArrayLike, ys: ArrayLike) -> float:
        """Mean of the posterior mean over the grid xs x ys (its mean tracked from its first
        request on; no variance needed)."""
        t = self.track_grid(xs, ys, with_var=False)
        return float(np.mean(self._prior.combine(t.f)))

    # ----------------------------------------------------------------- tracked sets

    def track_grid(self, xs: ArrayLike, ys: ArrayLike, permanent: bool = False,
                   with_var: bool = True) -> TrackedSet:
        """Start (or keep) tracking mean, gradient and variance on the grid xs x ys."""
        return self._tracked.track_grid(xs, ys, permanent, with_var)

    def track_points(self, P: ArrayLike, permanent: bool = False) -> TrackedSet:
        """Start (or keep) tracking mean, gradient and variance at the points P (n, 2)."""
        return self._tracked.track_points(P, permanent)

    def points_mean_var(self, P: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Mean and variance at points that are tracked from their first request on (points
        asked for repeatedly, e.g. candidate targets, also as changing subsets): O(1) per point
        to read; a point never asked before costs a variance from scratch once."""
        pts = as_points(P, "P")
        t, idx = self._tracked.points_index(pts)
        return self._prior.combine(t.f[idx]), np.maximum(t.var[idx], 0.0)

    # ------------------------------------------------------------------------ updates

    def add(self, X_new: ArrayLike, y_new: ArrayLike) -> IntArray:
        """Add observations; returns their ids (for `remove`)."""
        return self.update(X_new, y_new, np.zeros(0, dtype=np.int64))

    def remove(self, ids: ArrayLike) -> None:
        """Remove observations by id."""
        self.update(np.zeros((0, 2)), np.zeros(0), ids)

    def update(self, X_new: ArrayLike, y_new: ArrayLike, remove_ids: ArrayLike,
               change_ids: ArrayLike = (), change_y: ArrayLike = ()) -> IntArray:
        """Remove the observations `remove_ids`, give the observations `change_ids` the new
        targets `change_y` (same positions: a right-hand-side change, exact and cheap), then
        add (X_new, y_new); returns the new ids.

        Changes are queued and enter the model region by region, within
        `LocalGPSettings.max_latency_updates` calls (see there); `data()` and every prediction
        always describe the same (processed) data; `flush()` processes everything now."""
        Xn = as_points(X_new, "X_new")
        yn = np.asarray(y_new, dtype=float).reshape(-1)
        if yn.shape != (Xn.shape[0],):
            raise ValueError(f"y_new must have shape ({Xn.shape[0]},), got {yn.shape}")
        if not np.all(np.isfinite(yn)):
            raise ValueError("y_new contains NaN or infinite values")
        rid = np.unique(np.asarray(remove_ids, dtype=np.int64).ravel())
        cid = np.asarray(change_ids, dtype=np.int64).ravel()
        cy = np.asarray(change_y, dtype=float).ravel()
        if cy.shape != cid.shape or not np.all(np.isfinite(cy)):
            raise ValueError("change_y must be finite and match change_ids")
        queue = self._queue
        queued_add = queue.queued_additions()
        bad = [int(i) for i in np.concatenate([rid, cid])
               if not self._store.holds(int(i)) and int(i) not in queued_add]
        if bad:
            raise ValueError(f"update: unknown ids {bad[:5]}")
        queue.tick()
        if Xn.shape[0] == 0 and rid.size == 0 and cid.size == 0:
            self._process(force=False)  # a call adding nothing still ages the queue
            return np.zeros(0, dtype=np.int64)
        queue.change_targets(cid, cy, queued_add)
        self._lattice.check_extent(Xn)
        new_ids = queue.remove_and_add(rid, Xn, yn, queued_add)
        self._process(force=False)
        return new_ids

    @property
    def n_pending(self) -> int:
        """Observations queued (added or removed) that have not entered the model yet."""
        return self._queue.size

    def flush(self) -> None:
        """Process every queued change now."""
        self._process(force=True)

    def _process(self, force: bool) -> None:
        """Hand the queue's due changes to the solver (see `UpdateQueue.take_due`)."""
        batch = self._queue.take_due(force)
        if batch is None:
            return
        self.version += 1
        if batch.bulk:
            self._solver.bulk(batch.X, batch.y, batch.ids, batch.signs)
        else:
            self._solver.incremental(batch.X, batch.y, batch.ids, batch.signs,
                                     self._queue.updates)

    # ------------------------------------------------------------------- diagnostics

    def kernel(self, A: ArrayLike, B: ArrayLike) -> FloatArray:
        """The exact RBF kernel k(A, B) (paper Eq. 9)."""
        return rbf(np.asarray(A, float).reshape(-1, 2), np.asarray(B, float).reshape(-1, 2),
                   self.lengthscale, self.signal_var)

    def lattice_kernel(self, A: ArrayLike, B: ArrayLike) -> FloatArray:
        """The kernel the lattice model uses, sum_u phi_u(a) phi_u(b) (for tests)."""
        A_ = np.asarray(A, float).reshape(-1, 2)
        B_ = np.asarray(B, float).reshape(-1, 2)
        b = self.basis
        allx = np.concatenate([A_[:, 0], B_[:, 0]])
        ally = np.concatenate([A_[:, 1], B_[:, 1]])
        a0, a1 = int(b.node(allx).min()) - HALF, int(b.node(allx).max()) + HALF + 1
        b0, b1 = int(b.node(ally).min()) - HALF, int(b.node(ally).max()) + HALF + 1
        EA = (b.axis(A_[:, 0], a0, a1 - a0), b.axis(A_[:, 1], b0, b1 - b0))
        EB = (b.axis(B_[:, 0], a0, a1 - a0), b.axis(B_[:, 1], b0, b1 - b0))
        return b.c**2 * (EA[0] @ EB[0].T) * (EA[1] @ EB[1].T)

    def memory_bytes(self) -> dict[str, int]:
        """Bytes held by the main structures."""
        return {
            **self._lattice.memory_bytes(),
            "windows": self._windows.memory_bytes(),
            "data": self._store.memory_bytes(),
            "tracked": self._tracked.memory_bytes(),
        }
