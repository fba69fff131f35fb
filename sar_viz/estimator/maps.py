"""Terrain and belief maps: local GPs over the environment (paper Sec. III-B, III-C; SPEC sec. 4).

Both maps keep one observation per grid cell of `cell_m` (SPEC section 4), so the data are
bounded by the number of cells. The belief map keeps the newest observation of a cell, the
terrain map the first (`cell_policy`). The GP is `sar_viz.estimator.localgp.LocalGP`: its update and
query cost is bounded by the data near the point, independent of the map's size and of the mission's
length, and it matches the exact `sar_viz.estimator.gp.GaussianProcess` to a few millimetres
(tests/test_localgp.py). A map with at most `EXACT_MAX_CELLS` cells (paper_default's 20 x 20 m)
uses the exact GP instead (`backend="auto"`): there its cost is bounded by the cell count and
lower than the local GP's. Each change increments `version`.

Products for viewers and metrics, all maintained incrementally by the GP (their cost does not
grow with the data):
- `grid()`: mean / std / slope on `display_grid` points per axis over the whole map (cached per
  version; what the current viewer draws).
- `changed_tiles(since_version)` / `tile_grid(tile)`: the same products on square tiles of
  `TILE_M` with a point every `TILE_RES_M`, republished only when they changed by more than a
  millimetre (`sar_viz.estimator.localgp.TileLayer`): a viewer of a large map re-sends only those.
- `average_std()` / `average_mean()`: map-wide averages over the cell centres (one point per
  `cell_m` cell, the physical resolution the 20 m mission used), tracked incrementally.

Grid products use an image layout: arrays of shape (len(ys), len(xs)), row = y, column = x.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sar_viz.config import BeliefConfig, BeliefPointConfig, MapConfig, TerrainGPConfig
from sar_viz.estimator.gp import GaussianProcess, PriorMean, as_points
from sar_viz.estimator.localgp import LocalGP, LocalGPSettings, TileGrid, TileId, TileLayer
from sar_viz.grids import bilinear

TILE_M = 5.0
"""Side of a display tile [m]."""
TILE_RES_M = 0.5
"""Spacing of a display tile's grid points [m] (the cell size: one point per cell)."""
MAX_PRIOR_GRIDS = 256
"""A terrain map with a prior keeps the prior on at most ~4x this many grids (the display, the
slope lookup, the tiles a viewer asked for) before it forgets them and recomputes."""


@dataclass(frozen=True)
class TerrainGrid:
    """Terrain GP products on the display grid, shape (len(ys), len(xs)) (row = y)."""

    version: int
    """Map version these products were computed at."""
    xs: NDArray[np.float64]
    """Grid x coordinates [m]."""
    ys: NDArray[np.float64]
    """Grid y coordinates [m]."""
    mean: NDArray[np.float64]
    """Elevation mean [m] (paper Eq. 8)."""
    std: NDArray[np.float64]
    """Elevation std [m]."""
    slope_mag: NDArray[np.float64]
    """|grad mean| [m/m]."""
    grad_x: NDArray[np.float64]
    """d mean / dx [m/m] (paper Eq. 10)."""
    grad_y: NDArray[np.float64]
    """d mean / dy [m/m]."""


@dataclass(frozen=True)
class BeliefGrid:
    """Belief GP products on the display grid, shape (len(ys), len(xs)) (row = y)."""

    version: int
    """Map version these products were computed at."""
    xs: NDArray[np.float64]
    """Grid x coordinates [m]."""
    ys: NDArray[np.float64]
    """Grid y coordinates [m]."""
    mean: NDArray[np.float64]
    """Belief mean."""
    std: NDArray[np.float64]
    """Belief std."""


