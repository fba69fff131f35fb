"""Display tiles: per-tile map products for viewers that re-send only what changed.

A `TileLayer` reads a GP through the narrow `GridSource` interface (the local GP, or the maps'
exact backend), so it depends on no GP implementation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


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
