"""Local GP maps: bounded cost per update and query, matching the exact GP (SPEC section 4).

Method (after Viset et al. 2022, *local basis functions*, and Vasudevan et al. 2009, *moving
windows*). The RBF kernel is written as a sum of Gaussian bumps on a global lattice,

    k(a, b) = sigma_f^2 exp(-|a - b|^2 / 2 l^2) ~ sum_u phi_u(a) phi_u(b),
    phi_u(x) = c exp(-|x - u|^2 / l^2),  c^2 = 2 sigma_f^2 h^2 / (pi l^2),

with lattice spacing h = 0.6 l (quadrature error ~1e-4 relative) and each bump cut at 5.5 h
(3.3 l) per axis, so a point touches an 11 x 11 patch of weights. The GP is then Bayesian linear
regression on the weights w ~ N(0, I): precision P = I + Phi^T Phi / sigma_n^2 (banded: weights
more than 10 steps apart share no data), posterior mean weights mu = P^-1 Phi^T y / sigma_n^2,
and at any point mean = m + phi(x)^T mu, var = phi(x)^T P^-1 phi(x). The lattice model alone
differs from the exact GP by < 2e-3 m in the mean. What makes it local is how mu and the
variances are kept up to date:

- mu is solved by block Gauss-Seidel with large blocks ("windows" of 20 x 20 weights, 21 m for
  the terrain's l = 1.75 m): a window's weights are solved exactly with the weights around it
  held fixed (P_WW mu_W = eta_W - P_WO mu_O). The window around new data is kept "hot": its
  covariance Sigma_W = P_WW^-1 is stored, and new observations update mu_W and Sigma_W by the
  Kalman / Woodbury rank-k formulas, which keep mu_W the exact window solution; a target change
  (the belief's newest value in a cell) is a right-hand-side change, mu_W += Sigma_W Phi^T dy/s.
  A hot window whose surroundings changed by more than `refresh_tol` is first refreshed by one
  Gauss-Seidel step (exact residual from the data near it). Removing points rebuilds the windows
  they touch (a covariance downdate is numerically unstable). The RBF kernel with little noise
  screens poorly (a datum's influence decays like exp(-r / 2.6 m) for the terrain GP), hence
  windows ~20 m wide with new data at least 6 steps inside; initial data sets are solved by
  Gauss-Seidel sweeps over windows tiling them. An update that still moves the mean by more
  than `propagate_tol` near a window's edge (a datum far from what the map predicted) is carried
  on by Gauss-Seidel steps on the neighbouring windows; otherwise weights farther than a window
  from new data are not updated. Tests bound the resulting difference to the exact GP over the
  whole map.
- Variances are needed on fixed point sets (display grids, metrics grids, candidate targets):
  each is tracked (`track_grid`, `track_points`) and updated with the same rank-k formula,
  var -= diag(Phi_g Z C^-1 Z^T Phi_g^T), Z = Sigma_W Phi_new^T, and recomputed from the window
  model within 1.5 l of new data (where the decrement would carry the window model's error of
  the state before the update). The mean and gradient of a tracked set are updated with every
  change of mu. A variance at an arbitrary point (`predict`) is computed from scratch from the
  data near it (the exact GP on the data within 6 l of its 2 l tile, or the window model
  centred on the tile when those data are more than a window has weights).
- The prior mean: a float, or "data" (the mean of the targets, SPEC section 2). For "data" two
  right-hand sides are solved (targets y and 1), mean = m + phi^T (mu_y - m mu_1), so the
  changing data mean never invalidates anything.
- Changes may be queued and applied per region (`LocalGPSettings.max_latency_updates`); the
  model, `data()` and all predictions always describe the same, processed, data.

Costs, with W = 400 weights per window, g the points of the tracked sets within a window's
reach and m the data near a window (bounded by its cells), none of which grows with the number
of data n or the map's size: adding k points to a hot window O(k W^2 + k 11^4 + g W) (a new
window costs O(W^3 + W^2), ~10 ms on the 2-core machine, every few metres a robot moves); mean /
gradient at a point O(11^2); tracked variance, mean and gradient O(1) per point to read; a
refresh O(m 30^2 + W^2); variance at an untracked point O(n_t^3) with n_t <= W the data near its
tile, else O(W^3). Memory: the precision band (half of a 21 x 21 stencil, 1.8 KB per lattice
node over the map plus a window-wide margin, i.e. ~1.7 KB per m^2 for l = 1.75 m: 45 MB for
the 100 x 100 m terrain map), 1.3 MB per hot window (at most `max_windows`), ~160 bytes per
data point, and 8 bytes per field per tracked point (4-7 fields).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cho_solve, cholesky, get_lapack_funcs, solve_triangular
from scipy.linalg.blas import dgemm

from sar_viz.estimator.gp import PriorMean, as_points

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
_SW = 2 * BAND + 1
"""Width of the stencil's second offset axis (db in [-BAND, BAND])."""
_POINT_CACHE = b"point-cache"
"""Key of the tracked set behind `LocalGP.points_mean_var`."""
RECOMPUTE_LENGTHSCALES = 1.5
"""Tracked variances within this many lengthscales of new data are recomputed from the
window model instead of decremented (see `LocalGP._tracked_recompute_near`)."""


@dataclass(frozen=True)
class LocalGPSettings:
    """Numerical settings of a `LocalGP` (defaults meet the accuracy bounds tested in
    tests/test_localgp.py)."""

    window: int = 20
    """Side of a moving window in lattice steps (21 m for the terrain's l = 1.75 m)."""
    inner_margin: int = 6
    """A cluster of new points (a robot's footprint) is solved in a hot window only if its
    centre lies at least this many lattice steps inside its edges; otherwise a new window is
    centred on it."""
    point_margin: int = 3
    """Every point of a cluster must also lie at least this many steps inside the window (a
    footprint straddling the inner region's edge stays in one window)."""
    max_windows: int = 32
    """Hot windows kept (least recently used dropped): at least one per robot that senses
    (1.3 MB each)."""
    scratch_radius_lengthscales: float = 6.0
    """A variance computed from scratch uses the data within this many lengthscales of the
    query's tile (the exact GP on them), or the window model when there are many."""
    max_latency_updates: int = 1
    """A change enters the model at the latest this many `update` calls after it was made
    (1: in the same call). Larger values batch each region's changes (cheaper per change); the
    model and `data()` then lag the sensed samples by up to that many calls."""
    batch_points: int = 8
    """A region's queued changes are processed as soon as there are this many."""
    bulk_points: int = 300
    """A batch with more points than this (or any batch of more than 20 into an empty model:
    an initial data set) is solved by Gauss-Seidel sweeps over windows tiling it instead of
    hot-window updates."""
    bulk_sweeps: int = 3
    """Gauss-Seidel sweeps over the windows of a bulk batch."""
    max_tracked: int = 6
    """Point sets whose variance and mean are tracked (least recently requested dropped;
    permanent ones are not counted)."""
    refresh_tol: float = 1e-2
    """A hot window is refreshed (one Gauss-Seidel step) before its next update once the weights
    near it changed by more than this (a bound on the change of the mean, target units). A
    window never solved (new, or rebuilt after a removal) is refreshed whatever this is."""
    propagate_tol: float = 1e-2
    """If an update changes the mean by more than this near a window's edge, Gauss-Seidel
    steps are taken on the neighbouring windows (see `LocalGP._propagate`)."""
    max_propagation: int = 8
    """At most this many such steps per `update` call."""
    idle_updates: int = 10
    """A hot window not used for this many `update` calls is dropped instead of being told
    about observations near it."""
    max_pending: int = 200
    """A hot window that would have more observations of other windows to fold in is dropped
    (rebuilding it is then cheaper)."""


# ---------------------------------------------------------------------------- lattice basis


@dataclass(frozen=True)
class _Basis:
    """The lattice factorization of the RBF kernel (see the module docstring)."""

    lengthscale: float
    signal_var: float
    h: float

    @property
    def c(self) -> float:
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


# --------------------------------------------------------------------------- lattice fields


class _Lattice:
    """Dense lattice arrays with an origin that grow when data arrive outside them.

    mu: posterior mean weights (per right-hand side); band: the data part of P in half-stencil
    form, band[a, b, da, db + BAND] = P[(a, b), (a + da, b + db)] for 0 <= da <= BAND.
    """

    def __init__(self, ncol: int, lo: tuple[int, int], hi: tuple[int, int]) -> None:
        self.ncol = ncol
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


# -------------------------------------------------------------------------------- windows