class _CellBoundedGP:
    """A local GP whose data hold at most one observation per grid cell.

    `keep="newest"`: a new sample replaces the cell's one, unless it carries the same value
    (a second "no subject" in a cleared cell changes nothing); the replacement removes the old
    point from the GP (a window rebuild, ~20 ms). `keep="newest_value"`: the same, but the cell
    keeps the position of its first sample and only takes the newest value (at most half a
    cell, 0.35 m on average, from the newest sample's position, with lengthscales of 1.75-2 m):
    an exact right-hand-side change of the GP, no rebuild; the belief map uses it.
    `keep="first"`: samples for an occupied cell are dropped (the static terrain: a second
    sample of a 0.5 m cell adds almost nothing). Whenever changes enter the GP (at once, or
    batched on large maps: `LOCAL_MAP_SETTINGS`) the version moves and the display tiles are
    refreshed (`TileLayer.refresh`).
    """

    def __init__(self, gp: MapGP, cell_m: float, map_cfg: MapConfig, grid_n: int,
                 keep: str = "newest") -> None:
        if not cell_m > 0.0:
            raise ValueError(f"cell_m must be > 0, got {cell_m}")
        if grid_n < 2:
            raise ValueError(f"display grid must have >= 2 points per axis, got {grid_n}")
        if keep not in ("first", "newest", "newest_value"):
            raise ValueError(f"cell policy must be 'first', 'newest' or 'newest_value', "
                             f"got {keep!r}")
        self.gp = gp
        self.cell_m = float(cell_m)
        self.size_m = (float(map_cfg.size_m[0]), float(map_cfg.size_m[1]))
        self.xs = np.linspace(0.0, self.size_m[0], grid_n)
        self.ys = np.linspace(0.0, self.size_m[1], grid_n)
        ncx = max(1, round(self.size_m[0] / self.cell_m))
        ncy = max(1, round(self.size_m[1] / self.cell_m))
        self.cell_xs = (np.arange(ncx) + 0.5) * self.size_m[0] / ncx
        self.cell_ys = (np.arange(ncy) + 0.5) * self.size_m[1] / ncy
        self._id_of_cell: dict[tuple[int, int], int] = {}
        self._value: dict[int, float] = {}
        self.keep = keep
        self.version = 0
        self.tiles = TileLayer(gp, self.size_m, TILE_M, TILE_RES_M)

    @property
    def n(self) -> int:
        """Number of observations held (<= number of distinct cells observed)."""
        return self.gp.n

    @property
    def max_points(self) -> int:
        """Number of cells covering the map: the bound on n for samples inside the map."""
        return int(np.ceil(self.size_m[0] / self.cell_m) * np.ceil(self.size_m[1] / self.cell_m))

    def cell_of(self, xy: NDArray[np.float64]) -> list[tuple[int, int]]:
        c = np.floor(xy / self.cell_m).astype(int)
        return [(int(a), int(b)) for a, b in c]

    def put(self, xy: ArrayLike, values: ArrayLike) -> None:
        """Insert samples; a sample replaces the cell's previous one (and earlier ones in xy)."""
        pts = as_points(xy, "xy")
        v = np.asarray(values, dtype=float).reshape(-1)
        if v.shape != (pts.shape[0],):
            raise ValueError(f"values must have shape ({pts.shape[0]},), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("values contain NaN or infinite values")
        version = self.gp.version
        if not self._put(pts, v) and self.gp.n_pending:
            # the GP was not called: still age its queue (a queued change enters within the
            # GP's latency even when the robots sense no new cells)
            self.gp.update(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64))
        if self.gp.version != version:
            self.version += 1
            self.tiles.refresh(self.version)

    def _put(self, pts: NDArray[np.float64], v: NDArray[np.float64]) -> bool:
        """The cell policy; True if the GP was given changes."""
        if pts.shape[0] == 0:
            return False
        cells = self.cell_of(pts)
        last: dict[tuple[int, int], int] = {}
        for i, c in enumerate(cells):
            last[c] = i  # within the batch, the newest sample of a cell wins
        take = sorted(last.values())
        if self.keep == "first":
            take = [i for i in take if cells[i] not in self._id_of_cell]
        else:
            take = [i for i in take if cells[i] not in self._id_of_cell
                    or self._value[self._id_of_cell[cells[i]]] != v[i]]
        if not take:
            return False
        held = [i for i in take if cells[i] in self._id_of_cell]
        if self.keep == "newest_value":
            # the cell keeps the position of its first sample and takes the newest value: a
            # change of the GP's targets only, exact and cheap (no downdate)
            change = [self._id_of_cell[cells[i]] for i in held]
            fresh = [i for i in take if cells[i] not in self._id_of_cell]
            ids = self.gp.update(pts[fresh], v[fresh], np.zeros(0, dtype=np.int64),
                                 np.asarray(change, dtype=np.int64), v[held])
            for i, cid in zip(held, change, strict=True):
                self._value[cid] = float(v[i])
            take = fresh
        else:
            stale = [self._id_of_cell[cells[i]] for i in held]
            ids = self.gp.update(pts[take], v[take], np.asarray(stale, dtype=np.int64))
            for sid in stale:
                del self._value[sid]
        for i, new_id in zip(take, ids, strict=True):
            self._id_of_cell[cells[i]] = int(new_id)
            self._value[int(new_id)] = float(v[i])
        return True

    def rebuild(self, gp: MapGP) -> None:
        """Move the data to another GP (new hyperparameters): one bulk solve."""
        self.gp.flush()  # queued samples too
        X, y = self.gp.data()
        ids = self.gp.ids.copy()
        new_ids = gp.update(X, y, np.zeros(0, dtype=np.int64))
        remap = {int(a): int(b) for a, b in zip(ids, new_ids, strict=True)}
        self._id_of_cell = {c: remap[i] for c, i in self._id_of_cell.items()}
        self._value = {remap[i]: val for i, val in self._value.items()}
        self.gp = gp
        self.tiles = TileLayer(gp, self.size_m, TILE_M, TILE_RES_M)
        self.version += 1
        self.tiles.refresh(self.version)


