"""Candidate targets t_i (paper Sec. V-A): the uniform grid over the map, and index arithmetic
on it (`GridIndex`) so the bounded mode finds a robot's nearby candidates without a scan."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sar_viz.planner.auction.aliases import FloatArray, IntArray


def candidate_grid(size_m: tuple[float, float], n: int) -> FloatArray:
    """Candidate targets t_i: cell centres of a uniform grid over [0, sx] x [0, sy] -> (T, 2).

    The grid has `nx = ceil(sqrt(n))` columns (along x) and `ny = ceil(n / nx)` rows (along y),
    so T = nx * ny: exactly n when the grid is full (n=100 -> 10 x 10 at 1, 3, ..., 19 on a
    20 m map; n=90 -> 10 x 9), and otherwise slightly MORE than n (n=50 -> 8 x 7 = 56): the grid
    is kept complete rather than dropping cells, which would leave one side of the map with fewer
    candidates. Callers use len(result). The cell count is the same along x for any map aspect.
    Points are ordered row by row (x fastest).
    """
    if n < 1:
        raise ValueError(f"candidate_grid: n must be >= 1, got {n}")
    sx, sy = float(size_m[0]), float(size_m[1])
    if not (sx > 0 and sy > 0):
        raise ValueError(f"candidate_grid: size_m must be positive, got {size_m}")
    nx = math.ceil(math.sqrt(n))
    ny = math.ceil(n / nx)
    xs = (np.arange(nx) + 0.5) * (sx / nx)
    ys = (np.arange(ny) + 0.5) * (sy / ny)
    gx, gy = np.meshgrid(xs, ys, indexing="xy")
    return np.column_stack([gx.ravel(), gy.ravel()])


@dataclass(frozen=True)
class GridIndex:
    """Index arithmetic on candidates that form a regular grid, row by row (x fastest) -- the
    layout of `candidate_grid`; other candidate sets fall back to a distance scan."""

    candidates: FloatArray
    x0: float
    y0: float
    dx: float
    dy: float
    nx: int
    ny: int

    @staticmethod
    def of(candidates: FloatArray) -> GridIndex | None:
        n_t = len(candidates)
        row_change = np.flatnonzero(candidates[:, 1] != candidates[0, 1])
        nx = int(row_change[0]) if row_change.size else n_t
        if n_t % nx:
            return None
        ny = n_t // nx
        xs, ys = candidates[:nx, 0], candidates[::nx, 1]
        if not (
            np.array_equal(candidates[:, 0], np.tile(xs, ny))
            and np.array_equal(candidates[:, 1], np.repeat(ys, nx))
        ):
            return None
        dx = float(xs[1] - xs[0]) if nx > 1 else math.inf
        dy = float(ys[1] - ys[0]) if ny > 1 else math.inf
        if not (dx > 0 and dy > 0):
            return None
        if (nx > 2 and not np.allclose(np.diff(xs), dx)) or (
            ny > 2 and not np.allclose(np.diff(ys), dy)
        ):
            return None
        return GridIndex(candidates, float(xs[0]), float(ys[0]), dx, dy, nx, ny)

    @property
    def spacing_m(self) -> float:
        finite = [s for s in (self.dx, self.dy) if math.isfinite(s)]
        return max(finite) if finite else 0.0

    def _span(self, lo: float, hi: float, origin: float, step: float, n: int) -> range:
        if not math.isfinite(step):
            return range(0, n)
        # One cell of slack either side; the exact distance test below decides.
        first = max(0, math.floor((lo - origin) / step) - 1)
        last = min(n - 1, math.ceil((hi - origin) / step) + 1)
        return range(first, last + 1)

    def within(self, xy: FloatArray, radius_m: float) -> IntArray:
        """Sorted indices of the candidates with |t - xy| <= radius_m; work ~ radius^2, not T."""
        ix = self._span(xy[0] - radius_m, xy[0] + radius_m, self.x0, self.dx, self.nx)
        iy = self._span(xy[1] - radius_m, xy[1] + radius_m, self.y0, self.dy, self.ny)
        if len(ix) == 0 or len(iy) == 0:
            return np.zeros(0, dtype=np.intp)
        block = (np.arange(iy.start, iy.stop)[:, None] * self.nx
                 + np.arange(ix.start, ix.stop)[None, :]).ravel()
        d = self.candidates[block] - xy
        out: IntArray = block[np.hypot(d[:, 0], d[:, 1]) <= radius_m]
        return out

    def pool(self, max_points: int) -> IntArray:
        """Every s-th column and row (s the smallest stride giving <= max_points), centred."""
        s = 1
        while math.ceil(self.nx / s) * math.ceil(self.ny / s) > max_points:
            s += 1
        cols = np.arange((self.nx - 1) % s // 2, self.nx, s)
        rows = np.arange((self.ny - 1) % s // 2, self.ny, s)
        return (rows[:, None] * self.nx + cols[None, :]).ravel()


def within_scan(candidates: FloatArray, xy: FloatArray, radius_m: float) -> IntArray:
    """Indices of the candidates with |t - xy| <= radius_m, for candidates that are no grid."""
    d = candidates - xy
    return np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) <= radius_m)