@dataclass
class _Window:
    """A hot window: nodes [a0, a0 + n) x [b0, b0 + n) and their covariance Sigma_W = P_WW^-1."""

    a0: int
    b0: int
    n: int
    sigma: FloatArray
    """(n^2, n^2), full symmetric; node (a0 + i, b0 + j) is row i * n + j."""
    dirt_m: float = math.inf
    """Bound on how far mu_W may be from the exact window solution, as a mean change [target
    units]: weights near the window changed since its last refresh (inf: never solved)."""
    last_used: int = 0
    """`update` call in which the window last took points."""
    pending_X: list[FloatArray] = field(default_factory=list)
    """Observations owned by other windows not yet folded into sigma (folded when used)."""
    pending_s: list[FloatArray] = field(default_factory=list)
    """Their signs (+1 added, -1 removed)."""

    @property
    def n_pending(self) -> int:
        return sum(x.shape[0] for x in self.pending_X)

    def holds(self, a_min: int, a_max: int, b_min: int, b_max: int, margin: int) -> bool:
        """The nodes [a_min, a_max] x [b_min, b_max] lie at least `margin` nodes inside."""
        return (self.a0 + margin <= a_min and a_max < self.a0 + self.n - margin
                and self.b0 + margin <= b_min and b_max < self.b0 + self.n - margin)

    def touches(self, a_lo: int, a_hi: int, b_lo: int, b_hi: int) -> bool:
        """The node box [a_lo, a_hi) x [b_lo, b_hi) overlaps the window."""
        return (a_lo < self.a0 + self.n and a_hi > self.a0
                and b_lo < self.b0 + self.n and b_hi > self.b0)


# ------------------------------------------------------------------------------ data store


class _Bucket:
    """The data in one square of the data store (growable arrays, swap-remove)."""

    __slots__ = ("X", "y", "ids", "n")

    def __init__(self) -> None:
        self.X = np.zeros((16, 2))
        self.y = np.zeros(16)
        self.ids = np.zeros(16, dtype=np.int64)
        self.n = 0

    def push(self, x: FloatArray, y: float, i: int) -> int:
        if self.n == self.y.size:
            cap = 2 * self.y.size
            self.X = np.concatenate([self.X, np.zeros((cap - self.n, 2))])
            self.y = np.concatenate([self.y, np.zeros(cap - self.n)])
            self.ids = np.concatenate([self.ids, np.zeros(cap - self.n, dtype=np.int64)])
        self.X[self.n] = x
        self.y[self.n] = y
        self.ids[self.n] = i
        self.n += 1
        return self.n - 1

    def pop(self, pos: int) -> int | None:
        """Remove the entry at pos; returns the id moved into pos (or None)."""
        last = self.n - 1
        self.n = last
        if pos == last:
            return None
        self.X[pos], self.y[pos], self.ids[pos] = self.X[last], self.y[last], self.ids[last]
        return int(self.ids[pos])


# --------------------------------------------------------------------------- tracked sets


@dataclass
class _Tracked:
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
    with_var: bool = True
    nodes_x: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    nodes_y: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


