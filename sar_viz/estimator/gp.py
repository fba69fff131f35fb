"""Exact Gaussian-process regression with an RBF kernel on 2-D inputs (paper Sec. III-A).

Model (paper Eq. 8-10): k(a, b) = signal_var * exp(-|a - b|^2 / (2 lengthscale^2)), observations
y = f(x) + N(0, noise_var), constant prior mean m. With K the training kernel matrix and
L L^T = K + noise_var I (lower Cholesky factor):

    mean(x) = m + k(x)^T alpha,          alpha = (K + noise_var I)^{-1} (y - m)
    var(x)  = signal_var - |L^{-1} k(x)|^2                (latent f, without noise)
    grad(x) = sum_i alpha_i * (-(x - x_i) / lengthscale^2) k(x, x_i)

The gradient is the exact derivative of the mean. (The paper's Eq. 10 prints an extra factor
sigma_f^2 in front of the kernel derivative; the finite-difference test pins the true one.)

Cost model, n data points, k added, r removed:
- `add`: block extension of the Cholesky factor, O(n^2 k) (one triangular solve with k right-hand
  sides) and an O(n^2) back-substitution for alpha. The factor grows in place
  (`sar_viz.estimator.gp_factor`): an addition writes only its own rows, O(n k), and the
  factor's buffer is copied into a larger one when it is full (25 % more room each time).
- `remove`: the factor of the kept points is the kept rows/columns of L plus a rank-r update of
  the trailing block below the first removed index, done with blocked orthogonal transforms:
  O(t^2 (b + r)) with t the number of kept points after the first removed one (<= n) and
  b = 64 the panel width. Never a refactorization.
- `grid_products`: mean and gradient are exact separable matmuls, O(n (nx + ny) + n nx ny).
  The variance of a grid is exact but would cost O(n^2 nx ny) from scratch, so the GP *tracks*
  the last few grids it was asked for and updates their variance on every `add` / `remove` by the
  exact block formula var_new = var_old -/+ |D^{-1} (k_b(x) - W^T k(x))|^2 (W = K^{-1} K_{.,b}),
  computed through low-rank bases of the separable axis factors (exact to round-off):
  O(n k rx ry + k nx ny (rx + k)) with rx, ry ~ 37 for a 100 x 100 grid. That bookkeeping is
  `sar_viz.estimator.gp_grid_variance.TrackedGridVariances`; this class keeps the factor.

Prior mean: a float, or the string "data" for the mean of the current training targets (the
terrain GP's choice, SPEC section 2). alpha is always recomputed against the current mean, so
incremental updates stay equal to a batch fit: we keep beta_y = L^{-1} y and beta_1 = L^{-1} 1
(extended in O(n k) on `add`) and solve alpha = L^{-T} (beta_y - m beta_1), which is O(n^2).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import minimize

from sar_viz.estimator.gp_factor import GrowingFactor
from sar_viz.estimator.gp_grid_variance import TrackedGridVariances, axis_factors

PriorMean = float | Literal["data"]

_PANEL = 64
"""Panel width of the blocked rank-r Cholesky update used by `remove`."""
_MAX_TRACKED_GRIDS = 2
"""Grids whose variance is kept up to date incrementally (display grid + one more)."""
_CHUNK_ELEMS = 4_000_000
"""Largest temporary kernel block (elements) built at once when predicting many points."""


def as_points(X: ArrayLike, name: str) -> NDArray[np.float64]:
    """X as a finite (n, 2) float array (a single (2,) point becomes (1, 2)), or ValueError."""
    arr = np.asarray(X, dtype=float)
    if arr.ndim == 1 and arr.shape == (2,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _as_targets(y: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    arr = np.asarray(y, dtype=float)
    if arr.ndim == 0:
        arr = arr[None]
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _chol_rank_update(L: NDArray[np.float64], V: NDArray[np.float64]) -> None:
    """In place: replace lower-triangular L (m, m) by L' with L' L'^T = L L^T + V V^T.

    Blocked: for each panel of columns, an orthogonal transform (QR of the small panel
    [L_jj, V_j]^T) zeroes V's rows of the panel, and is applied to the rows below with one GEMM.
    """
    m, r = V.shape
    if m == 0 or r == 0:
        return
    V = V.copy()
    for j in range(0, m, _PANEL):
        e = min(j + _PANEL, m)
        b = e - j
        G = np.concatenate([L[j:e, j:e], V[j:e]], axis=1)  # (b, b + r)
        Q, R = np.linalg.qr(G.T, mode="complete")  # G^T = Q R  =>  G Q = R^T = [R_top^T, 0]
        s = np.sign(np.diag(R[:b]))
        s[s == 0.0] = 1.0
        Q[:, :b] *= s  # positive diagonal of the new factor
        L[j:e, j:e] = R[:b].T * s
        if e < m:
            M = np.concatenate([L[e:, j:e], V[e:]], axis=1) @ Q
            L[e:, j:e] = M[:, :b]
            V[e:] = M[:, b:]


def _neg_lml(
    log_params: NDArray[np.float64], fit_noise: bool, noise_var: float, jitter: float,
    r: NDArray[np.float64], d2: NDArray[np.float64],
) -> tuple[float, NDArray[np.float64]]:
    """-log p(r | theta) and its gradient in the log-parameters (log l, log s2[, log noise]),
    for centred targets r and squared distances d2 (noise_var is used unless fitted)."""
    ell = math.exp(log_params[0])
    s2 = math.exp(log_params[1])
    noise = math.exp(log_params[2]) if fit_noise else noise_var
    E = np.exp(d2 * (-0.5 / ell**2))
    K = s2 * E
    K[np.diag_indices_from(K)] += noise + jitter
    try:
        L = cholesky(K, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return 1e25, np.zeros_like(log_params)
    alpha = solve_triangular(L, solve_triangular(L, r, lower=True), lower=True, trans="T")
    n = r.size
    lml = -0.5 * r @ alpha - np.log(np.diag(L)).sum() - 0.5 * n * math.log(2 * math.pi)
    Linv = solve_triangular(L, np.eye(n), lower=True)
    A = np.outer(alpha, alpha) - Linv.T @ Linv  # d lml / dK = A / 2
    grads = [
        0.5 * np.sum(A * (s2 * E * d2 / ell**2)),  # d K / d log l
        0.5 * np.sum(A * (s2 * E)),  # d K / d log s2
    ]
    if fit_noise:
        grads.append(0.5 * noise * np.trace(A))
    return -lml, -np.asarray(grads)


class _AxisMeans:
    """Per data point, the means over a grid's axes of its axis factors (`grid_average_mean`),
    in the order of the data array `X` they were computed for."""

    def __init__(self, X: NDArray[np.float64], ex: NDArray[np.float64],
                 ey: NDArray[np.float64]) -> None:
        self.X, self.ex, self.ey = X, ex, ey

    def kept(self, rows: NDArray[np.int64], X_kept: NDArray[np.float64]) -> _AxisMeans:
        """After a removal: the rows kept (X_kept is X[rows])."""
        return _AxisMeans(X_kept, self.ex[rows], self.ey[rows])

    def extended(self, X: NDArray[np.float64], xs: NDArray[np.float64],
                 ys: NDArray[np.float64],
                 factors: Callable[[NDArray[np.float64], NDArray[np.float64]],
                                   NDArray[np.float64]]) -> _AxisMeans | None:
        """For data X that appended rows to self.X (what `add` does), or None if X is
        another data set."""
        m = self.X.shape[0]
        if X.shape[0] < m or not np.array_equal(X[:m], self.X):
            return None
        new = X[m:]
        return _AxisMeans(X, np.concatenate([self.ex, factors(new[:, 0], xs).mean(axis=1)]),
                          np.concatenate([self.ey, factors(new[:, 1], ys).mean(axis=1)]))


class GaussianProcess:
    """Exact GP regression, RBF kernel, 2-D inputs, incremental add / remove."""

    def __init__(
        self,
        lengthscale: float,
        signal_var: float,
        noise_var: float,
        prior_mean: PriorMean = 0.0,
        jitter: float = 0.0,
        max_tracked_grids: int = _MAX_TRACKED_GRIDS,
    ) -> None:
        self._check_hyper(lengthscale, signal_var, noise_var)
        if max_tracked_grids < 1:
            raise ValueError(f"max_tracked_grids must be >= 1, got {max_tracked_grids}")
        self.max_tracked_grids = int(max_tracked_grids)
        """Grids whose variance is kept up to date incrementally (least recently used dropped)."""
        if not (prior_mean == "data" or isinstance(prior_mean, int | float)):
            raise ValueError(f"prior_mean must be a float or 'data', got {prior_mean!r}")
        if isinstance(prior_mean, int | float) and not math.isfinite(prior_mean):
            raise ValueError("prior_mean must be finite")
        if jitter < 0.0:
            raise ValueError("jitter must be >= 0")
        self.lengthscale = float(lengthscale)
        self.signal_var = float(signal_var)
        self.noise_var = float(noise_var)
        self.prior_mean: PriorMean = prior_mean if prior_mean == "data" else float(prior_mean)
        self.jitter = float(jitter)
        self._clear()

    # ------------------------------------------------------------------ state

    @staticmethod
    def _check_hyper(lengthscale: float, signal_var: float, noise_var: float) -> None:
        for name, v in (
            ("lengthscale", lengthscale),
            ("signal_var", signal_var),
            ("noise_var", noise_var),
        ):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")

    def _clear(self) -> None:
        self._X = np.zeros((0, 2))
        self._y = np.zeros(0)
        if not hasattr(self, "_factor"):
            self._factor = GrowingFactor()
            """L, the lower Cholesky factor of K + noise I (grown in place, `gp_factor`)."""
        self._factor.clear()
        self._beta_y = np.zeros(0)  # L^{-1} y
        self._beta_1 = np.zeros(0)  # L^{-1} 1
        self._alpha: NDArray[np.float64] | None = np.zeros(0)
        self._grids = TrackedGridVariances(self.lengthscale, self.signal_var,
                                           self.max_tracked_grids)
        self._axis_means: tuple[tuple[bytes, float], _AxisMeans] | None = None
        """The metrics grid's key (its axes and the lengthscale) and its per-point axis means."""

    @property
    def _L(self) -> NDArray[np.float64]:
        """The lower Cholesky factor (n, n)."""
        return self._factor.L

    def _solve(self, rhs: NDArray[np.float64], trans: bool = False) -> NDArray[np.float64]:
        """L^-1 rhs, or L^-T rhs with `trans`."""
        return self._factor.solve(rhs, trans)

    @property
    def n(self) -> int:
        """Number of training points."""
        return self._X.shape[0]

    @property
    def X(self) -> NDArray[np.float64]:
        """Training inputs (n, 2), in storage order (read-only view)."""
        v = self._X.view()
        v.flags.writeable = False
        return v

    @property
    def y(self) -> NDArray[np.float64]:
        """Training targets (n,), in storage order (read-only view)."""
        v = self._y.view()
        v.flags.writeable = False
        return v

    @property
    def mean_value(self) -> float:
        """The constant prior mean currently in use (data mean when prior_mean='data')."""
        if self.prior_mean == "data":
            return float(self._y.mean()) if self.n else 0.0
        return float(self.prior_mean)

    @property
    def alpha(self) -> NDArray[np.float64]:
        """(K + noise I)^{-1} (y - m), recomputed lazily after each change."""
        if self._alpha is None:
            rhs = self._beta_y - self.mean_value * self._beta_1
            self._alpha = self._solve(rhs, trans=True)
        return self._alpha

    # ----------------------------------------------------------------- kernel

    def kernel(self, A: ArrayLike, B: ArrayLike) -> NDArray[np.float64]:
        """k(A, B) of shape (len(A), len(B)) (paper Eq. 9)."""
        A = np.asarray(A, dtype=float)
        B = np.asarray(B, dtype=float)
        d2 = (A[:, None, 0] - B[None, :, 0]) ** 2 + (A[:, None, 1] - B[None, :, 1]) ** 2
        out: NDArray[np.float64] = self.signal_var * np.exp(d2 * (-0.5 / self.lengthscale**2))
        return out

    def _axis_factors(self, centres: NDArray[np.float64],
                      grid: NDArray[np.float64]) -> NDArray[np.float64]:
        """exp(-(g - c)^2 / 2 l^2) of shape (len(centres), len(grid)); the RBF is separable."""
        return axis_factors(centres, grid, self.lengthscale)

    def _noise_diag(self) -> float:
        return self.noise_var + self.jitter

    # -------------------------------------------------------------- training

    def fit(self, X: ArrayLike, y: ArrayLike) -> GaussianProcess:
        """Batch fit: replace all data by (X, y) and factorize once, O(n^3 / 3)."""
        X = as_points(X, "X")
        y = _as_targets(y, X.shape[0], "y")
        self._clear()
        if X.shape[0] == 0:
            return self
        K = self.kernel(X, X)
        K[np.diag_indices_from(K)] += self._noise_diag()
        self._factor.replace(self._cholesky(K))
        self._X, self._y = X.copy(), y.copy()
        self._beta_y = self._solve(y)
        self._beta_1 = self._solve(np.ones_like(y))
        self._alpha = None
        return self

    @staticmethod
    def _cholesky(K: NDArray[np.float64]) -> NDArray[np.float64]:
        try:
            L: NDArray[np.float64] = cholesky(K, lower=True, check_finite=False)
            return L
        except np.linalg.LinAlgError as exc:
            raise np.linalg.LinAlgError(
                "kernel matrix is not positive definite; increase noise_var or jitter"
            ) from exc

    def add(self, X_new: ArrayLike, y_new: ArrayLike) -> None:
        """Append observations by extending the Cholesky factor block-wise (no refit).

        [[L, 0], [B^T, D]] with B = L^{-1} K_{o,n}, D D^T = K_nn + noise I - B^T B. O(n^2 k).
        """
        Xn = as_points(X_new, "X_new")
        yn = _as_targets(y_new, Xn.shape[0], "y_new")
        k = Xn.shape[0]
        if k == 0:
            return
        if self.n == 0:
            grids = self._grids
            self.fit(Xn, yn)
            self._grids = grids
            grids.recompute(self._grid_var_full)
            return
        K_on = self.kernel(self._X, Xn)
        K_nn = self.kernel(Xn, Xn)
        K_nn[np.diag_indices_from(K_nn)] += self._noise_diag()
        B = self._solve(K_on)
        D = self._cholesky(K_nn - B.T @ B)
        if self._grids:
            W = self._solve(B, trans=True)
            self._grids.update(self._X, W, Xn, D, sign=-1.0)
        self._factor.append(B, D)  # [[L, 0], [B^T, D]], in place while there is room
        self._beta_y = np.concatenate(
            [self._beta_y, solve_triangular(D, yn - B.T @ self._beta_y, lower=True)]
        )
        self._beta_1 = np.concatenate(
            [self._beta_1, solve_triangular(D, 1.0 - B.T @ self._beta_1, lower=True)]
        )
        self._X = np.concatenate([self._X, Xn])
        self._y = np.concatenate([self._y, yn])
        self._alpha = None

    def remove(self, indices: ArrayLike) -> None:
        """Delete training points by storage index; the kept points keep their relative order.

        The factor of the kept points is L[keep, keep] with its trailing block (rows after the
        first removed index) updated by rank r: O(t^2 (64 + r)), t <= n. Tracked grids are
        updated exactly by the inverse of the `add` formula.
        """
        idx = np.unique(np.asarray(indices, dtype=int).ravel())
        if idx.size == 0:
            return
        if idx[0] < 0 or idx[-1] >= self.n:
            raise ValueError(f"remove: indices must lie in [0, {self.n}), got {idx.min()}..")
        keep = np.ones(self.n, dtype=bool)
        keep[idx] = False
        kept = np.flatnonzero(keep)
        if kept.size == 0:
            grids = self._grids
            self._clear()
            self._grids = grids
            grids.fill(self.signal_var)
            return
        t = int(idx[0])  # every index before the first removed one is kept
        old, L = self._factor.compact(kept.size)
        # Copy L[kept, kept] run by run (runs of consecutive kept indices): a handful of block
        # copies instead of a fancy-indexed temporary.
        cuts = np.flatnonzero(np.diff(kept) != 1) + 1
        starts = np.concatenate([[0], cuts])
        ends = np.concatenate([cuts, [kept.size]])
        for a0, a1 in zip(starts, ends, strict=True):
            src_a = slice(kept[a0], kept[a1 - 1] + 1)
            for b0, b1 in zip(starts, ends, strict=True):
                if b0 > a0:
                    L[a0:a1, b0:b1] = 0.0
                else:
                    L[a0:a1, b0:b1] = old[src_a, kept[b0] : kept[b1 - 1] + 1]
        V = old[np.ix_(kept[t:], idx)]
        _chol_rank_update(L[t:, t:], V)
        X_rem = self._X[idx]
        X_old = self._X
        self._X = self._X[kept]
        if self._axis_means is not None:
            key, hit = self._axis_means
            self._axis_means = (key, hit.kept(kept, self._X)) if hit.X is X_old else None
        self._y = self._y[kept]
        self._beta_y = self._solve(self._y)
        self._beta_1 = self._solve(np.ones(kept.size))
        self._alpha = None
        if self._grids:
            K_kr = self.kernel(self._X, X_rem)
            B = self._solve(K_kr)
            W = self._solve(B, trans=True)
            S = self.kernel(X_rem, X_rem) - B.T @ B
            S[np.diag_indices_from(S)] += self._noise_diag()
            D = self._cholesky(S)
            self._grids.update(self._X, W, X_rem, D, sign=+1.0)

    # ------------------------------------------------------------ prediction

    def predict(self, Xs: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posterior mean and latent variance (without observation noise) at Xs (m, 2)."""
        Xs = as_points(Xs, "Xs")
        m = Xs.shape[0]
        mean = np.full(m, self.mean_value)
        var = np.full(m, self.signal_var)
        if self.n == 0 or m == 0:
            return mean, var
        alpha = self.alpha
        step = max(1, _CHUNK_ELEMS // self.n)
        for s in range(0, m, step):
            Ks = self.kernel(self._X, Xs[s : s + step])  # (n, c)
            mean[s : s + step] += Ks.T @ alpha
            V = self._solve(Ks)
            var[s : s + step] -= np.einsum("ij,ij->j", V, V)
        return mean, np.maximum(var, 0.0)

    def predict_mean(self, Xs: ArrayLike) -> NDArray[np.float64]:
        """Posterior mean only, O(n m) (no triangular solve): for callers that skip the std."""
        Xs = as_points(Xs, "Xs")
        mean = np.full(Xs.shape[0], self.mean_value)
        if self.n == 0:
            return mean
        alpha = self.alpha
        step = max(1, _CHUNK_ELEMS // self.n)
        for s in range(0, Xs.shape[0], step):
            mean[s : s + step] += self.kernel(Xs[s : s + step], self._X) @ alpha
        return mean

    def grad_mean(self, Xs: ArrayLike) -> NDArray[np.float64]:
        """Analytic gradient of the posterior mean (paper Eq. 10), shape (m, 2)."""
        Xs = as_points(Xs, "Xs")
        out = np.zeros((Xs.shape[0], 2))
        if self.n == 0:
            return out
        alpha = self.alpha
        step = max(1, _CHUNK_ELEMS // self.n)
        for s in range(0, Xs.shape[0], step):
            P = Xs[s : s + step]
            Ka = self.kernel(P, self._X) * alpha[None, :]  # (c, n)
            # d k(x, x_i) / dx = -(x - x_i) / l^2 k(x, x_i)
            out[s : s + step] = Ka @ self._X - P * Ka.sum(1)[:, None]
        return out / self.lengthscale**2

    # ----------------------------------------------------------------- grids

    def _grid_var_full(self, xs: NDArray[np.float64],
                       ys: NDArray[np.float64]) -> NDArray[np.float64]:
        """Exact latent variance on the grid from scratch, O(n^2 nx ny); shape (ny, nx)."""
        var = np.full((ys.size, xs.size), self.signal_var)
        if self.n == 0:
            return var
        ex = self._axis_factors(self._X[:, 0], xs)  # (n, nx)
        ey = self._axis_factors(self._X[:, 1], ys)  # (n, ny)
        rows = max(1, _CHUNK_ELEMS // max(1, self.n * xs.size))
        for r0 in range(0, ys.size, rows):
            Ks = self.signal_var * (ey[:, r0 : r0 + rows, None] * ex[:, None, :])
            Ks = Ks.reshape(self.n, -1)
            V = self._solve(Ks)
            var[r0 : r0 + rows] -= np.einsum("ij,ij->j", V, V).reshape(-1, xs.size)
        return var

    def grid_products(
        self, xs: ArrayLike, ys: ArrayLike
    ) -> tuple[
        NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]
    ]:
        """(mean, std, grad_x, grad_y) on the grid xs x ys, each of shape (len(ys), len(xs)).

        Layout is image-like: row index = y, column index = x, so out[k, j] is the value at
        (xs[j], ys[k]). Mean and gradient use the separable kernel (two matmuls); the variance
        is tracked incrementally per grid (see the module docstring); the first request for a
        new grid costs O(n^2 nx ny).
        """
        std = self.grid_std(xs, ys)
        mean, grad_x, grad_y = self.grid_mean_grad(xs, ys)
        return mean, std, grad_x, grad_y

    def grid_std(self, xs: ArrayLike, ys: ArrayLike) -> NDArray[np.float64]:
        """The latent std on the grid xs x ys alone (layout as `grid_products`), read from the
        grid's tracked variance: O(nx ny) once the grid is tracked."""
        xs = np.ascontiguousarray(np.asarray(xs, dtype=float).ravel())
        ys = np.ascontiguousarray(np.asarray(ys, dtype=float).ravel())
        if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ys))):
            raise ValueError("grid axes contain NaN or infinite values")
        var = self._grids.variance(xs, ys, self._grid_var_full)
        std: NDArray[np.float64] = np.sqrt(np.maximum(var, 0.0))
        return std

    def grid_mean_grad(
        self, xs: ArrayLike, ys: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(mean, grad_x, grad_y) on the grid xs x ys, layout as `grid_products`, without the
        variance: two separable matmuls, O(n (nx + ny) + n nx ny), and no grid is tracked."""
        xs = np.ascontiguousarray(np.asarray(xs, dtype=float).ravel())
        ys = np.ascontiguousarray(np.asarray(ys, dtype=float).ravel())
        shape = (ys.size, xs.size)
        if self.n == 0:
            z = np.zeros(shape)
            return np.full(shape, self.mean_value), z, z.copy()
        inv_l2 = 1.0 / self.lengthscale**2
        ex = self._axis_factors(self._X[:, 0], xs)
        ey = self._axis_factors(self._X[:, 1], ys)
        dex = ex * (xs[None, :] - self._X[:, :1]) * -inv_l2
        dey = ey * (ys[None, :] - self._X[:, 1:]) * -inv_l2
        a_ey = (self.signal_var * self.alpha)[:, None] * ey  # (n, ny)
        mean = self.mean_value + a_ey.T @ ex
        grad_x = a_ey.T @ dex
        grad_y = ((self.signal_var * self.alpha)[:, None] * dey).T @ ex
        return mean, grad_x, grad_y

    def grid_average_mean(self, xs: ArrayLike, ys: ArrayLike) -> float:
        """Mean of the posterior mean over the grid xs x ys. The RBF is separable, so the grid
        sum factors per data point: m + sum_i sf^2 alpha_i mean_y(ey_i) mean_x(ex_i),
        O(n (nx + ny)) instead of the grid's O(n nx ny)."""
        xs = np.asarray(xs, dtype=float).ravel()
        ys = np.asarray(ys, dtype=float).ravel()
        if self.n == 0:
            return float(self.mean_value)
        ex, ey = self._grid_axis_means(xs, ys)
        return float(self.mean_value + np.sum(self.signal_var * self.alpha * ex * ey))

    def _grid_axis_means(self, xs: NDArray[np.float64], ys: NDArray[np.float64]
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Each data point's mean_x(ex_i) and mean_y(ey_i) on the grid xs x ys, kept per grid:
        a point's pair depends only on it, so an update computes the new points' only (the
        metrics grid of every step: 0.7 -> ~0.1 ms at 1100 points), the same values to the
        bit (a row's mean does not depend on the other rows)."""
        key = (xs.tobytes() + b"|" + ys.tobytes(), self.lengthscale)
        hit = self._axis_means[1] if self._axis_means and self._axis_means[0] == key else None
        if hit is not None and hit.X is not self._X:
            hit = hit.extended(self._X, xs, ys, self._axis_factors)
        if hit is None:
            hit = _AxisMeans(self._X, self._axis_factors(self._X[:, 0], xs).mean(axis=1),
                             self._axis_factors(self._X[:, 1], ys).mean(axis=1))
        self._axis_means = (key, hit)  # one grid kept: the metrics'
        return hit.ex, hit.ey

    # ------------------------------------------------------ hyperparameters

    def log_marginal_likelihood(
        self,
        lengthscale: float | None = None,
        signal_var: float | None = None,
        noise_var: float | None = None,
    ) -> float:
        """log p(y | X, theta) for the current data (current values where None), O(n^3)."""
        if self.n == 0:
            return 0.0
        lp = [
            math.log(lengthscale or self.lengthscale),
            math.log(signal_var or self.signal_var),
        ]
        fit_noise = noise_var is not None
        if noise_var is not None:
            lp.append(math.log(noise_var))
        d2 = np.sum((self._X[:, None, :] - self._X[None, :, :]) ** 2, axis=-1)
        r = self._y - self.mean_value
        return -_neg_lml(np.asarray(lp), fit_noise, self.noise_var, self.jitter, r, d2)[0]

    def fit_hyperparameters(
        self,
        fit_noise: bool = False,
        lengthscale_bounds: tuple[float, float] = (0.05, 50.0),
        signal_var_bounds: tuple[float, float] = (1e-4, 1e3),
        noise_var_bounds: tuple[float, float] = (1e-8, 1.0),
    ) -> float:
        """Maximize the log marginal likelihood over log-parameters (L-BFGS-B, analytic grad),
        starting from the current values; refactorizes once with the optimum. Returns the LML.
        """
        if self.n < 2:
            raise ValueError("fit_hyperparameters needs at least 2 data points")
        x0 = [math.log(self.lengthscale), math.log(self.signal_var)]
        bounds = [tuple(map(math.log, lengthscale_bounds)), tuple(map(math.log, signal_var_bounds))]
        if fit_noise:
            x0.append(math.log(self.noise_var))
            bounds.append(tuple(map(math.log, noise_var_bounds)))
        d2 = np.sum((self._X[:, None, :] - self._X[None, :, :]) ** 2, axis=-1)
        r = self._y - self.mean_value
        res = minimize(
            _neg_lml,
            np.asarray(x0),
            args=(fit_noise, self.noise_var, self.jitter, r, d2),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
        )
        self.lengthscale = math.exp(res.x[0])
        self.signal_var = math.exp(res.x[1])
        if fit_noise:
            self.noise_var = math.exp(res.x[2])
        X, y = self._X, self._y
        self.fit(X, y)  # tracked grids are dropped: hyperparameters changed
        return float(-res.fun)
