"""Terrain window of the team MPC (SPEC section 7): the GP-mean gradient on a local k x k grid
centred on a biped, and the window polynomial the NLP evaluates at the planned steps.

The MPC fits the samples with a least-squares tensor Chebyshev polynomial (smooth, so IPOPT's
exact Hessian is continuous, and cheap) and evaluates it at the planned steps with the
coefficients as NLP *parameters*. The cost of a solver iteration therefore depends on k and the
degree, not on the number n of terrain data behind the GP; the O(k^2 n) gradient evaluations
happen once a tick, outside the solver, in the mission.

Written once for numpy and CasADi: `basis` takes the array namespace (`NP_OPS` here, the CasADi
one in `sar_viz.planner.mpc.block`), so this module needs no solver.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from sar_viz.config import MPCConfig


def window_spacing_m(cfg: MPCConfig) -> float:
    """Grid spacing of a terrain window [m]."""
    return 2.0 * cfg.window_half_m / (cfg.window_cells - 1)


def window_points(center_xy: tuple[float, float] | np.ndarray, cfg: MPCConfig) -> np.ndarray:
    """The (k*k, 2) points at which the mission evaluates the GP-mean gradient for a window.

    Row `i * k + j` is the point (x0 + i h, y0 + j h), (x0, y0) = center - window_half_m.
    """
    k, h = cfg.window_cells, window_spacing_m(cfg)
    origin = np.asarray(center_xy, dtype=float) - cfg.window_half_m
    ii, jj = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    points: np.ndarray = origin + h * np.stack([ii.ravel(), jj.ravel()], axis=-1)
    return points


@dataclass(frozen=True)
class SlopeWindow:
    """Terrain-mean gradient on a k x k grid: gx[i, j], gy[i, j] at origin + h (i, j)."""

    origin_xy: tuple[float, float]
    """Lower-left grid point [m]."""
    spacing_m: float
    """Grid spacing h [m]."""
    gx: np.ndarray
    """d elevation / dx at the grid points, shape (k, k) [m/m]."""
    gy: np.ndarray
    """d elevation / dy at the grid points, shape (k, k) [m/m]."""

    @classmethod
    def from_gradients(
        cls, center_xy: tuple[float, float] | np.ndarray, cfg: MPCConfig, gradients: np.ndarray
    ) -> SlopeWindow:
        """Window from gradients (k*k, 2) evaluated at `window_points(center_xy, cfg)`."""
        k = cfg.window_cells
        g = np.asarray(gradients, dtype=float).reshape(k, k, 2)
        origin = np.asarray(center_xy, dtype=float) - cfg.window_half_m
        return cls(
            (float(origin[0]), float(origin[1])), window_spacing_m(cfg), g[..., 0], g[..., 1]
        )

    @classmethod
    def flat(cls, center_xy: tuple[float, float] | np.ndarray, cfg: MPCConfig) -> SlopeWindow:
        """A window of level ground (no terrain information)."""
        return cls.from_gradients(center_xy, cfg, np.zeros((cfg.window_cells**2, 2)))

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients (d+1, d+1) of the window polynomials fitted to gx and gy."""
        a = fit_matrix(self.gx.shape[0])
        return a @ self.gx @ a.T, a @ self.gy @ a.T

    def gradient(self, xy: np.ndarray) -> np.ndarray:
        """The slope field the MPC sees, evaluated in numpy at points (..., 2): (..., 2)."""
        cx, cy = self.coefficients()
        xy = np.asarray(xy, dtype=float)
        half = 0.5 * self.spacing_m * (self.gx.shape[0] - 1)
        bx, by = basis(xy[..., 0], xy[..., 1], self.origin_xy, half, cx.shape[0] - 1, NP_OPS)
        gx = np.einsum("...m,mn,...n->...", bx, cx, by)
        gy = np.einsum("...m,mn,...n->...", bx, cy, by)
        out: np.ndarray = np.stack([gx, gy], axis=-1)
        return out


WINDOW_DEGREE = 8
"""Degree per axis of the window polynomial. Fitted by least squares to the k x k samples, a
degree-8 tensor Chebyshev series reproduces a GP-mean gradient of lengthscale 1.75 m to 0.05 %
over the 5 m window (a cubic B-spline through the samples: 0.7 %), at 81 instead of 169
coefficients and with no piecewise branches, so IPOPT's exact Hessian is smooth and cheap. It
low-passes features much shorter than the window (lengthscale < ~1 m), which for a slope cost
is benign."""

NP_OPS = SimpleNamespace(fmax=np.maximum, fmin=np.minimum, stack=lambda p: np.stack(p, axis=-1))
"""Array namespace of `basis` for numpy (the CasADi one is in `sar_viz.planner.mpc.block`)."""


def chebyshev(u: Any, degree: int, ops: SimpleNamespace) -> Any:
    """T_0(u) .. T_degree(u) by the three-term recurrence (stable on [-1, 1])."""
    t = [u * 0.0 + 1.0, u]
    for _ in range(degree - 1):
        t.append(2.0 * u * t[-1] - t[-2])
    return ops.stack(t[: degree + 1])


def basis(
    x: Any, y: Any, origin: Any, half_m: float, degree: int, ops: SimpleNamespace
) -> tuple[Any, Any]:
    """Basis values per axis at (x, y); positions outside the window clamp to its edge."""

    def axis(p: Any, o: Any) -> Any:
        return chebyshev(ops.fmin(ops.fmax((p - o) / half_m - 1.0, -1.0), 1.0), degree, ops)

    return axis(x, origin[0]), axis(y, origin[1])


@functools.cache
def fit_matrix(k: int) -> np.ndarray:
    """(d+1, k) least-squares map from k equispaced samples on [-1, 1] to Chebyshev coefficients.

    The 2-D fit of a tensor grid separates: C = A G A^T.
    """
    degree = min(WINDOW_DEGREE, k - 1)
    vander = np.polynomial.chebyshev.chebvander(np.linspace(-1.0, 1.0, k), degree)
    return np.linalg.pinv(vander)


def window_parameters(win: SlopeWindow, cfg: MPCConfig) -> np.ndarray:
    """Parameter slice of one biped's window: origin, then both coefficient grids (row-major)."""
    k = cfg.window_cells
    if win.gx.shape != (k, k) or win.gy.shape != (k, k):
        raise ValueError(f"window grids must be ({k}, {k}), got {win.gx.shape}, {win.gy.shape}")
    if not math.isclose(win.spacing_m, window_spacing_m(cfg), rel_tol=1e-9):
        raise ValueError(f"window spacing {win.spacing_m} != {window_spacing_m(cfg)} m")
    cx, cy = win.coefficients()
    return np.concatenate([np.asarray(win.origin_xy, dtype=float), cx.ravel(), cy.ravel()])