# ------------------------------------------------------------------------------ the model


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
        self.basis = _Basis(self.lengthscale, self.signal_var,
                            self.lengthscale / LATTICE_PER_LENGTHSCALE)
        self._ncol = 2 if prior_mean == "data" else 1
        h = self.basis.h
        pad = BAND + self.settings.window
        lo = (int(math.floor(bounds_m[0] / h)) - pad, int(math.floor(bounds_m[1] / h)) - pad)
        hi = (int(math.ceil(bounds_m[2] / h)) + pad, int(math.ceil(bounds_m[3] / h)) + pad)
        self._lat = _Lattice(self._ncol, lo, hi)
        self._lat_origin = lo
        self._lat_initial = (hi[0] - lo[0], hi[1] - lo[1])
        self._n = 0
        self._next_id = 0
        self._sum_y = 0.0
        self._bucket_m = 4.0 * self.lengthscale
        self._buckets: dict[tuple[int, int], _Bucket] = {}
        self._where: dict[int, tuple[tuple[int, int], int]] = {}
        self._windows: OrderedDict[tuple[int, int], _Window] = OrderedDict()
        self._q_X = np.zeros((0, 2))
        self._q_y = np.zeros(0)
        self._q_id = np.zeros(0, dtype=np.int64)
        self._q_s = np.zeros(0)
        self._q_t = np.zeros(0, dtype=np.int64)
        self._updates = 0
        self._tracked: OrderedDict[bytes, _Tracked] = OrderedDict()
        self._pc_index: dict[tuple[float, float], int] = {}
        self.version = 0
        """Increments on every change of the model's data (processed changes)."""
        self.stats = {"window_builds": 0, "refreshes": 0, "kalman_updates": 0, "bulk_solves": 0,
                      "folds": 0, "propagations": 0}
        self._pending_propagation: list[tuple[int, int, tuple[float, float, float, float]]] = []
        self._last_edge_change = (0.0, 0.0, 0.0, 0.0)
        self._node_axis_cache: FloatArray | None = None
        """Counters of the expensive operations (for benchmarks)."""

    # ------------------------------------------------------------------ data access

    @property
    def n(self) -> int:
        return self._n

    def _all(self) -> tuple[FloatArray, FloatArray, IntArray]:
        bs = [b for b in self._buckets.values() if b.n]
        if not bs:
            return np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64)
        return (np.concatenate([b.X[: b.n] for b in bs]), np.concatenate([b.y[: b.n] for b in bs]),
                np.concatenate([b.ids[: b.n] for b in bs]))

    @property
    def X(self) -> FloatArray:
        """Training inputs (n, 2) of the model (a copy, bucket order)."""
        return self._all()[0]

    @property
    def y(self) -> FloatArray:
        """Training targets (n,) of the model, in the order of `X`."""
        return self._all()[1]

    @property
    def ids(self) -> IntArray:
        """Id of each training point, in the order of `X`."""
        return self._all()[2]

    def data(self) -> tuple[FloatArray, FloatArray]:
        """(xy (n, 2), targets (n,)): copies of the model's training data."""
        X, y, _ = self._all()
        return X, y

    @property
    def mean_value(self) -> float:
        """The constant prior mean in use (data mean when prior_mean='data')."""
        if self.prior_mean == "data":
            return self._sum_y / self._n if self._n else 0.0
        return float(self.prior_mean)

    def _targets(self, y: FloatArray) -> FloatArray:
        """Right-hand-side columns of targets: (y, 1) for the data prior, (y - m0) otherwise."""
        if self._ncol == 2:
            return np.column_stack([y, np.ones_like(y)])
        return (y - float(self.prior_mean))[:, None]

    def _combine(self, f: FloatArray) -> FloatArray:
        """Mean from the per-column fields f[..., ncol]."""
        if self._ncol == 2:
            m = self.mean_value
            return m + f[..., 0] - m * f[..., 1]
        return float(self.prior_mean) + f[..., 0]

    def _combine_grad(self, g: FloatArray) -> FloatArray:
        if self._ncol == 2:
            return g[..., 0] - self.mean_value * g[..., 1]
        return g[..., 0]

    # ----------------------------------------------------------------- data store

    def _bucket(self, xy: FloatArray) -> tuple[int, int]:
        return (int(math.floor(xy[0] / self._bucket_m)), int(math.floor(xy[1] / self._bucket_m)))

    def _reserve_ids(self, k: int) -> IntArray:
        ids = np.arange(self._next_id, self._next_id + k, dtype=np.int64)
        self._next_id += k
        return ids

    def _append(self, X: FloatArray, y: FloatArray, ids: IntArray) -> None:
        for j in range(X.shape[0]):
            key = self._bucket(X[j])
            bk = self._buckets.get(key)
            if bk is None:
                bk = self._buckets[key] = _Bucket()
            pos = bk.push(X[j], float(y[j]), int(ids[j]))
            self._where[int(ids[j])] = (key, pos)
        self._n += X.shape[0]
        self._sum_y += float(y.sum())

    def _lookup(self, i: int) -> tuple[FloatArray, float]:
        key, pos = self._where[i]
        bk = self._buckets[key]
        return bk.X[pos].copy(), float(bk.y[pos])

    def _delete(self, ids: IntArray) -> None:
        for i in ids:
            key, pos = self._where.pop(int(i))
            bk = self._buckets[key]
            self._sum_y -= float(bk.y[pos])
            moved = bk.pop(pos)
            if moved is not None:
                self._where[moved] = (key, pos)
            self._n -= 1
        if self._n == 0:
            self._sum_y = 0.0

    def _data_in_box(self, x0: float, y0: float, x1: float, y1: float
                     ) -> tuple[FloatArray, FloatArray]:
        """(X, y) of the data inside [x0, x1] x [y0, y1] (from the buckets covering it)."""
        b = self._bucket_m
        xs: list[FloatArray] = []
        ys: list[FloatArray] = []
        for bx in range(int(math.floor(x0 / b)), int(math.floor(x1 / b)) + 1):
            for by in range(int(math.floor(y0 / b)), int(math.floor(y1 / b)) + 1):
                bk = self._buckets.get((bx, by))
                if bk is not None and bk.n:
                    xs.append(bk.X[: bk.n])
                    ys.append(bk.y[: bk.n])
        if not xs:
            return np.zeros((0, 2)), np.zeros(0)
        X, y = np.concatenate(xs), np.concatenate(ys)
        ok = (X[:, 0] >= x0) & (X[:, 0] <= x1) & (X[:, 1] >= y0) & (X[:, 1] <= y1)
        return X[ok], y[ok]

    def _data_touching(self, a_lo: int, a_hi: int, b_lo: int, b_hi: int
                       ) -> tuple[FloatArray, FloatArray]:
        """(X, y) of the data whose patch overlaps the nodes [a_lo, a_hi) x [b_lo, b_hi)."""
        h = self.basis.h
        X, y = self._data_in_box((a_lo - HALF - 0.5) * h, (b_lo - HALF - 0.5) * h,
                                 (a_hi - 1 + HALF + 0.5) * h, (b_hi - 1 + HALF + 0.5) * h)
        if X.shape[0]:
            na = self.basis.node(X[:, 0])
            nb = self.basis.node(X[:, 1])
            ok = ((na + HALF >= a_lo) & (na - HALF < a_hi)
                  & (nb + HALF >= b_lo) & (nb - HALF < b_hi))
            X, y = X[ok], y[ok]
        return X, y

    # ---------------------------------------------------------------- point evaluation

    def _eval_cols(self, P: FloatArray, deriv: bool = False
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """phi(P)^T mu per column (n, ncol), and (if deriv) its x / y derivatives."""
        n = P.shape[0]
        out = np.zeros((n, self._ncol))
        gx = np.zeros((n, self._ncol)) if deriv else out
        gy = np.zeros((n, self._ncol)) if deriv else out
        if n == 0:
            return out, gx, gy
        b = self.basis
        ia, ex = b.patch(P[:, 0])
        ib, ey = b.patch(P[:, 1])
        lat = self._lat
        na, nb = lat.shape
        ar = np.arange(PATCH)
        step = 4096
        for s in range(0, n, step):
            sl = slice(s, s + step)
            A = (ia[sl] - lat.a0)[:, None, None] + ar[None, :, None]
            B = (ib[sl] - lat.b0)[:, None, None] + ar[None, None, :]
            ok = (A >= 0) & (A < na) & (B >= 0) & (B < nb)
            M = lat.mu[np.clip(A, 0, na - 1), np.clip(B, 0, nb - 1)]  # (m, PATCH, PATCH, ncol)
            if not ok.all():
                M = M * ok[..., None]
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

    def predict_mean(self, Xs: ArrayLike) -> FloatArray:
        """Posterior mean at Xs (m, 2): O(PATCH^2) per point."""
        P = as_points(Xs, "Xs")
        return self._combine(self._eval_cols(P)[0])

    def grad_mean(self, Xs: ArrayLike) -> FloatArray:
        """Gradient of the posterior mean (m, 2): O(PATCH^2) per point."""
        P = as_points(Xs, "Xs")
        _, gx, gy = self._eval_cols(P, deriv=True)
        return np.column_stack([self._combine_grad(gx), self._combine_grad(gy)])

    def predict(self, Xs: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Posterior mean and latent variance at Xs (m, 2). The variance is computed from the
        data near each point (see `LocalGPSettings.scratch_radius_lengthscales`)."""
        P = as_points(Xs, "Xs")
        return self._combine(self._eval_cols(P)[0]), self._scratch_var(P)

    # --------------------------------------------------------- grids (separable products)

    def _grid_cols(self, xs: FloatArray, ys: FloatArray
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """phi^T mu per column on the grid and its derivatives, shape (len(ys), len(xs), ncol)."""
        shape = (ys.size, xs.size, self._ncol)
        if xs.size == 0 or ys.size == 0:
            z = np.zeros(shape)
            return z, z.copy(), z.copy()
        b = self.basis
        a_lo, a_hi = int(b.node(xs).min()) - HALF, int(b.node(xs).max()) + HALF + 1
        b_lo, b_hi = int(b.node(ys).min()) - HALF, int(b.node(ys).max()) + HALF + 1
        M = self._lat.mu_block(a_lo, a_hi, b_lo, b_hi)
        Ex, dEx = b.axis_and_derivative(xs, a_lo, a_hi - a_lo)
        Ey, dEy = b.axis_and_derivative(ys, b_lo, b_hi - b_lo)
        f = np.empty(shape)
        gx = np.empty(shape)
        gy = np.empty(shape)
        for k in range(self._ncol):
            MEy = M[:, :, k] @ Ey.T  # (na, ny)
            f[:, :, k] = b.c * (Ex @ MEy).T
            gx[:, :, k] = b.c * (dEx @ MEy).T
            gy[:, :, k] = b.c * (Ex @ (M[:, :, k] @ dEy.T)).T
        return f, gx, gy

    def grid_mean_grad(self, xs: ArrayLike, ys: ArrayLike
                       ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(mean, grad_x, grad_y) on the grid xs x ys, shape (len(ys), len(xs)) (row = y).
        From the tracked grid if there is one, else two separable products."""
        xs_, ys_ = _axis(xs), _axis(ys)
        t = self._tracked.get(_grid_key(xs_, ys_))
        if t is not None:
            f, gx, gy = t.f, t.gx, t.gy
        else:
            f, gx, gy = self._grid_cols(xs_, ys_)
        return self._combine(f), self._combine_grad(gx), self._combine_grad(gy)

    def grid_products(self, xs: ArrayLike, ys: ArrayLike
                      ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(mean, std, grad_x, grad_y) on the grid xs x ys, each (len(ys), len(xs)). The grid is
        tracked from its first request on (its variance is then updated incrementally)."""
        t = self.track_grid(xs, ys)
        return (self._combine(t.f), np.sqrt(np.maximum(t.var, 0.0)),
                self._combine_grad(t.gx), self._combine_grad(t.gy))

    def grid_std(self, xs: ArrayLike, ys: ArrayLike) -> FloatArray:
        """The std alone on the grid xs x ys (tracked from its first request on)."""
        t = self.track_grid(xs, ys)
        std: FloatArray = np.sqrt(np.maximum(t.var, 0.0))
        return std

    def grid_average_mean(self, xs: ArrayLike, ys: ArrayLike) -> float:
        """Mean of the posterior mean over the grid xs x ys (its mean tracked from its first
        request on; no variance needed)."""
        t = self.track_grid(xs, ys, with_var=False)
        return float(np.mean(self._combine(t.f)))

    # ----------------------------------------------------------------- tracked sets

    def track_grid(self, xs: ArrayLike, ys: ArrayLike, permanent: bool = False,
                   with_var: bool = True) -> _Tracked:
        """Start (or keep) tracking mean, gradient and variance on the grid xs x ys."""
        xs_, ys_ = _axis(xs), _axis(ys)
        key = _grid_key(xs_, ys_)
        t = self._tracked.get(key)
        if t is not None and (t.with_var or not with_var):
            self._tracked.move_to_end(key)
            t.permanent = t.permanent or permanent
            return t
        f, gx, gy = self._grid_cols(xs_, ys_)
        if with_var:
            P = np.stack(np.meshgrid(xs_, ys_), axis=-1).reshape(-1, 2)
            var = self._scratch_var(P).reshape(ys_.size, xs_.size)
        else:
            var = np.zeros((0, 0))
        t = _Tracked(xs_, ys_, True, var, f, gx, gy, permanent, with_var,
                     self.basis.node(xs_), self.basis.node(ys_))
        self._store_tracked(key, t)
        return t

    def track_points(self, P: ArrayLike, permanent: bool = False) -> _Tracked:
        """Start (or keep) tracking mean, gradient and variance at the points P (n, 2)."""
        pts = np.ascontiguousarray(as_points(P, "P"))
        key = b"p" + pts.tobytes()
        t = self._tracked.get(key)
        if t is not None:
            self._tracked.move_to_end(key)
            t.permanent = t.permanent or permanent
            return t
        f, gx, gy = self._eval_cols(pts, deriv=True)
        t = _Tracked(pts[:, 0].copy(), pts[:, 1].copy(), False, self._scratch_var(pts), f, gx,
                     gy, permanent, True, self.basis.node(pts[:, 0]), self.basis.node(pts[:, 1]))
        self._store_tracked(key, t)
        return t

    def points_mean_var(self, P: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Mean and variance at points that are tracked from their first request on (points
        asked for repeatedly, e.g. candidate targets, also as changing subsets): O(1) per point
        to read; a point never asked before costs a variance from scratch once."""
        pts = as_points(P, "P")
        idx = self._point_cache_index(pts)
        t = self._tracked[_POINT_CACHE]
        return self._combine(t.f[idx]), np.maximum(t.var[idx], 0.0)

    def _point_cache_index(self, pts: FloatArray) -> IntArray:
        """Indices of pts in the tracked point cache, adding the missing ones."""
        t = self._tracked.get(_POINT_CACHE)
        if t is None:
            self._pc_index.clear()
        keys = [(float(a), float(b)) for a, b in pts]
        missing = [i for i, k in enumerate(keys) if k not in self._pc_index]
        if missing:
            new = np.ascontiguousarray(pts[np.unique(missing)])
            new = np.unique(new, axis=0)
            f, gx, gy = self._eval_cols(new, deriv=True)
            var = self._scratch_var(new)
            if t is None:
                t = _Tracked(new[:, 0].copy(), new[:, 1].copy(), False, var, f, gx, gy, True,
                             True, self.basis.node(new[:, 0]), self.basis.node(new[:, 1]))
            else:
                t = _Tracked(np.concatenate([t.xs, new[:, 0]]), np.concatenate([t.ys, new[:, 1]]),
                             False, np.concatenate([t.var, var]), np.concatenate([t.f, f]),
                             np.concatenate([t.gx, gx]), np.concatenate([t.gy, gy]), True, True,
                             np.concatenate([t.nodes_x, self.basis.node(new[:, 0])]),
                             np.concatenate([t.nodes_y, self.basis.node(new[:, 1])]))
            base = len(self._pc_index)
            for j, (a, b) in enumerate(new):
                self._pc_index[(float(a), float(b))] = base + j
            self._tracked[_POINT_CACHE] = t
        return np.fromiter((self._pc_index[k] for k in keys), dtype=np.int64, count=len(keys))

    def _store_tracked(self, key: bytes, t: _Tracked) -> None:
        self._tracked[key] = t
        transient = [k for k, v in self._tracked.items() if not v.permanent]
        while len(transient) > self.settings.max_tracked:
            del self._tracked[transient.pop(0)]

    def _tracked_update_mean(self, a_lo: int, b_lo: int, dmu: FloatArray) -> None:
        """Add the effect of a change dmu (na, nb, ncol) of the weights at nodes from
        (a_lo, b_lo) to every tracked set."""
        b = self.basis
        na, nb = dmu.shape[0], dmu.shape[1]
        for t in self._tracked.values():
            sx = _near(t.nodes_x, a_lo, na)
            sy = _near(t.nodes_y, b_lo, nb)
            if t.grid:
                if sx.stop <= sx.start or sy.stop <= sy.start:
                    continue
                xs, ys = t.xs[sx], t.ys[sy]
                Ex, dEx = b.axis_and_derivative(xs, a_lo, na)
                Ey, dEy = b.axis_and_derivative(ys, b_lo, nb)
                for k in range(self._ncol):
                    MEy = dmu[:, :, k] @ Ey.T
                    t.f[sy, sx, k] += b.c * (Ex @ MEy).T
                    t.gx[sy, sx, k] += b.c * (dEx @ MEy).T
                    t.gy[sy, sx, k] += b.c * (Ex @ (dmu[:, :, k] @ dEy.T)).T
            else:
                sel = np.flatnonzero((t.nodes_x + HALF >= a_lo) & (t.nodes_x - HALF < a_lo + na)
                                     & (t.nodes_y + HALF >= b_lo) & (t.nodes_y - HALF < b_lo + nb))
                if sel.size == 0:
                    continue
                x, y = t.xs[sel], t.ys[sel]
                Ex, dEx = b.axis_and_derivative(x, a_lo, na)
                Ey, dEy = b.axis_and_derivative(y, b_lo, nb)
                for k in range(self._ncol):
                    EM = Ex @ dmu[:, :, k]
                    t.f[sel, k] += b.c * np.sum(EM * Ey, axis=1)
                    t.gx[sel, k] += b.c * np.sum((dEx @ dmu[:, :, k]) * Ey, axis=1)
                    t.gy[sel, k] += b.c * np.sum(EM * dEy, axis=1)

    def _tracked_update_var(self, w: _Window, Z: FloatArray, Cinv: FloatArray) -> None:
        """var -= diag(Phi_g Z C^-1 Z^T Phi_g^T) for the tracked points near window w."""
        b = self.basis
        n = w.n
        k = Z.shape[1]
        Zm = Z.reshape(n, n, k)
        for t in self._tracked.values():
            if not t.with_var:
                continue
            sx = _near(t.nodes_x, w.a0, n)
            sy = _near(t.nodes_y, w.b0, n)
            if t.grid:
                if sx.stop <= sx.start or sy.stop <= sy.start:
                    continue
                Ex, Ey = b.axis(t.xs[sx], w.a0, n), b.axis(t.ys[sy], w.b0, n)
                Q = np.stack([b.c * (Ey @ (Ex @ Zm[:, :, j]).T) for j in range(k)], axis=-1)
                t.var[sy, sx] -= np.einsum("yxj,jl,yxl->yx", Q, Cinv, Q)
            else:
                sel = np.flatnonzero((t.nodes_x + HALF >= w.a0) & (t.nodes_x - HALF < w.a0 + n)
                                     & (t.nodes_y + HALF >= w.b0) & (t.nodes_y - HALF < w.b0 + n))
                if sel.size == 0:
                    continue
                Ex, Ey = b.axis(t.xs[sel], w.a0, n), b.axis(t.ys[sel], w.b0, n)
                Q = np.stack([b.c * np.sum((Ex @ Zm[:, :, j]) * Ey, axis=1) for j in range(k)],
                             axis=-1)
                t.var[sel] -= np.einsum("pj,jl,pl->p", Q, Cinv, Q)

    # ------------------------------------------------------------------- the band of P

    def _band_update(self, X: FloatArray, sign: float) -> None:
        """band += sign phi phi^T / sigma_n^2 for each point (one slice add per point)."""
        b = self.basis
        ia, ex = b.patch(X[:, 0])
        ib, ey = b.patch(X[:, 1])
        lat = self._lat
        lat.ensure(int(ia.min()) - BAND, int(ia.max()) + PATCH + BAND,
                   int(ib.min()) - BAND, int(ib.max()) + PATCH + BAND)
        scale = sign * b.c**2 / self.noise_var
        for s0 in range(0, X.shape[0], 64):  # 64 points: ~14 MB of temporaries
            sl = slice(s0, s0 + 64)
            k = ex[sl].shape[0]
            pad = np.zeros((k, PATCH + BAND, PATCH + 2 * BAND))
            phi = ex[sl, :, None] * ey[sl, None, :]  # (k, PATCH, PATCH)
            pad[:, :PATCH, BAND : BAND + PATCH] = phi
            view = sliding_window_view(pad, (BAND + 1, _SW), axis=(1, 2))  # [i, p, q, da, db]
            V = scale * phi[:, :, :, None, None] * view
            for i in range(k):
                a, c = int(ia[s0 + i]) - lat.a0, int(ib[s0 + i]) - lat.b0
                lat.band[a : a + PATCH, c : c + PATCH] += V[i]

    def _gather_P(self, a0: int, b0: int, n: int) -> FloatArray:
        """P_WW = I + (data part) over the window's n x n nodes, from the band."""
        lat = self._lat
        lat.ensure(a0, a0 + n, b0, b0 + n)
        NB = lat.shape[1]
        flat_uv, rel = _window_gather(n, NB)
        base = ((a0 - lat.a0) * NB + (b0 - lat.b0)) * (BAND + 1) * _SW
        flat = np.zeros(n**4)
        flat[flat_uv] = np.take(lat.band.reshape(-1), base + rel)
        P = flat.reshape(n * n, n * n)
        P[np.diag_indices_from(P)] += 1.0
        return P

    # ---------------------------------------------------------------- window solves

    def _window_residual(self, a0: int, b0: int, n: int
                         ) -> tuple[FloatArray, int, FloatArray, FloatArray]:
        """r_W = eta_W - (P mu)_W for the window nodes, from the data near it.

        Returns (r (n^2, ncol), number of data touching W, their axis factors vs W)."""
        b = self.basis
        X, yd = self._data_touching(a0, a0 + n, b0, b0 + n)
        mu_w = self._lat.mu_block(a0, a0 + n, b0, b0 + n)
        r = -mu_w.reshape(n * n, self._ncol)
        if X.shape[0] == 0:
            return r, 0, np.zeros((0, n)), np.zeros((0, n))
        # the full mean at these data, separably over the window plus twice the patch reach
        M = self._lat.mu_block(a0 - BAND, a0 + n + BAND, b0 - BAND, b0 + n + BAND)
        Fx = b.axis(X[:, 0], a0 - BAND, n + 2 * BAND)
        Fy = b.axis(X[:, 1], b0 - BAND, n + 2 * BAND)
        f = np.stack([b.c * np.sum((Fx @ M[:, :, k]) * Fy, axis=1) for k in range(self._ncol)],
                     axis=1)
        resid = (self._targets(yd) - f) / self.noise_var
        Ex = b.c * Fx[:, BAND : BAND + n]
        Ey = Fy[:, BAND : BAND + n]
        for k in range(self._ncol):
            r[:, k] += ((Ex * resid[:, k : k + 1]).T @ Ey).ravel()
        return r, X.shape[0], Ex, Ey

    def _apply_dmu(self, a0: int, b0: int, n: int, dmu_flat: FloatArray) -> None:
        """mu_W += dmu, with the tracked sets and other windows told."""
        dmu = dmu_flat.reshape(n, n, self._ncol)
        lat = self._lat
        lat.ensure(a0, a0 + n, b0, b0 + n)
        lat.mu[a0 - lat.a0 : a0 - lat.a0 + n, b0 - lat.b0 : b0 - lat.b0 + n] += dmu
        self._tracked_update_mean(a0, b0, dmu)
        # |phi^T dmu| <= c (sum_p exp(-(p h)^2 / l^2))^2 max|dmu| ~ c pi (l / h)^2 max|dmu|,
        # with max|dmu| over the part of the change that couples to the other window
        k = self.basis.c * math.pi * LATTICE_PER_LENGTHSCALE**2
        amax = np.abs(dmu).max(axis=2)
        for w in self._windows.values():
            if (w.a0, w.b0) == (a0, b0):
                continue
            i0, i1 = max(w.a0 - BAND - a0, 0), min(w.a0 + w.n + BAND - a0, n)
            j0, j1 = max(w.b0 - BAND - b0, 0), min(w.b0 + w.n + BAND - b0, n)
            if i0 < i1 and j0 < j1:
                w.dirt_m += k * float(amax[i0:i1, j0:j1].max())

    def _solve_window(self, a0: int, b0: int, n: int) -> float:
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
            P = self._gather_P(a0, b0, n)
            dmu = cho_solve((cholesky(P, lower=True, check_finite=False), True), r,
                            check_finite=False)
        self.stats["bulk_solves"] += 1
        self._apply_dmu(a0, b0, n, dmu)
        self._last_edge_change = self._edge_change(dmu, n)
        return float(np.abs(dmu).max()) if dmu.size else 0.0

    def _edge_change(self, dmu_flat: FloatArray, n: int) -> tuple[float, float, float, float]:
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
            a = f[:, :, 0] + abs(self.mean_value) * f[:, :, 1]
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

    def _propagate(self, a0: int, b0: int, edge: tuple[float, float, float, float]) -> None:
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
                self._solve_window(key[0], key[1], n)
                self.stats["propagations"] += 1
                solves += 1
                todo.append((key[0], key[1], self._last_edge_change))

    def _build_window(self, a0: int, b0: int) -> _Window:
        n = self.settings.window
        P = self._gather_P(a0, b0, n)
        potrf, potri = get_lapack_funcs(("potrf", "potri"), (P,))
        Lc, info = potrf(P, lower=1, overwrite_a=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"window precision not positive definite (info={info})")
        S, info = potri(Lc, lower=1, overwrite_c=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"window inverse failed (info={info})")
        S = np.tril(S) + np.tril(S, -1).T
        w = _Window(a0, b0, n, np.ascontiguousarray(S))
        self.stats["window_builds"] += 1
        self._windows[(a0, b0)] = w
        while len(self._windows) > self.settings.max_windows:
            self._windows.popitem(last=False)
        return w

    def _refresh(self, w: _Window) -> None:
        """Make mu_W the exact window solution again (one Gauss-Seidel step with Sigma_W)."""
        self._fold_pending(w)
        r, _, _, _ = self._window_residual(w.a0, w.b0, w.n)
        dmu = w.sigma @ r
        self._apply_dmu(w.a0, w.b0, w.n, dmu)
        edge = self._edge_change(dmu, w.n)
        if max(edge) > self.settings.propagate_tol:
            self._pending_propagation.append((w.a0, w.b0, edge))
        w.dirt_m = 0.0
        self.stats["refreshes"] += 1

    def _fold_pending(self, w: _Window) -> None:
        """Fold the observations other windows took since w was last used into Sigma_W."""
        if not w.pending_X:
            return
        X = np.concatenate(w.pending_X)
        s = np.concatenate(w.pending_s)
        w.pending_X, w.pending_s = [], []
        Phi = self._window_phi(w, X)
        keep = np.any(Phi != 0.0, axis=1)
        if not keep.any():
            return
        Phi, s = Phi[keep], s[keep]
        Z = w.sigma @ Phi.T
        C = Phi @ Z + np.diag(s * self.noise_var)
        G = np.asarray(np.linalg.solve(C, Z.T).T, dtype=np.float64)
        _rank_update(w.sigma, G, Z)
        self.stats["folds"] += 1

    def _owner(self, ia: IntArray, ib: IntArray) -> _Window:
        """The hot window that takes a cluster of points at nodes (ia, ib): one whose inner
        region holds the cluster's centre and whose nodes hold every point's patch; a new one
        centred on the cluster if none does."""
        m = self.settings.inner_margin
        pm = self.settings.point_margin
        ca, cb = int(round(float(ia.mean()))), int(round(float(ib.mean())))
        a_min, a_max = int(ia.min()), int(ia.max())
        b_min, b_max = int(ib.min()), int(ib.max())
        for key in reversed(self._windows):
            w = self._windows[key]
            if w.holds(ca, ca, cb, cb, m) and w.holds(a_min, a_max, b_min, b_max, pm):
                self._windows.move_to_end(key)
                return w
        n = self.settings.window
        return self._build_window(ca - n // 2, cb - n // 2)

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

    def _window_phi(self, w: _Window, X: FloatArray) -> FloatArray:
        """Phi of the points X restricted to the window's nodes, (k, n^2)."""
        b = self.basis
        Ex = b.c * b.axis(X[:, 0], w.a0, w.n)
        Ey = b.axis(X[:, 1], w.b0, w.n)
        return (Ex[:, :, None] * Ey[:, None, :]).reshape(X.shape[0], -1)

    def _kalman(self, w: _Window, X: FloatArray, T: FloatArray, signs: FloatArray) -> None:
        """Add (sign +1) or remove (sign -1) observations in the hot window w: exact rank-k
        update of Sigma_W and of mu_W (Woodbury / Kalman), innovations against the full mean."""
        Phi = self._window_phi(w, X)  # (k, n^2)
        Z = w.sigma @ Phi.T  # (n^2, k)
        C = Phi @ Z + np.diag(signs * self.noise_var)
        f, _, _ = self._eval_cols(X)
        Cinv = np.asarray(np.linalg.inv(C), dtype=np.float64)
        G = Z @ Cinv
        dmu = G @ (T - f)
        self._apply_dmu(w.a0, w.b0, w.n, dmu)
        edge = self._edge_change(dmu, w.n)
        if max(edge) > self.settings.propagate_tol:
            self._pending_propagation.append((w.a0, w.b0, edge))
        _rank_update(w.sigma, G, Z)
        self._tracked_update_var(w, Z, Cinv)
        self._tracked_recompute_near(w, X)
        self.stats["kalman_updates"] += 1

    def _tracked_recompute_near(self, w: _Window, X: FloatArray) -> None:
        """Tracked variances close to new data, recomputed from the window model.

        The rank-k decrement carries the window model's error of the state *before* the update
        (outside weights held fixed: the variance of a prior-dominated point is underestimated
        by up to ~1e-4), which does not cancel where the new data make the variance small, so
        there the (accurate) updated window variance replaces it. Points whose patch is not
        inside the window keep the decrement."""
        b = self.basis
        r = RECOMPUTE_LENGTHSCALES * self.lengthscale
        n = w.n
        lo_x, hi_x = (w.a0 + HALF - 0.5) * b.h, (w.a0 + n - 1 - HALF + 0.5) * b.h
        lo_y, hi_y = (w.b0 + HALF - 0.5) * b.h, (w.b0 + n - 1 - HALF + 0.5) * b.h
        x0, x1 = max(float(X[:, 0].min()) - r, lo_x), min(float(X[:, 0].max()) + r, hi_x)
        y0, y1 = max(float(X[:, 1].min()) - r, lo_y), min(float(X[:, 1].max()) + r, hi_y)
        if x0 > x1 or y0 > y1:
            return
        for t in self._tracked.values():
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
                gx, gy = np.meshgrid(t.xs[jx], t.ys[jy])
                d2 = np.min((gx[..., None] - X[None, None, :, 0]) ** 2
                            + (gy[..., None] - X[None, None, :, 1]) ** 2, axis=-1)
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
                Phi = self._window_phi(w, P)
                # two operands: BLAS for Phi Sigma (the three-operand einsum loops in C, ~20x)
                t.var[sel] = np.einsum("ij,ij->i", Phi @ w.sigma, Phi)

    def _defer(self, w: _Window, X: FloatArray, signs: FloatArray, ia: IntArray,
               ib: IntArray) -> bool:
        """Queue observations (at nodes ia, ib) owned by another window for w's covariance;
        False if w should be dropped instead (too many queued)."""
        if not w.touches(int(ia.min()) - HALF, int(ia.max()) + HALF + 1,
                         int(ib.min()) - HALF, int(ib.max()) + HALF + 1):
            return True  # no point's patch reaches the window
        near = ((ia + HALF >= w.a0) & (ia - HALF < w.a0 + w.n)
                & (ib + HALF >= w.b0) & (ib - HALF < w.b0 + w.n))
        if not near.any():
            return True
        if self._updates - w.last_used > self.settings.idle_updates:
            return False  # a window left behind: rebuilding it if ever needed is cheaper
        w.pending_X.append(X[near])
        w.pending_s.append(signs[near])
        return w.n_pending <= self.settings.max_pending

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
        queued_add = set(int(i) for i, sg in zip(self._q_id, self._q_s, strict=True) if sg > 0)
        bad = [int(i) for i in np.concatenate([rid, cid])
               if int(i) not in self._where and int(i) not in queued_add]
        if bad:
            raise ValueError(f"update: unknown ids {bad[:5]}")
        self._updates += 1
        if Xn.shape[0] == 0 and rid.size == 0 and cid.size == 0:
            self._process(force=False)  # a call adding nothing still ages the queue
            return np.zeros(0, dtype=np.int64)
        for i, v in zip(cid, cy, strict=True):
            if int(i) in queued_add:  # not in the model yet: change the queued target
                self._q_y[(self._q_id == i) & (self._q_s > 0)] = v
            else:
                stale = (self._q_id == i) & (self._q_s == 0)
                if stale.any():
                    self._q_keep(~stale)
                x, _ = self._lookup(int(i))
                self._q_push(x[None, :], np.array([v]), np.array([i]), np.zeros(1))
        self._check_extent(Xn)
        cancel = [int(i) for i in rid if int(i) in queued_add]
        if cancel:  # a queued point replaced before it entered the model: just drop it
            keep = ~np.isin(self._q_id, cancel)
            self._q_keep(keep)
        model_rid = np.array([int(i) for i in rid if int(i) in self._where], dtype=np.int64)
        stale = np.isin(self._q_id, model_rid) & (self._q_s == 0)
        if stale.any():  # a queued target change of a point removed now
            self._q_keep(~stale)
        old = [self._lookup(int(i)) for i in model_rid]
        Xr = np.array([o[0] for o in old]).reshape(-1, 2)
        yr = np.array([o[1] for o in old], dtype=float)
        new_ids = self._reserve_ids(Xn.shape[0])
        self._q_push(Xr, yr, model_rid, -np.ones(model_rid.size))
        self._q_push(Xn, yn, new_ids, np.ones(Xn.shape[0]))
        self._process(force=False)
        return new_ids

    @property
    def n_pending(self) -> int:
        """Observations queued (added or removed) that have not entered the model yet."""
        return int(self._q_id.size)

    def flush(self) -> None:
        """Process every queued change now."""
        self._process(force=True)

    def _q_push(self, X: FloatArray, y: FloatArray, ids: IntArray, signs: FloatArray) -> None:
        if X.shape[0] == 0:
            return
        self._q_X = np.concatenate([self._q_X, X])
        self._q_y = np.concatenate([self._q_y, y])
        self._q_id = np.concatenate([self._q_id, ids])
        self._q_s = np.concatenate([self._q_s, signs])
        self._q_t = np.concatenate([self._q_t, np.full(X.shape[0], self._updates)])

    def _q_keep(self, keep: NDArray[np.bool_]) -> None:
        self._q_X, self._q_y = self._q_X[keep], self._q_y[keep]
        self._q_id, self._q_s, self._q_t = self._q_id[keep], self._q_s[keep], self._q_t[keep]

    def _process(self, force: bool) -> None:
        """Move queued changes into the model: all of them if forced, too many, or the model
        is empty (an initial data set: one bulk solve); otherwise the regions (squares of a
        window's inner size) holding a change older than `max_latency_updates` calls or at
        least `batch_points` changes."""
        m = self._q_id.size
        if m == 0:
            return
        st = self.settings
        bulk = m > st.bulk_points or (self._n == 0 and m > 20)
        if force or bulk:
            ready = np.ones(m, dtype=bool)
        else:
            inner = st.window - 2 * st.inner_margin
            ka = self.basis.node(self._q_X[:, 0]) // inner
            kb = self.basis.node(self._q_X[:, 1]) // inner
            key = ka * 1_000_003 + kb
            # removals enter at once (the cell's replacement may sit in another region: the
            # model must never hold both), so a map never holds more points than cells
            ready = self._q_s < 0
            for k in np.unique(key):
                grp = key == k
                if (grp.sum() >= st.batch_points
                        or self._updates - int(self._q_t[grp].min()) >= st.max_latency_updates - 1):
                    ready |= grp
            if not ready.any():
                return
        X, y, ids, signs = self._q_X[ready], self._q_y[ready], self._q_id[ready], self._q_s[ready]
        self._q_keep(~ready)
        order = np.argsort(signs, kind="stable")  # removals, target changes, additions
        X, y, ids, signs = X[order], y[order], ids[order], signs[order]
        self.version += 1
        if bulk:
            self._store_changes(X, y, ids, signs)
            self._bulk(X, signs)
        else:
            self._incremental(X, y, ids, signs)

    def _check_extent(self, X: FloatArray) -> None:
        """Refuse points absurdly far from the map (the lattice would have to grow without
        bound); the limit is generous: four times the initial lattice on each side."""
        b = self.basis
        na, nb = self._lat_initial
        ia, ib = b.node(X[:, 0]), b.node(X[:, 1])
        far = ((ia < self._lat_origin[0] - 4 * na) | (ia > self._lat_origin[0] + 5 * na)
               | (ib < self._lat_origin[1] - 4 * nb) | (ib > self._lat_origin[1] + 5 * nb))
        if far.any():
            p = X[np.flatnonzero(far)[0]]
            raise ValueError(f"point ({p[0]:g}, {p[1]:g}) lies far outside the map")

    def _store_changes(self, X: FloatArray, y: FloatArray, ids: IntArray,
                       signs: FloatArray) -> FloatArray:
        """Apply the changes to the data store; returns the old targets of changed points
        (zeros for the others)."""
        old = np.zeros(y.shape)
        rem, chg, add = signs < 0, signs == 0, signs > 0
        if rem.any():
            self._delete(ids[rem])
        for j in np.flatnonzero(chg):
            key, pos = self._where[int(ids[j])]
            bk = self._buckets[key]
            old[j] = bk.y[pos]
            self._sum_y += float(y[j] - bk.y[pos])
            bk.y[pos] = y[j]
        if add.any():
            self._append(X[add], y[add], ids[add])
        return old

    def _incremental(self, X: FloatArray, y: FloatArray, ids: IntArray,
                     signs: FloatArray) -> None:
        """Small batches: points grouped by the hot window that takes them; per group, in
        this order, so that the data store, the band and every window covariance always
        describe the same data: refresh the owner if its neighbourhood changed, store the
        group's changes, update the band, fold them into the other hot windows' covariances,
        Kalman-update the owner (mean weights, covariance, tracked variances)."""
        b = self.basis
        ia, ib = b.node(X[:, 0]), b.node(X[:, 1])
        groups: dict[tuple[int, int], list[int]] = {}
        for cl in self._clusters(X):
            w = self._owner(ia[cl], ib[cl])
            groups.setdefault((w.a0, w.b0), []).extend(int(i) for i in cl)
        T = self._targets(y)
        for (a0, b0), idx in groups.items():
            sel = np.asarray(idx)
            rem, add = sel[signs[sel] < 0], sel[signs[sel] > 0]
            chg = sel[signs[sel] == 0]
            if rem.size:
                # Downdating a covariance by rank-k is unstable (errors grow ~10x per batch of
                # replacements), so removals rebuild: drop every hot window the removed
                # points touch; the owner is rebuilt from the band without them.
                self._store_changes(X[rem], y[rem], ids[rem], signs[rem])
                self._band_update(X[rem], -1.0)
                ra, rb = b.node(X[rem, 0]), b.node(X[rem, 1])
                for key, other in list(self._windows.items()):
                    if other.touches(int(ra.min()) - HALF, int(ra.max()) + HALF + 1,
                                     int(rb.min()) - HALF, int(rb.max()) + HALF + 1):
                        del self._windows[key]
                for key in [k for k, w in self._windows.items() if w.pending_s
                            and any((s < 0).any() for s in w.pending_s)]:
                    del self._windows[key]
            w_or_none = self._windows.get((a0, b0))
            w = w_or_none if w_or_none is not None else self._build_window(a0, b0)
            self._windows.move_to_end((a0, b0))
            w.last_used = self._updates
            if w.dirt_m == math.inf or w.dirt_m > self.settings.refresh_tol:
                # a window never solved (new, or rebuilt after a removal) always is
                self._refresh(w)
            else:
                self._fold_pending(w)
            if rem.size:
                self._rescratch_tracked(X[rem])
            if chg.size:
                # eta_W changes by Phi^T dT / s: mu_W (the exact window solution) by Sigma_W of it
                old = self._store_changes(X[chg], y[chg], ids[chg], signs[chg])
                dT = self._targets(y[chg]) - self._targets(old)
                Phi = self._window_phi(w, X[chg])
                self._apply_dmu(w.a0, w.b0, w.n, w.sigma @ (Phi.T @ dT) / self.noise_var)
            if add.size == 0:
                continue
            self._store_changes(X[add], y[add], ids[add], signs[add])
            self._band_update(X[add], 1.0)
            ia_add, ib_add = ia[add], ib[add]
            for key, other in list(self._windows.items()):
                if other is not w and not self._defer(other, X[add], signs[add], ia_add, ib_add):
                    del self._windows[key]
            self._kalman(w, X[add], T[add], signs[add])
        while self._pending_propagation:
            a0, b0, edge = self._pending_propagation.pop(0)
            self._propagate(a0, b0, edge)

    def _rescratch_tracked(self, X: FloatArray) -> None:
        """Tracked variances near removed points, recomputed from scratch (a removal raises
        the variance; the rank-k downdate is not used, see `_incremental`)."""
        r = 2.0 * self.lengthscale + (HALF + 0.5) * self.basis.h
        x0, x1 = float(X[:, 0].min()) - r, float(X[:, 0].max()) + r
        y0, y1 = float(X[:, 1].min()) - r, float(X[:, 1].max()) + r
        self._rescratch_box(x0, y0, x1, y1)

    def _rescratch_box(self, x0: float, y0: float, x1: float, y1: float) -> None:
        for t in self._tracked.values():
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

    def _bulk(self, X: FloatArray, signs: FloatArray) -> None:
        """Many points at once (already in the data store): update the band, drop the windows
        they touch, then Gauss-Seidel sweeps over windows tiling the points' bounding box."""
        for s in (-1.0, 1.0):
            part = signs == s
            if part.any():
                self._band_update(X[part], s)
        b = self.basis
        n = self.settings.window
        m = self.settings.inner_margin
        ia, ib = b.node(X[:, 0]), b.node(X[:, 1])
        a_lo, a_hi = int(ia.min()) - HALF - m, int(ia.max()) + HALF + m + 1
        b_lo, b_hi = int(ib.min()) - HALF - m, int(ib.max()) + HALF + m + 1
        for key in [k for k, w in self._windows.items()
                    if w.touches(a_lo - BAND, a_hi + BAND, b_lo - BAND, b_hi + BAND)]:
            del self._windows[key]
        # windows overlapping by 2 HALF + 1 nodes: every weight is solved in some window
        # with at least HALF nodes of margin on the side facing its neighbour
        stride = n - 2 * HALF - 1
        starts_a = list(range(a_lo - HALF, a_hi - HALF, stride))
        starts_b = list(range(b_lo - HALF, b_hi - HALF, stride))
        order = [(a, c) for a in starts_a for c in starts_b]
        for sweep in range(self.settings.bulk_sweeps):
            change = 0.0
            for a0, b0 in (order if sweep % 2 == 0 else order[::-1]):
                change = max(change, self._solve_window(a0, b0, n))
            if change * b.c * math.pi * LATTICE_PER_LENGTHSCALE**2 < 1e-4:
                break
        # variances of the tracked sets from scratch inside the box
        self._rescratch_box((a_lo - HALF) * b.h, (b_lo - HALF) * b.h,
                            (a_hi + HALF) * b.h, (b_hi + HALF) * b.h)

    # ------------------------------------------------------------- scratch variance

    def _scratch_var(self, P: FloatArray) -> FloatArray:
        """Latent variance at P from scratch, tile by tile (tile = 2 l): the exact GP on the data
        within `scratch_radius_lengthscales` of the tile, or, when those are more than a window
        has weights, the window model centred on the tile (weights outside it held fixed)."""
        var = np.full(P.shape[0], self.signal_var)
        if P.shape[0] == 0 or self._n == 0:
            return var
        ell = self.lengthscale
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
            D, _ = self._data_in_box(x0 - R, y0 - R, x0 + tile + R, y0 + tile + R)
            Q = P[grp]
            if D.shape[0] == 0:
                continue
            if D.shape[0] <= n * n:
                K = _rbf(D, D, ell, self.signal_var)
                K[np.diag_indices_from(K)] += self.noise_var
                L = cholesky(K, lower=True, check_finite=False)
                V = solve_triangular(L, _rbf(D, Q, ell, self.signal_var), lower=True,
                                     check_finite=False)
                var[grp] = self.signal_var - np.einsum("ij,ij->j", V, V)
            else:
                b = self.basis
                ca = int(b.node(np.array([x0 + tile / 2]))[0]) - n // 2
                cb = int(b.node(np.array([y0 + tile / 2]))[0]) - n // 2
                Pw = self._gather_P(ca, cb, n)
                L = cholesky(Pw, lower=True, check_finite=False)
                Ex = b.c * b.axis(Q[:, 0], ca, n)
                Ey = b.axis(Q[:, 1], cb, n)
                Phi = (Ex[:, :, None] * Ey[:, None, :]).reshape(Q.shape[0], -1)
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

    # ------------------------------------------------------------------- diagnostics

    def kernel(self, A: ArrayLike, B: ArrayLike) -> FloatArray:
        """The exact RBF kernel k(A, B) (paper Eq. 9)."""
        return _rbf(np.asarray(A, float).reshape(-1, 2), np.asarray(B, float).reshape(-1, 2),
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
            "band": int(self._lat.band.nbytes),
            "mu": int(self._lat.mu.nbytes),
            "windows": int(sum(w.sigma.nbytes for w in self._windows.values())),
            "data": int(sum(b.X.nbytes + b.y.nbytes + b.ids.nbytes
                            for b in self._buckets.values())) + 120 * len(self._where),
            "tracked": int(sum(t.var.nbytes + t.f.nbytes + t.gx.nbytes + t.gy.nbytes
                               for t in self._tracked.values())),
        }


# -------------------------------------------------------------------------------- helpers


def _rank_update(S: FloatArray, G: FloatArray, Z: FloatArray) -> None:
    """In place: S -= G Z^T (S symmetric C-contiguous: its transpose view is the F-ordered
    same matrix, so BLAS dgemm updates it without a temporary)."""
    St = S.T
    dgemm(-1.0, G, Z, beta=1.0, c=St, trans_b=1, overwrite_c=1)


def _axis(v: ArrayLike) -> FloatArray:
    a = np.ascontiguousarray(np.asarray(v, dtype=float).ravel())
    if not np.all(np.isfinite(a)):
        raise ValueError("grid axes contain NaN or infinite values")
    return a


def _grid_key(xs: FloatArray, ys: FloatArray) -> bytes:
    return b"g" + np.int64(xs.size).tobytes() + xs.tobytes() + ys.tobytes()


def _near(nodes: IntArray, a0: int, n: int) -> slice:
    """The (sorted) grid nodes whose patch overlaps [a0, a0 + n), as a slice."""
    lo = int(np.searchsorted(nodes, a0 - HALF, side="left"))
    hi = int(np.searchsorted(nodes, a0 + n - 1 + HALF, side="right"))
    return slice(lo, hi)


def _rbf(A: FloatArray, B: FloatArray, ell: float, s2: float) -> FloatArray:
    d2 = (A[:, None, 0] - B[None, :, 0]) ** 2 + (A[:, None, 1] - B[None, :, 1]) ** 2
    return s2 * np.exp(d2 * (-0.5 / ell**2))


_GATHER: dict[tuple[int, int], tuple[IntArray, IntArray]] = {}


def _window_gather(n: int, NB: int) -> tuple[IntArray, IntArray]:
    """Flat indices into P_WW (n^2 x n^2) and, relative to the window's first node, into the
    flattened band of a lattice NB nodes wide, for every pair of window nodes within the band."""
    key = (n, NB)
    if key not in _GATHER:
        u, v, sa, sb, da, db = _window_pairs(n)
        rel = ((sa * NB + sb) * (BAND + 1) + da) * _SW + db
        _GATHER[key] = (u * (n * n) + v, rel)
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


TileId = tuple[int, int]
"""A display tile (i, j): the square [i tile_m, (i + 1) tile_m] x [j tile_m, (j + 1) tile_m]."""


@dataclass(frozen=True)
class TileGrid:
    """Published products of one display tile, shape (len(ys), len(xs)) (row = y)."""

    tile: TileId
    """(i, j) index of the tile."""
    version: int
    """Map version at which these products were published."""
    xs: FloatArray
    """Grid x coordinates [m], both tile edges included (shared with the neighbours)."""
    ys: FloatArray
    """Grid y coordinates [m]."""
    mean: FloatArray
    """Posterior mean."""
    std: FloatArray
    """Posterior (latent) std."""
    grad_x: FloatArray
    """d mean / dx."""
    grad_y: FloatArray
    """d mean / dy."""


class GridSource(Protocol):
    """What a `TileLayer` needs of a GP (`LocalGP`, or the maps' exact backend)."""

    def track_grid(self, xs: ArrayLike, ys: ArrayLike, permanent: bool = False,
                   with_var: bool = True) -> object: ...

    def grid_products(self, xs: ArrayLike, ys: ArrayLike
                      ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]: ...


class TileLayer:
    """Per-tile products for viewers that re-send only what changed.

    The map is cut into square tiles of `tile_m`; each has a grid of points every `res_m`
    (edges included, shared by neighbours). Mean, gradient and variance are tracked on the union
    of these grids (`LocalGP.track_grid`, updated incrementally). After every change of the map,
    `refresh(version)` compares the current products with the ones last published, tile by tile,
    and republishes (stamping the map version) the tiles where any differs by more than its
    tolerance. So `tile_grid` never lags the model by more than the tolerances, and a tile's
    version changes only when its picture really changed (a change of the terrain's data mean
    moves every unexplored tile a little; they are republished once that exceeds `tol_mean`).

    API: `changed_tiles(since_version)` lists the tiles published after that map version
    (a viewer keeps the last version it synced); `tile_grid(tile)` returns the published
    products; `tiles` lists every tile id. Cost of `refresh`: O(grid points of the map), no
    model evaluation (the fields are maintained by the model's updates).
    """

    def __init__(self, gp: GridSource, size_m: tuple[float, float], tile_m: float = 5.0,
                 res_m: float = 0.5, tol_mean: float = 1e-3, tol_std: float = 1e-3,
                 tol_grad: float = 2e-3) -> None:
        k = round(tile_m / res_m)
        if k < 1 or abs(k * res_m - tile_m) > 1e-9:
            raise ValueError(f"tile_m ({tile_m}) must be a multiple of res_m ({res_m})")
        self.gp = gp
        self.tile_m = float(tile_m)
        self.res_m = float(res_m)
        self.k = k
        self.ntx = max(1, math.ceil(size_m[0] / tile_m - 1e-9))
        self.nty = max(1, math.ceil(size_m[1] / tile_m - 1e-9))
        self.xs = np.arange(self.ntx * k + 1) * res_m
        self.ys = np.arange(self.nty * k + 1) * res_m
        self.tol = (float(tol_mean), float(tol_std), float(tol_grad))
        self.version = np.zeros((self.ntx, self.nty), dtype=np.int64)
        self._pub: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        self._version_now = 0

    @property
    def active(self) -> bool:
        """Tiles are tracked only once a viewer asked for them (`changed_tiles`/`tile_grid`):
        a headless mission pays nothing for them."""
        return self._pub is not None

    def _activate(self, version: int) -> None:
        if self._pub is None:
            self.gp.track_grid(self.xs, self.ys, permanent=True)
            self._pub = self._current()
            self.version[:] = version

    @property
    def tiles(self) -> list[TileId]:
        return [(i, j) for i in range(self.ntx) for j in range(self.nty)]

    def _current(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        mean, std, gx, gy = self.gp.grid_products(self.xs, self.ys)
        return mean, std, gx, gy

    def _tile_flags(self, mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(ntx, nty): tiles that contain a True point (shared edges count for both tiles)."""
        k = self.k
        # columns (x): tile i spans points [i k, i k + k]
        cx = np.logical_or.reduceat(mask, np.arange(0, self.ntx * k, k), axis=1)
        cx |= mask[:, k :: k][:, : self.ntx]
        cy = np.logical_or.reduceat(cx, np.arange(0, self.nty * k, k), axis=0)
        cy |= cx[k :: k][: self.nty]
        return cy.T

    def refresh(self, version: int) -> list[TileId]:
        """Republish the tiles whose products moved beyond the tolerances; returns them."""
        self._version_now = version
        if self._pub is None:
            return []
        cur = self._current()
        exceed = np.zeros(cur[0].shape, dtype=bool)
        for new, old, tol in zip(cur, self._pub, (self.tol[0], self.tol[1], self.tol[2],
                                                  self.tol[2]), strict=True):
            exceed |= np.abs(new - old) > tol
        flags = self._tile_flags(exceed)
        changed = [(int(i), int(j)) for i, j in zip(*np.nonzero(flags), strict=True)]
        k = self.k
        assert self._pub is not None
        for i, j in changed:
            sy, sx = slice(j * k, j * k + k + 1), slice(i * k, i * k + k + 1)
            for pub, new in zip(self._pub, cur, strict=True):
                pub[sy, sx] = new[sy, sx]
            self.version[i, j] = version
        return changed

    def changed_tiles(self, since_version: int) -> list[TileId]:
        """Tiles published after map version `since_version` (all tiles for -1)."""
        self._activate(self._version_now)
        i, j = np.nonzero(self.version > since_version)
        return [(int(a), int(b)) for a, b in zip(i, j, strict=True)]

    def tile_grid(self, tile: TileId) -> TileGrid:
        i, j = int(tile[0]), int(tile[1])
        if not (0 <= i < self.ntx and 0 <= j < self.nty):
            raise ValueError(f"tile {tile} outside the map's {self.ntx} x {self.nty} tiles")
        self._activate(self._version_now)
        assert self._pub is not None
        k = self.k
        sy, sx = slice(j * k, j * k + k + 1), slice(i * k, i * k + k + 1)
        mean, std, gx, gy = (a[sy, sx].copy() for a in self._pub)
        xs = np.array(self.xs[sx], dtype=np.float64)
        ys = np.array(self.ys[sy], dtype=np.float64)
        return TileGrid((i, j), int(self.version[i, j]), xs, ys, mean, std, gx, gy)
