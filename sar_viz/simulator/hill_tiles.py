"""Which of the ground truth's hills and ridges reach a point: lists per map tile.

The true terrain is a sum of up to `MAX_HILLS` Gaussian hills and `MAX_RIDGES` ridges
(`ProceduralTerrain`). A hill of height h and width w adds h exp(-d^2 / (2 w^2)) at a distance
d from its centre (a ridge: from its spine): beyond a few widths that is far below round-off,
but evaluating every hill at every sensed point made the sensors' ground truth ~20 ms a step on
huge_area (1000 hills, 24 robots). The map is cut into square tiles; each tile lists the
features whose tail can still exceed `TAIL_BOUND_M / N` (N the number of features of that
sort) somewhere in it, so the ones left out change an elevation by at most `TAIL_BOUND_M` in
total, and its gradient by at most `TileLists.gradient_bound` (see `drop_radius`). Points off
the map (only a caller's own queries: robots are clipped onto the map) are not served by the
tiles.

The lists are kept only when they cull: a terrain with a tile that would list more than
`MAX_KEPT_FRACTION` of its features (paper_default's 9 hills on 20 m) is evaluated in full,
as before, to the bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["TAIL_BOUND_M", "TileGrid", "TileLists", "drop_radius", "rectangle_distance",
           "segment_distance"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int32]
BoolArray = NDArray[np.bool_]

TAIL_BOUND_M = 1e-15
"""The most the hills (and, apart, the ridges) a tile leaves out add to an elevation [m],
anywhere in the tile: about an ulp of a 5 m elevation, 1e13 times below the sensors' noise."""

MIN_TILE_M = 8.0
MAX_TILES = 4096
"""Tiles are at least MIN_TILE_M wide, and at most MAX_TILES of them cover a map (a 500 m map
has 8 m tiles: 3969 of them)."""

MAX_KEPT_FRACTION = 0.5
"""The lists are used only if the longest holds at most this fraction of the features (which
also bounds their memory: 4096 tiles x 500 of 1000 hills, 8 MB of indices)."""


def drop_radius(height_m: FloatArray, width2_m2: FloatArray, bound_m: float) -> FloatArray:
    """The distance beyond which a feature adds less than `bound_m`: |h| exp(-r^2 / (2 w^2)) =
    bound_m, i.e. r = w sqrt(2 ln(|h| / bound_m)) (0 for one lower than the bound).

    Its gradient's magnitude, |h| exp(-d^2 / (2 w^2)) d / w^2, is at most bound_m max(r, w) /
    w^2 beyond r (d exp(-d^2 / (2 w^2)) falls for d > w; and for r < w, |h| exp(-1/2) <
    bound_m): `TileLists.gradient_bound` sums that over the ones left out.
    """
    ratio = np.abs(height_m) / bound_m
    radius: FloatArray = np.sqrt(width2_m2 * 2.0 * np.log(np.maximum(ratio, 1.0)))
    return radius


class TileGrid:
    """Square tiles of at least MIN_TILE_M covering [0, size_x] x [0, size_y]."""

    def __init__(self, size_m: tuple[float, float]) -> None:
        self.size_m = (float(size_m[0]), float(size_m[1]))
        sx, sy = self.size_m
        self.tile_m = max(MIN_TILE_M, math.sqrt(sx * sy / MAX_TILES))
        self.nx = max(1, math.ceil(sx / self.tile_m))
        self.ny = max(1, math.ceil(sy / self.tile_m))

    def row(self, j: int) -> tuple[FloatArray, FloatArray, float, float]:
        """Tile row j's x bounds (lo, hi arrays over the row) and y bounds (lo, hi)."""
        x_lo: FloatArray = np.arange(self.nx, dtype=np.float64) * self.tile_m
        x_hi: FloatArray = np.minimum(x_lo + self.tile_m, self.size_m[0])
        return x_lo, x_hi, j * self.tile_m, min((j + 1) * self.tile_m, self.size_m[1])

    def covers(self, p: FloatArray) -> BoolArray:
        """Which points (k, 2) lie on the map, where the tiles serve them."""
        inside: BoolArray = ((p[:, 0] >= 0.0) & (p[:, 0] <= self.size_m[0])
                             & (p[:, 1] >= 0.0) & (p[:, 1] <= self.size_m[1]))
        return inside

    def tile_of(self, p: FloatArray) -> NDArray[np.int64]:
        """The tile (row-major index) holding each point (k, 2) on the map."""
        ix = np.minimum((p[:, 0] / self.tile_m).astype(np.int64), self.nx - 1)
        iy = np.minimum((p[:, 1] / self.tile_m).astype(np.int64), self.ny - 1)
        out: NDArray[np.int64] = iy * self.nx + ix
        return out


