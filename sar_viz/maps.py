"""Terrain and belief maps: GPs over the environment with bounded data (paper Sec. III-B, III-C).

Both maps keep one observation per grid cell of `cell_m` (SPEC section 4), so the GP size is
bounded by the number of cells and a tick's cost does not grow over a long mission. The belief
map keeps the newest observation of a cell, the terrain map the first (`cell_policy`, see
`_CellBoundedGP`). Replacing a cell's observation removes the old point from the GP and adds the
new one; both are incremental (see `sar_viz.gp`). Each change increments `version`, so viewers
and the MPC know when to refresh; `grid()` is cached per version.

Grid products use an image layout: arrays of shape (len(ys), len(xs)), row = y, column = x, over
`display_grid` points per axis spanning the map edges inclusive.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sar_viz.config import BeliefConfig, BeliefPointConfig, MapConfig, TerrainGPConfig
from sar_viz.gp import GaussianProcess, as_points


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
    """A GP whose data hold at most one observation per grid cell.

    `keep="newest"`: a new sample replaces the cell's one, unless it carries the same value
    (a second "no subject" in a cleared cell changes nothing worth a downdate).
    `keep="first"`: samples for an occupied cell are dropped. Removing data is the expensive GP
    operation (a rank update of the factor, tens of ms at n ~ 1500), so the static terrain keeps
    its first sample per cell: a second sample of the same 0.5 m cell adds almost nothing.
    """

    def __init__(self, gp: GaussianProcess, cell_m: float, map_cfg: MapConfig, grid_n: int,
                 keep: str = "newest"):
        if not cell_m > 0.0:
            raise ValueError(f"cell_m must be > 0, got {cell_m}")
        if grid_n < 2:
            raise ValueError(f"display grid must have >= 2 points per axis, got {grid_n}")
        self.gp = gp
        self.cell_m = float(cell_m)
        self.size_m = (float(map_cfg.size_m[0]), float(map_cfg.size_m[1]))
        self.xs = np.linspace(0.0, self.size_m[0], grid_n)
        self.ys = np.linspace(0.0, self.size_m[1], grid_n)
        self._cells: list[tuple[int, int]] = []  # cell of each GP data point, storage order
        self._index: dict[tuple[int, int], int] = {}
        self.keep = keep
        self.version = 0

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
        xy = as_points(xy, "xy")
        v = np.asarray(values, dtype=float).reshape(-1)
        if v.shape != (xy.shape[0],):
            raise ValueError(f"values must have shape ({xy.shape[0]},), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("values contain NaN or infinite values")
        if xy.shape[0] == 0:
            return
        cells = self.cell_of(xy)
        last: dict[tuple[int, int], int] = {}
        for i, c in enumerate(cells):
            last[c] = i  # within the batch, the newest sample of a cell wins
        take = sorted(last.values())
        if self.keep == "first":
            take = [i for i in take if cells[i] not in self._index]
        else:
            held = self.gp.y if self.gp.n else np.zeros(0)
            take = [i for i in take
                    if cells[i] not in self._index or held[self._index[cells[i]]] != v[i]]
        if not take:
            return
        stale = [self._index[cells[i]] for i in take if cells[i] in self._index]
        if stale:
            self.gp.remove(stale)
            dead = set(stale)
            self._cells = [c for j, c in enumerate(self._cells) if j not in dead]
        self.gp.add(xy[take], v[take])
        self._cells.extend(cells[i] for i in take)
        self._index = {c: j for j, c in enumerate(self._cells)}
        self.version += 1


class TerrainMap:
    """Terrain elevation GP (paper Sec. III-B): prior mean = mean of the data (SPEC section 2)."""

    def __init__(self, cfg: TerrainGPConfig, map_cfg: MapConfig) -> None:
        self.cfg = cfg
        gp = GaussianProcess(
            lengthscale=cfg.lengthscale_m,
            signal_var=cfg.signal_std_m**2,
            noise_var=cfg.noise_std_m**2,
            prior_mean="data",
        )
        self._data = _CellBoundedGP(gp, cfg.cell_m, map_cfg, cfg.display_grid,
                                    keep=cfg.cell_policy)
        self._grid: TerrainGrid | None = None
        self._slope_grid: tuple[int, NDArray[np.float64]] | None = None
        self._slope_xs = np.linspace(0.0, map_cfg.size_m[0], cfg.slope_grid)
        self._slope_ys = np.linspace(0.0, map_cfg.size_m[1], cfg.slope_grid)

    @property
    def gp(self) -> GaussianProcess:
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
        """Add the initial data set T; fit hyperparameters on it if the config asks for it."""
        self.add_samples(xy, z)
        if self.cfg.fit_hyperparameters and self.n >= 2:
            self.gp.fit_hyperparameters()
            self._data.version += 1

    def add_samples(self, xy: ArrayLike, z: ArrayLike) -> None:
        """Add elevation samples (k, 2), (k,); one kept per cell (`cfg.cell_policy`)."""
        self._data.put(xy, z)

    def elevation(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Elevation mean and std [m] at xy (k, 2)."""
        mean, var = self.gp.predict(as_points(xy, "xy"))
        return mean, np.sqrt(var)

    def elevation_mean(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Elevation mean [m] at xy (k, 2), without the O(n^2)-per-point variance."""
        return self.gp.predict_mean(as_points(xy, "xy"))

    def gradient(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Gradient of the elevation mean (k, 2) [m/m] (paper Eq. 10)."""
        return self.gp.grad_mean(as_points(xy, "xy"))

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
        return np.linalg.norm(self.gradient(xy), axis=1)

    def slope_magnitude_lookup(self, xy: ArrayLike) -> NDArray[np.float64]:
        """|grad mean| at xy, bilinear from a mean-only gradient grid (`slope_grid` points per
        axis, rebuilt once per version). The auction evaluates thousands of ellipse samples per
        assignment; this costs ~0.1 ms instead of an O(n) kernel row per point."""
        if self._slope_grid is None or self._slope_grid[0] != self.version:
            _, gx, gy = self.gp.grid_mean_grad(self._slope_xs, self._slope_ys)
            self._slope_grid = (self.version, np.hypot(gx, gy))
        return bilinear(self._slope_xs, self._slope_ys, self._slope_grid[1], as_points(xy, "xy"))

    def average_std(self, xs: ArrayLike, ys: ArrayLike) -> float:
        """Mean elevation std over the grid xs x ys [m] (a tracked grid: cheap after the first)."""
        return float(np.mean(self.gp.grid_products(xs, ys)[1]))

    def grid(self) -> TerrainGrid:
        """Grid products on the display grid; recomputed only when `version` changed."""
        if self._grid is None or self._grid.version != self.version:
            mean, std, gx, gy = self.gp.grid_products(self._data.xs, self._data.ys)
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


def bilinear(xs: NDArray[np.float64], ys: NDArray[np.float64], values: NDArray[np.float64],
             xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Bilinear interpolation of values[(len(ys), len(xs))] on a regular grid at xy (k, 2);
    points outside the grid take the value at the nearest edge."""
    fx = np.clip((xy[:, 0] - xs[0]) / (xs[1] - xs[0]), 0.0, xs.size - 1.000001)
    fy = np.clip((xy[:, 1] - ys[0]) / (ys[1] - ys[0]), 0.0, ys.size - 1.000001)
    i, j = fx.astype(int), fy.astype(int)
    tx, ty = fx - i, fy - j
    return ((1 - ty) * ((1 - tx) * values[j, i] + tx * values[j, i + 1])
            + ty * ((1 - tx) * values[j + 1, i] + tx * values[j + 1, i + 1]))


class BeliefMap:
    """Subject-location belief GP (paper Sec. III-C, SPEC section 4), prior mean 0.

    Initial data: for each belief point (p, c), `samples_per_point` samples s ~ N(p, c^2 I) with
    target exp(-|s - p|^2 / (2 c^2)); then "no subject" observations add target 0. All data,
    initial included, obey the one-per-cell rule (newest wins).
    """

    def __init__(
        self,
        cfg: BeliefConfig,
        map_cfg: MapConfig,
        points: Sequence[BeliefPointConfig],
        rng: np.random.Generator,
        display_grid: int = 100,
    ) -> None:
        self.cfg = cfg
        gp = GaussianProcess(
            lengthscale=cfg.lengthscale_m,
            signal_var=cfg.signal_std**2,
            noise_var=cfg.noise_std**2,
            prior_mean=0.0,
        )
        self._data = _CellBoundedGP(gp, cfg.cell_m, map_cfg, display_grid)
        self.points = tuple(points)  # drawn by `world.draw_belief_points` when not configured
        xy, target = self.initial_samples(self.points, cfg.samples_per_point, rng)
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
            target.append(np.exp(-np.sum((s - p) ** 2, axis=1) / (2.0 * c**2)))
        if not xy:
            return np.zeros((0, 2)), np.zeros(0)
        return np.concatenate(xy), np.concatenate(target)

    @property
    def gp(self) -> GaussianProcess:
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
        xy = as_points(xy, "xy")
        self._data.put(xy, np.zeros(xy.shape[0]))

    def mean_std(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        mean, var = self.gp.predict(as_points(xy, "xy"))
        return mean, np.sqrt(var)

    def ucb(self, xy: ArrayLike, alpha_b: float) -> NDArray[np.float64]:
        """Belief score S_b = mean + alpha_b * std (paper Sec. V-A)."""
        mean, std = self.mean_std(xy)
        return mean + alpha_b * std

    def average_mean(self, xs: ArrayLike, ys: ArrayLike) -> float:
        """Mean belief over the grid xs x ys (the paper's "average belief", Fig. 5a)."""
        return float(np.mean(self.gp.grid_mean_grad(xs, ys)[0]))

    def grid(self) -> BeliefGrid:
        """Mean and std on the display grid; recomputed only when `version` changed."""
        if self._grid is None or self._grid.version != self.version:
            mean, std, _, _ = self.gp.grid_products(self._data.xs, self._data.ys)
            self._grid = BeliefGrid(self.version, self._data.xs, self._data.ys, mean, std)
        return self._grid