class ExactBackend:
    """The exact `GaussianProcess` behind the interface the maps use of `LocalGP`.

    On a map with at most `EXACT_MAX_CELLS` cells the exact GP is cheaper than the local one
    (its O(n^2) work per update is bounded by the cell count: ~3 ms at 1600 cells against
    ~10 ms for the local GP's window updates) and needs no approximation, so small maps keep
    it (`backend="auto"`); the local GP takes over above.
    """

    def __init__(self, lengthscale: float, signal_var: float, noise_var: float,
                 prior_mean: PriorMean) -> None:
        self.exact = GaussianProcess(lengthscale, signal_var, noise_var, prior_mean,
                                     max_tracked_grids=6)
        self._ids: list[int] = []
        self._next = 0
        self.version = 0
        self.stats: dict[str, int] = {}

    lengthscale = property(lambda self: self.exact.lengthscale)
    signal_var = property(lambda self: self.exact.signal_var)
    noise_var = property(lambda self: self.exact.noise_var)
    mean_value = property(lambda self: self.exact.mean_value)
    n = property(lambda self: self.exact.n)
    n_pending = 0

    @property
    def ids(self) -> NDArray[np.int64]:
        return np.asarray(self._ids, dtype=np.int64)

    def data(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return np.array(self.exact.X), np.array(self.exact.y)

    def update(self, X_new: ArrayLike, y_new: ArrayLike, remove_ids: ArrayLike,
               change_ids: ArrayLike = (), change_y: ArrayLike = ()) -> NDArray[np.int64]:
        """Remove `remove_ids` (and `change_ids`, re-added with `change_y` at the same place),
        then add (X_new, y_new); returns the new ids (changed points keep theirs)."""
        rid = [int(i) for i in np.asarray(remove_ids, dtype=np.int64).ravel()]
        cid = [int(i) for i in np.asarray(change_ids, dtype=np.int64).ravel()]
        cy = np.asarray(change_y, dtype=float).ravel()
        Xn = as_points(X_new, "X_new")
        yn = np.asarray(y_new, dtype=float).reshape(-1)
        # storage positions are only looked up for removals and changes (a terrain map's
        # updates are additions: no O(n) index per update)
        pos = {i: k for k, i in enumerate(self._ids)} if rid or cid else {}
        X_held = self.exact.X
        Xc = np.array([X_held[pos[i]] for i in cid]).reshape(-1, 2)
        drop = [pos[i] for i in rid + cid]
        if drop:
            self.exact.remove(drop)
            gone = set(rid + cid)
            self._ids = [i for i in self._ids if i not in gone]
        new = list(range(self._next, self._next + Xn.shape[0]))
        self._next += Xn.shape[0]
        X = np.concatenate([Xc, Xn])
        if X.shape[0]:
            self.exact.add(X, np.concatenate([cy, yn]))
            self._ids.extend(cid + new)
        self.version += 1
        return np.asarray(new, dtype=np.int64)

    def predict(self, P: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.exact.predict(P)

    def predict_mean(self, P: ArrayLike) -> NDArray[np.float64]:
        return self.exact.predict_mean(P)

    def grad_mean(self, P: ArrayLike) -> NDArray[np.float64]:
        return self.exact.grad_mean(P)

    def grid_products(self, xs: ArrayLike, ys: ArrayLike) -> tuple[
            NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        return self.exact.grid_products(xs, ys)

    def grid_mean_grad(self, xs: ArrayLike, ys: ArrayLike) -> tuple[
            NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        return self.exact.grid_mean_grad(xs, ys)

    def grid_std(self, xs: ArrayLike, ys: ArrayLike) -> NDArray[np.float64]:
        return self.exact.grid_std(xs, ys)

    def grid_average_mean(self, xs: ArrayLike, ys: ArrayLike) -> float:
        return self.exact.grid_average_mean(xs, ys)

    def track_grid(self, xs: ArrayLike, ys: ArrayLike, permanent: bool = False,
                   with_var: bool = True) -> None:
        if with_var:
            self.exact.grid_products(xs, ys)

    def points_mean_var(self, P: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.exact.predict(P)

    def flush(self) -> None:
        """Nothing is queued."""

    def memory_bytes(self) -> dict[str, int]:
        return {"factor": int(self.exact._L.nbytes), "data": int(self.exact.n * 24)}


MapGP = LocalGP | ExactBackend
"""What a map's GP is: the local GP, or the exact one on small maps."""

EXACT_MAX_CELLS = 2500
"""Maps with at most this many cells (25 x 25 m at 0.5 m cells) use the exact GP by default."""

DEFAULT_BACKEND = "auto"
"""The backend of maps constructed without one: "auto", "exact" or "local" (tests set it to
run a whole mission on local maps)."""


LOCAL_MAP_SETTINGS = LocalGPSettings(max_latency_updates=4, batch_points=32,
                                     refresh_tol=math.inf)
"""The local GP of a large map batches each region's samples: a sample enters the model at the
latest 4 steps (1.6 s of walking) after it was sensed, or as soon as its region (a window's
inner square, ~8 m) holds 32 new samples. The per-update cost of a window is mostly fixed
(innovations, tracked grids, folding into the other hot windows), so batching 4 steps cuts the
maps stage about in half on `large_area` (docs/speed.md); the robots plan on a map that lags
their sensors by up to 1.6 s (docs/choices.md). Removals enter at once.

Hot windows are not refreshed (one Gauss-Seidel step before an update when the weights around
them moved): on the mission's terrain map nearly every update found its window "dirty" by the
(loose) bound, and refreshing cost a third of the stage while the map's difference to the exact
GP stayed far inside the large-area accuracy bounds without it (`large_area`, 1000 steps,
batched: max mean difference 0.010 m of 0.03; tests/test_localgp.py checks the mission's own
maps)."""


def uses_local_gp(map_cfg: MapConfig, cell_m: float, backend: str | None = None) -> bool:
    """A map of `map_cfg` with `cell_m` cells runs the local GP (not the exact one)."""
    backend = backend or DEFAULT_BACKEND
    if backend not in ("auto", "exact", "local"):
        raise ValueError(f"backend must be 'auto', 'exact' or 'local', got {backend!r}")
    sx, sy = float(map_cfg.size_m[0]), float(map_cfg.size_m[1])
    cells = math.ceil(sx / cell_m) * math.ceil(sy / cell_m)
    return backend == "local" or (backend == "auto" and cells > EXACT_MAX_CELLS)


def _map_gp(lengthscale: float, signal_var: float, noise_var: float, prior_mean: PriorMean,
            map_cfg: MapConfig, cell_m: float, backend: str | None) -> MapGP:
    sx, sy = float(map_cfg.size_m[0]), float(map_cfg.size_m[1])
    if not uses_local_gp(map_cfg, cell_m, backend):
        return ExactBackend(lengthscale, signal_var, noise_var, prior_mean)
    return LocalGP(lengthscale, signal_var, noise_var, prior_mean,
                   bounds_m=(0.0, 0.0, sx, sy), settings=LOCAL_MAP_SETTINGS)


class _DisplayTiles:
    """The display tiles a map publishes (`TileLayer`), for viewers of large maps."""

    _data: _CellBoundedGP

    @property
    def tile_ids(self) -> list[TileId]:
        """Every display tile (i, j): [i TILE_M, (i + 1) TILE_M] x [j TILE_M, (j + 1) TILE_M]."""
        return self._data.tiles.tiles

    def changed_tiles(self, since_version: int) -> list[TileId]:
        """Display tiles republished after map version `since_version` (-1: all)."""
        return self._data.tiles.changed_tiles(since_version)

    def tile_grid(self, tile: TileId) -> TileGrid:
        """Published mean / std / gradient of one display tile (see `TileLayer`)."""
        return self._data.tiles.tile_grid(tile)


class PriorElevation(Protocol):
    """A prior elevation model m(x) (a coarse public DEM placed on the map:
    `sar_viz.geo.surface.GridSurface`): what the terrain GP's mean is, before any data."""

    def elevation(self, xy: ArrayLike) -> NDArray[np.float64]:
        """m at points (k, 2) -> (k,) [m]."""
        ...

    def gradient(self, xy: ArrayLike) -> NDArray[np.float64]:
        """grad m at points (k, 2) -> (k, 2) [m/m]."""
        ...


class TerrainMap(_DisplayTiles):
    """Terrain elevation GP (paper Sec. III-B): prior mean = mean of the data (SPEC section 2),
    or, with a `prior` elevation model, the prior plus a GP of the residual.

    With `prior` (None by default: then nothing below changes, to the bit), every sample z at x
    enters the GP as z - m(x), the GP's own mean is the residuals' data mean, and every read of
    the estimate adds the prior back: mean m(x) + mu_r(x), gradient grad m + grad mu_r, on
    points, grids, the slope lookup and the display tiles. The std is the residual GP's (the
    prior is taken as exact)."""

    def __init__(self, cfg: TerrainGPConfig, map_cfg: MapConfig,
                 backend: str | None = None, prior: PriorElevation | None = None) -> None:
        self.cfg = cfg
        self.map_cfg = map_cfg
        self.prior = prior
        """The prior elevation model, or None (constant mean)."""
        self.backend = backend or DEFAULT_BACKEND
        """"auto" (the exact GP up to `EXACT_MAX_CELLS` cells, else the local GP), "exact" or
        "local" (None: `DEFAULT_BACKEND`)."""
        gp = _map_gp(cfg.lengthscale_m, cfg.signal_std_m**2, cfg.noise_std_m**2, "data",
                     map_cfg, cfg.cell_m, backend)
        self._data = _CellBoundedGP(gp, cfg.cell_m, map_cfg, cfg.display_grid,
                                    keep=cfg.cell_policy)
        self._grid: TerrainGrid | None = None
        self._slope: tuple[int, NDArray[np.float64]] | None = None
        self._slope_xs = np.linspace(0.0, map_cfg.size_m[0], cfg.slope_grid)
        self._slope_ys = np.linspace(0.0, map_cfg.size_m[1], cfg.slope_grid)
        gp.track_grid(self._slope_xs, self._slope_ys, permanent=True, with_var=False)
        self._prior_grids: dict[tuple[int, int, float, float, float, float],
                                tuple[NDArray[np.float64], ...]] = {}

    # --- the prior elevation model (all no-ops without one) -----------------------------

    def _prior_at(self, pts: NDArray[np.float64]) -> NDArray[np.float64]:
        assert self.prior is not None
        return np.asarray(self.prior.elevation(pts), dtype=float).reshape(-1)

    def _prior_grid(self, xs: ArrayLike, ys: ArrayLike) -> tuple[NDArray[np.float64], ...]:
        """(m, dm/dx, dm/dy) on the grid xs x ys (image layout), cached per grid: the maps ask
        for the same few grids (display, slope lookup, tiles) every version."""
        assert self.prior is not None
        ax, ay = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
        key = (ax.size, ay.size, float(ax[0]), float(ax[-1]), float(ay[0]), float(ay[-1]))
        if key not in self._prior_grids:
            gx, gy = np.meshgrid(ax, ay, indexing="xy")
            pts = np.stack([gx.ravel(), gy.ravel()], axis=-1)
            m = np.asarray(self.prior.elevation(pts), dtype=float).reshape(gx.shape)
            g = np.asarray(self.prior.gradient(pts), dtype=float).reshape(gx.shape + (2,))
            if len(self._prior_grids) > 4 * MAX_PRIOR_GRIDS:
                self._prior_grids.clear()
            self._prior_grids[key] = (m, g[..., 0], g[..., 1])
        return self._prior_grids[key]

    def tile_grid(self, tile: TileId) -> TileGrid:
        """Published mean / std / gradient of one display tile, the prior added back."""
        t = self._data.tiles.tile_grid(tile)
        if self.prior is None:
            return t
        m, mx, my = self._prior_grid(t.xs, t.ys)
        return TileGrid(tile=t.tile, version=t.version, xs=t.xs, ys=t.ys, mean=t.mean + m,
                        std=t.std, grad_x=t.grad_x + mx, grad_y=t.grad_y + my)

    @property
    def gp(self) -> MapGP:
        return self._data.gp

    @property
    def version(self) -> int:
        """Increments on every change of the data or hyperparameters."""
        return self._data.version

    @property
    def n(self) -> int:
        return self._data.n

    @property
    def max_points(self) -> int:
        return self._data.max_points

    def initialize(self, xy: ArrayLike, z: ArrayLike) -> None:
        """Add the initial data set T; fit hyperparameters on it if the config asks for it
        (with the exact GP: the initial set is small)."""
        self.add_samples(xy, z)
        if self.cfg.fit_hyperparameters and self.n >= 2:
            gp = self.gp
            if isinstance(gp, ExactBackend):
                gp.exact.fit_hyperparameters()
                self._data.version += 1
                return
            X, y = gp.data()
            exact = GaussianProcess(gp.lengthscale, gp.signal_var, gp.noise_var,
                                    prior_mean="data").fit(X, y)
            exact.fit_hyperparameters()
            new = _map_gp(exact.lengthscale, exact.signal_var, exact.noise_var, "data",
                          self.map_cfg, self.cfg.cell_m, "local")
            new.track_grid(self._slope_xs, self._slope_ys, permanent=True, with_var=False)
            self._data.rebuild(new)

    def add_samples(self, xy: ArrayLike, z: ArrayLike) -> None:
        """Add elevation samples (k, 2), (k,); one kept per cell (`cfg.cell_policy`); with a
        prior the GP receives the residuals z - m(xy)."""
        if self.prior is None:
            self._data.put(xy, z)
            return
        pts = as_points(xy, "xy")
        self._data.put(pts, np.asarray(z, dtype=float).reshape(-1) - self._prior_at(pts))

    def data(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The observations held: xy (n, 2), elevations z (n,) (copies; with a prior the GP
        holds residuals and the prior is added back)."""
        X, y = self.gp.data()
        if self.prior is None:
            return X, y
        return X, y + self._prior_at(X)

    def predict(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Elevation mean and std [m] at xy (k, 2) (same as `elevation`)."""
        return self.elevation(xy)

    def elevation(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Elevation mean and std [m] at xy (k, 2); the std is computed from the data near
        each point (a few ms per 2 l tile): prefer `grid()` / `tile_grid` for many points."""
        pts = as_points(xy, "xy")
        mean, var = self.gp.predict(pts)
        if self.prior is not None:
            mean = mean + self._prior_at(pts)
        return mean, np.sqrt(var)

    def elevation_mean(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Elevation mean [m] at xy (k, 2): O(11^2) per point."""
        pts = as_points(xy, "xy")
        if self.prior is None:
            return self.gp.predict_mean(pts)
        return self.gp.predict_mean(pts) + self._prior_at(pts)

    def gradient(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Gradient of the elevation mean (k, 2) [m/m] (paper Eq. 10)."""
        pts = as_points(xy, "xy")
        if self.prior is None:
            return self.gp.grad_mean(pts)
        out: NDArray[np.float64] = self.gp.grad_mean(pts) + np.asarray(
            self.prior.gradient(pts), dtype=float)
        return out

    def gradient_grid(self, xs: ArrayLike, ys: ArrayLike
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(d/dx, d/dy) of the elevation mean on the grid xs x ys, image layout (len(ys),
        len(xs)), from the GP's separable products (for the exact GP O(n (nx + ny) + n nx ny)
        matmuls instead of nx ny kernel rows)."""
        _, gx, gy = self.gp.grid_mean_grad(xs, ys)
        if self.prior is not None:
            _, mx, my = self._prior_grid(xs, ys)
            return gx + mx, gy + my
        return gx, gy

    def slopes(
        self, xy: ArrayLike, heading_rad: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(sagittal, lateral) slopes for a robot at xy with heading(s) theta (paper Eq. 11).

        sagittal = gx cos th + gy sin th, lateral = -gx sin th + gy cos th.
        """
        g = self.gradient(xy)
        th = np.broadcast_to(np.asarray(heading_rad, dtype=float), (g.shape[0],))
        c, s = np.cos(th), np.sin(th)
        return g[:, 0] * c + g[:, 1] * s, -g[:, 0] * s + g[:, 1] * c

    def slope_magnitude(self, xy: ArrayLike) -> NDArray[np.float64]:
        """|grad mean| [m/m] at xy."""
        out: NDArray[np.float64] = np.linalg.norm(self.gradient(xy), axis=1)
        return out

    def slope_magnitude_lookup(self, xy: ArrayLike) -> NDArray[np.float64]:
        """|grad mean| at xy, bilinear from a mean-gradient grid (`slope_grid` points per axis)
        that the GP keeps up to date where its data change (no rebuild per version). The
        auction evaluates thousands of ellipse samples per assignment."""
        if self._slope is None or self._slope[0] != self.version:
            _, gx, gy = self.gp.grid_mean_grad(self._slope_xs, self._slope_ys)
            if self.prior is not None:
                _, mx, my = self._prior_grid(self._slope_xs, self._slope_ys)
                gx, gy = gx + mx, gy + my
            self._slope = (self.version, np.hypot(gx, gy))
        return bilinear(self._slope_xs, self._slope_ys, self._slope[1], as_points(xy, "xy"))

    def average_std(self, xs: ArrayLike | None = None, ys: ArrayLike | None = None) -> float:
        """Mean elevation std over a grid [m]: by default the cell centres (one per `cell_m`
        cell over the whole map); any grid passed is tracked from its first request on."""
        if xs is None or ys is None:
            xs, ys = self._data.cell_xs, self._data.cell_ys
        return float(np.mean(self.gp.grid_std(xs, ys)))

    def grid(self) -> TerrainGrid:
        """Grid products on the display grid; recomputed only when `version` changed."""
        if self._grid is None or self._grid.version != self.version:
            self.gp.track_grid(self._data.xs, self._data.ys, permanent=True)
            mean, std, gx, gy = self.gp.grid_products(self._data.xs, self._data.ys)
            if self.prior is not None:
                m, mx, my = self._prior_grid(self._data.xs, self._data.ys)
                mean, gx, gy = mean + m, gx + mx, gy + my
            self._grid = TerrainGrid(
                version=self.version,
                xs=self._data.xs,
                ys=self._data.ys,
                mean=mean,
                std=std,
                slope_mag=np.hypot(gx, gy),
                grad_x=gx,
                grad_y=gy,
            )
        return self._grid


class BeliefMap(_DisplayTiles):
    """Subject-location belief GP (paper Sec. III-C, SPEC section 4), prior mean 0.

    Initial data: for each belief point (p, c), `samples_per_point` samples s ~ N(p, c^2 I) with
    target w exp(-|s - p|^2 / (2 c^2)) (w the point's weight, 1 by default); then "no
    subject" observations add target 0. All data, initial included, obey the one-per-cell rule
    (newest value wins; the cell keeps the position of its first sample, see `_CellBoundedGP`).
    The prior variance is `cfg.signal_std ** 2` (a config value: the belief prior may change).
    """

    def __init__(
        self,
        cfg: BeliefConfig,
        map_cfg: MapConfig,
        points: Sequence[BeliefPointConfig],
        rng: np.random.Generator | None,
        display_grid: int = 100,
        backend: str | None = None,
        *,
        samples: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    ) -> None:
        """`samples`: the training set (xy, targets) as `initial_samples` drew it elsewhere
        (a helper process's copy of a map: `sar_viz.estimator.belief_process`); else it is
        drawn from `rng`."""
        self.cfg = cfg
        self.backend = backend or DEFAULT_BACKEND
        """As `TerrainMap.backend`."""
        gp = _map_gp(cfg.lengthscale_m, cfg.signal_std**2, cfg.noise_std**2, 0.0, map_cfg,
                     cfg.cell_m, backend)
        # the exact GP replaces a cell's point (remove + add, exact); the local GP keeps the
        # cell's first position and changes its value (no downdate, see _CellBoundedGP)
        keep = "newest" if isinstance(gp, ExactBackend) else "newest_value"
        self._data = _CellBoundedGP(gp, cfg.cell_m, map_cfg, display_grid, keep=keep)
        self.points = tuple(points)  # drawn by `world.draw_belief_points` when not configured
        if samples is None:
            if rng is None:
                raise ValueError("a belief map needs an rng or its initial samples")
            samples = self.initial_samples(self.points, cfg.samples_per_point, rng)
        xy, target = samples
        self.initial_xy, self.initial_target = xy, target
        self._data.put(xy, target)
        self._grid: BeliefGrid | None = None

    @staticmethod
    def initial_samples(
        points: Sequence[BeliefPointConfig], per_point: int, rng: np.random.Generator
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The training set B-hat: samples from N(p_i, c_i^2 I), targets exp(-|s-p|^2/2c^2)."""
        xy, target = [], []
        for bp in points:
            p = np.asarray(bp.position_m, dtype=float)
            c = float(bp.confidence_m)
            s = p + c * rng.standard_normal((per_point, 2))
            xy.append(s)
            peak = np.exp(-np.sum((s - p) ** 2, axis=1) / (2.0 * c**2))
            # a point's weight scales its targets (the paper's points all have weight 1: left
            # as they were, to the bit)
            target.append(peak if bp.weight == 1.0 else bp.weight * peak)
        if not xy:
            return np.zeros((0, 2)), np.zeros(0)
        return np.concatenate(xy), np.concatenate(target)

    @property
    def gp(self) -> MapGP:
        return self._data.gp

    @property
    def version(self) -> int:
        return self._data.version

    @property
    def n(self) -> int:
        return self._data.n

    @property
    def max_points(self) -> int:
        return self._data.max_points

    def add_no_subject(self, xy: ArrayLike) -> None:
        """"No subject here" observations: target 0, replacing whatever the cell held."""
        pts = as_points(xy, "xy")
        self._data.put(pts, np.zeros(pts.shape[0]))

    def data(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The observations held: xy (n, 2), belief targets (n,) (copies)."""
        return self.gp.data()

    def predict(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Belief mean and std at xy (same as `mean_std`)."""
        return self.mean_std(xy)

    def mean_std(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Belief mean and std at xy (k, 2), the std from the data near each point."""
        mean, var = self.gp.predict(as_points(xy, "xy"))
        return mean, np.sqrt(var)

    def ucb(self, xy: ArrayLike, alpha_b: float) -> NDArray[np.float64]:
        """Belief score S_b = mean + alpha_b * std (paper Sec. V-A). The point set (the
        candidate targets) is tracked from the first call on: later calls read it, O(k)."""
        mean, var = self.gp.points_mean_var(as_points(xy, "xy"))
        return mean + alpha_b * np.sqrt(var)

    def average_mean(self, xs: ArrayLike | None = None, ys: ArrayLike | None = None) -> float:
        """Mean belief over a grid (the paper's "average belief", Fig. 5a): by default the cell
        centres over the whole map; tracked incrementally (no variance needed)."""
        if xs is None or ys is None:
            xs, ys = self._data.cell_xs, self._data.cell_ys
        return self.gp.grid_average_mean(xs, ys)

    def grid(self) -> BeliefGrid:
        """Mean and std on the display grid; recomputed only when `version` changed."""
        if self._grid is None or self._grid.version != self.version:
            self.gp.track_grid(self._data.xs, self._data.ys, permanent=True)
            mean, std, _, _ = self.gp.grid_products(self._data.xs, self._data.ys)
            self._grid = BeliefGrid(self.version, self._data.xs, self._data.ys, mean, std)
        return self._grid