Distances = Callable[[FloatArray, FloatArray, float, float], FloatArray]
"""(x_lo, x_hi, y_lo, y_hi) of a row of tiles -> each feature's distance to each, (N, nx)."""


def rectangle_distance(centers: FloatArray) -> Distances:
    """Distances from points (N, 2) (hill centres) to tiles: exact, 0 inside a tile."""
    def distances(x_lo: FloatArray, x_hi: FloatArray, y_lo: float, y_hi: float) -> FloatArray:
        cx, cy = centers[:, :1], centers[:, 1]
        dx = np.maximum(np.maximum(x_lo[None, :] - cx, cx - x_hi[None, :]), 0.0)
        dy = np.maximum(np.maximum(y_lo - cy, cy - y_hi), 0.0)
        d: FloatArray = np.sqrt(dx**2 + (dy**2)[:, None])
        return d
    return distances


def segment_distance(start: FloatArray, end: FloatArray) -> Distances:
    """Distances from segments (N, 2) -> (N, 2) (ridge spines) to tiles, from below: the
    distance to the tile's centre less its half-diagonal (never more than the true one)."""
    ab = end - start
    len2 = np.sum(ab**2, axis=1)
    safe = np.where(len2 > 0.0, len2, 1.0)

    def distances(x_lo: FloatArray, x_hi: FloatArray, y_lo: float, y_hi: float) -> FloatArray:
        centre = np.stack([0.5 * (x_lo + x_hi), np.full(x_lo.shape, 0.5 * (y_lo + y_hi))], 1)
        half_diag = 0.5 * np.hypot(x_hi - x_lo, y_hi - y_lo)  # (nx,)
        rel = centre[None, :, :] - start[:, None, :]  # (N, nx, 2)
        t = np.clip(np.einsum("nxd,nd->nx", rel, ab) / safe[:, None], 0.0, 1.0)
        t = np.where(len2[:, None] > 0.0, t, 0.0)
        gap = rel - t[:, :, None] * ab[:, None, :]
        d: FloatArray = np.maximum(np.hypot(gap[..., 0], gap[..., 1]) - half_diag[None, :], 0.0)
        return d
    return distances


class TileLists:
    """Per tile of a `TileGrid`, the features that matter there, padded to one length.

    `lists[t]` holds feature indices padded with `pad` (= N: the caller appends a feature of
    zero height to its arrays), so a (k, M) gather evaluates every point against its tile's
    features in one product.
    """

    def __init__(self, grid: TileGrid, lists: IntArray, pad: int,
                 gradient_bound: float) -> None:
        self.grid = grid
        self.lists = lists
        self.pad = pad
        self.gradient_bound = gradient_bound
        """The most the left-out features add to a gradient's norm [m/m]."""

    @classmethod
    def build(cls, grid: TileGrid, distances: Distances, heights: FloatArray,
              widths2: FloatArray) -> TileLists | None:
        """The lists for N features (their distances to tiles, heights and squared widths),
        or None if some tile would keep more than MAX_KEPT_FRACTION of them."""
        n = len(heights)
        if n == 0:
            return None
        reach = drop_radius(heights, widths2, TAIL_BOUND_M / n)
        limit = MAX_KEPT_FRACTION * n
        tiles, features, counts = [], [], []
        for j in range(grid.ny):  # a row of tiles at a time: N x nx distances, bounded
            near = distances(*grid.row(j)) < reach[:, None]  # (N, nx)
            count = near.sum(axis=0)
            if count.max() > limit:
                return None
            tile, feature = np.nonzero(near.T)  # by tile, features ascending within each
            tiles.append(tile + j * grid.nx)
            features.append(feature)
            counts.append(count)
        tile, feature, count = (np.concatenate(a) for a in (tiles, features, counts))
        lists = np.full((grid.nx * grid.ny, max(1, int(count.max()))), n, dtype=np.int32)
        first = np.cumsum(count) - count  # each tile's first entry among the pairs
        lists[tile, np.arange(tile.size) - first[tile]] = feature
        grad_bound = float(TAIL_BOUND_M * np.max(np.maximum(reach, np.sqrt(widths2)) / widths2))
        return cls(grid, lists, n, grad_bound)
