"""Ground truth and sensors: the procedural terrain, true subject positions, wind, measurements.

Nothing here is known to the planner directly: robots learn the terrain through `sense_terrain`
samples (fed to the terrain GP, paper Sec. III-B) and the subjects through `detect_subjects` and
"no subject" samples (fed to the belief GP, paper Sec. III-C). All randomness comes from a
`numpy.random.Generator` passed in; the terrain has its own seed (`terrain.seed`) so that the
same ground is used across mission seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sar_viz.config import (
    BELIEF_MARGIN_FRACTION,
    BeliefPointConfig,
    HillConfig,
    MapConfig,
    RidgeConfig,
    Scenario,
    SensingConfig,
    TerrainConfig,
    WindZoneConfig,
)
from sar_viz.geo.areas import Area, areas_of, contains
from sar_viz.geo.surface import GridSurface, load_map_surface
from sar_viz.grids import flat_points
from sar_viz.kinds import profile
from sar_viz.simulator.hill_tiles import TileGrid, TileLists, rectangle_distance, segment_distance

__all__ = [
    "BELIEF_MARGIN_FRACTION",
    "ProceduralTerrain",
    "RasterTerrain",
    "TrueTerrain",
    "World",
    "draw_belief_points",
    "draw_subject_positions",
    "sample_disk_in_map",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

RIDGE_LENGTH_FRACTION = (0.25, 0.5)
"""Random ridges are this fraction of the map's smaller side long."""


TILED_MIN_WORK = 512
"""A query of fewer points x features than this takes every feature: looking up the tiles costs
more than it saves (measured, one gradient per robot and step: large_area's 233 features x 1.26
with tiles, huge_area's 1018 x 0.85)."""


class ProceduralTerrain:
    """Elevation e(x, y) = base + tilt . (x, y) + sum of Gaussian hills + sum of Gaussian ridges.

    A hill is `h exp(-|p - c|^2 / (2 w^2))`; a ridge is `h exp(-d(p)^2 / (2 w^2))` with `d` the
    distance from p to the ridge's spine segment, so its crest runs along the segment and it
    rounds off like a hill at the ends. The surface is C1, and `gradient` is exact: for the
    ridge, d(d^2)/dp = 2 (p - proj(p)) everywhere (the derivative of the projection drops out
    because p - proj(p) is orthogonal to the spine inside the segment, and proj is constant
    beyond its ends).

    Random hills and ridges are drawn from `terrain.seed` with independent streams, so adding
    random ridges does not move the random hills. Explicit ones come first in `hills`/`ridges`.
    """

    def __init__(self, terrain: TerrainConfig, map_cfg: MapConfig) -> None:
        self.config = terrain
        self.map = map_cfg
        size = np.asarray(map_cfg.size_m, dtype=float)
        hill_seq, ridge_seq = np.random.SeedSequence(terrain.seed).spawn(2)
        self.hills: tuple[HillConfig, ...] = terrain.hills + _random_hills(
            terrain, size, np.random.default_rng(hill_seq)
        )
        self.ridges: tuple[RidgeConfig, ...] = terrain.ridges + _random_ridges(
            terrain, size, np.random.default_rng(ridge_seq)
        )
        self._tilt = np.asarray(terrain.tilt, dtype=float)
        self._hill_c = np.array([h.center_m for h in self.hills], dtype=float).reshape(-1, 2)
        self._hill_h = np.array([h.height_m for h in self.hills], dtype=float)
        self._hill_w2 = np.array([h.width_m for h in self.hills], dtype=float) ** 2
        self._ridge_a = np.array([r.start_m for r in self.ridges], dtype=float).reshape(-1, 2)
        ridge_b = np.array([r.end_m for r in self.ridges], dtype=float).reshape(-1, 2)
        self._ridge_ab = ridge_b - self._ridge_a
        self._ridge_len2 = np.sum(self._ridge_ab**2, axis=1)
        self._ridge_h = np.array([r.height_m for r in self.ridges], dtype=float)
        self._ridge_w2 = np.array([r.width_m for r in self.ridges], dtype=float) ** 2
        self._build_tiles((float(size[0]), float(size[1])), ridge_b)

    def _build_tiles(self, size: tuple[float, float], ridge_b: FloatArray) -> None:
        """Per-tile lists of the hills and of the ridges that reach each tile (`hill_tiles`),
        where they cull; and the tables they gather from, each with a last row of zero height
        (the lists' pad: its bump is exactly 0)."""
        grid = TileGrid(size)
        self._hill_lists = TileLists.build(grid, rectangle_distance(self._hill_c),
                                           self._hill_h, self._hill_w2)
        self._ridge_lists = TileLists.build(grid, segment_distance(self._ridge_a, ridge_b),
                                            self._ridge_h, self._ridge_w2)
        self._grid = grid if self._hill_lists or self._ridge_lists else None
        self._hill_table = np.vstack([
            np.column_stack([self._hill_c, self._hill_h, self._hill_w2]), [[0.0, 0.0, 0.0, 1.0]]])
        self._ridge_table = np.vstack([
            np.column_stack([self._ridge_a, self._ridge_ab, self._ridge_len2, self._ridge_h,
                             self._ridge_w2]), [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]])

    def elevation_and_gradient(self, xy: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Elevation (...,) [m] and its gradient (..., 2) [m/m] at points of shape (..., 2)."""
        return self._evaluate(xy, with_gradient=True)

    def _evaluate(self, xy: ArrayLike, with_gradient: bool) -> tuple[FloatArray, FloatArray]:
        """The elevation and, if asked, its gradient (else only the tilt's part, which no
        caller reads): the sensors read only the elevation and skip the gradient's einsums.

        On the map, with tiles, each point takes only its tile's hills and ridges (the rest
        add less than `hill_tiles.TAIL_BOUND_M`); off it, without tiles, or for a query
        smaller than TILED_MIN_WORK, every one."""
        p, lead = flat_points(xy)
        if self._grid is None or len(p) * (len(self.hills) + len(self.ridges)) < TILED_MIN_WORK:
            z, grad = self._evaluate_points(p, with_gradient, None)
        else:
            on = self._grid.covers(p)
            if on.all():
                z, grad = self._evaluate_points(p, with_gradient, self._grid.tile_of(p))
            else:
                z, grad = np.empty(len(p)), np.empty((len(p), 2))
                z[on], grad[on] = self._evaluate_points(p[on], with_gradient,
                                                        self._grid.tile_of(p[on]))
                z[~on], grad[~on] = self._evaluate_points(p[~on], with_gradient, None)
        return z.reshape(lead), grad.reshape(lead + (2,))

    def _evaluate_points(self, p: FloatArray, with_gradient: bool, tile: IntArray | None
                         ) -> tuple[FloatArray, FloatArray]:
        """`_evaluate` on points (k, 2), each against its tile's lists (`tile`, where there
        are lists) or against every hill and ridge (None)."""
        z = self.config.base_m + p @ self._tilt
        grad = np.broadcast_to(self._tilt, p.shape).copy()
        g = grad if with_gradient else None
        if len(self.hills):
            z = z + self._hills(p, tile, g)
        if len(self.ridges):
            z = z + self._ridges(p, tile, g)
        return z, grad

    def _hills(self, p: FloatArray, tile: IntArray | None, grad: FloatArray | None
               ) -> FloatArray:
        """The hills' bumps summed at the points p (k, 2); their gradients subtracted from
        `grad` (k, 2) in place if given."""
        if tile is None or self._hill_lists is None:
            c, h, w2 = self._hill_c[None, :, :], self._hill_h, self._hill_w2  # (1, H, ...)
        else:
            rows = self._hill_table[self._hill_lists.lists[tile]]  # (k, M, 4)
            c, h, w2 = rows[..., :2], rows[..., 2], rows[..., 3]
        diff = p[:, None, :] - c  # (k, H, 2)
        bump = h * np.exp(-np.sum(diff**2, axis=2) / (2.0 * w2))
        if grad is not None:
            grad -= np.einsum("kh,khd->kd", bump / w2, diff)
        out: FloatArray = bump.sum(axis=1)
        return out

    def _ridges(self, p: FloatArray, tile: IntArray | None, grad: FloatArray | None
                ) -> FloatArray:
        """As `_hills`, for the ridges: the distance is to each ridge's spine segment."""
        if tile is None or self._ridge_lists is None:
            rel = p[:, None, :] - self._ridge_a[None, :, :]  # (k, R, 2)
            ab, len2 = self._ridge_ab, self._ridge_len2
            h, w2 = self._ridge_h, self._ridge_w2
            safe_len2 = np.where(len2 > 0.0, len2, 1.0)
            t = np.clip(np.einsum("krd,rd->kr", rel, ab) / safe_len2, 0.0, 1.0)
            ab = ab[None, :, :]
        else:
            rows = self._ridge_table[self._ridge_lists.lists[tile]]  # (k, M, 7)
            rel = p[:, None, :] - rows[..., :2]
            ab, len2, h, w2 = rows[..., 2:4], rows[..., 4], rows[..., 5], rows[..., 6]
            safe_len2 = np.where(len2 > 0.0, len2, 1.0)
            t = np.clip(np.einsum("krd,krd->kr", rel, ab) / safe_len2, 0.0, 1.0)
        t = np.where(len2 > 0.0, t, 0.0)  # a zero-length ridge is a hill
        diff = rel - t[:, :, None] * ab  # p - proj(p)
        bump = h * np.exp(-np.sum(diff**2, axis=2) / (2.0 * w2))
        if grad is not None:
            grad -= np.einsum("kr,krd->kd", bump / w2, diff)
        out: FloatArray = bump.sum(axis=1)
        return out

    def elevation(self, xy: ArrayLike) -> FloatArray:
        """True elevation [m] at points of shape (..., 2) -> (...)."""
        return self._evaluate(xy, with_gradient=False)[0]

    def gradient(self, xy: ArrayLike) -> FloatArray:
        """Exact gradient (de/dx, de/dy) [m/m] at points of shape (..., 2) -> (..., 2)."""
        return self.elevation_and_gradient(xy)[1]

    def grid(self, xs: ArrayLike, ys: ArrayLike) -> FloatArray:
        """Elevation on a grid for display: Z[i, j] = e(xs[j], ys[i]), shape (len(ys), len(xs))."""
        gx, gy = np.meshgrid(np.asarray(xs, float), np.asarray(ys, float), indexing="xy")
        return self.elevation(np.stack([gx, gy], axis=-1))


class RasterTerrain:
    """Elevation e(x, y) = raster(x, y) + the procedural terrain of the same `[terrain]` table.

    The raster (`terrain.raster`, placed on the map by `sar_viz.geo.surface`) is bilinear
    between its cell centres (or between the nodes it was resampled onto, for a raster in another
    CRS); the procedural tilt, hills and ridges are detail on top of it, drawn exactly as without
    a raster (same seed streams). The gradient is exact: the raster's piecewise one plus the
    procedural one.
    """

    def __init__(self, terrain: TerrainConfig, map_cfg: MapConfig, surface: GridSurface) -> None:
        self.config = terrain
        self.map = map_cfg
        self.surface = surface
        self.detail = ProceduralTerrain(terrain, map_cfg)
        self.hills = self.detail.hills
        self.ridges = self.detail.ridges

    def elevation_and_gradient(self, xy: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Elevation (...,) [m] and its gradient (..., 2) [m/m] at points of shape (..., 2)."""
        z0, g0 = self.surface.elevation_and_gradient(xy)
        z1, g1 = self.detail.elevation_and_gradient(xy)
        return z0 + z1, g0 + g1

    def elevation(self, xy: ArrayLike) -> FloatArray:
        """True elevation [m] at points of shape (..., 2) -> (...)."""
        return self.surface.elevation(xy) + self.detail.elevation(xy)

    def gradient(self, xy: ArrayLike) -> FloatArray:
        """Exact gradient (de/dx, de/dy) [m/m] at points of shape (..., 2) -> (..., 2)."""
        return self.elevation_and_gradient(xy)[1]

    def grid(self, xs: ArrayLike, ys: ArrayLike) -> FloatArray:
        """Elevation on a grid for display: Z[i, j] = e(xs[j], ys[i]), shape (len(ys), len(xs))."""
        gx, gy = np.meshgrid(np.asarray(xs, float), np.asarray(ys, float), indexing="xy")
        return self.elevation(np.stack([gx, gy], axis=-1))


TrueTerrain = ProceduralTerrain | RasterTerrain
"""The ground truth of a mission: procedural, or a raster with procedural detail on top."""


def true_terrain_of(scenario: Scenario) -> TrueTerrain:
    """The scenario's ground truth: `ProceduralTerrain` without `terrain.raster` (exactly as
    before rasters existed), else `RasterTerrain` (the raster read once and cached by
    `sar_viz.geo.surface.load_map_surface`; a `RasterError` if it cannot be used)."""
    terrain = scenario.terrain
    if terrain.raster is None:
        return ProceduralTerrain(terrain, scenario.map)
    cell = None if terrain.raster_cell_m is None else (terrain.raster_cell_m,) * 2
    surface = load_map_surface(terrain.raster, scenario.map, cell=cell,
                               origin=terrain.raster_origin)
    return RasterTerrain(terrain, scenario.map, surface)


def _random_hills(
    terrain: TerrainConfig, size: FloatArray, rng: np.random.Generator
) -> tuple[HillConfig, ...]:
    hills = []
    for _ in range(terrain.n_random_hills):
        center = rng.uniform(0.0, size)
        hills.append(
            HillConfig(
                center_m=(float(center[0]), float(center[1])),
                height_m=float(rng.uniform(*terrain.hill_height_m)),
                width_m=float(rng.uniform(*terrain.hill_width_m)),
            )
        )
    return tuple(hills)


def _random_ridges(
    terrain: TerrainConfig, size: FloatArray, rng: np.random.Generator
) -> tuple[RidgeConfig, ...]:
    ridges = []
    for _ in range(terrain.n_random_ridges):
        start = rng.uniform(0.0, size)
        angle = rng.uniform(0.0, 2.0 * np.pi)
        length = rng.uniform(*RIDGE_LENGTH_FRACTION) * float(np.min(size))
        end = np.clip(start + length * np.array([np.cos(angle), np.sin(angle)]), 0.0, size)
        ridges.append(
            RidgeConfig(
                start_m=(float(start[0]), float(start[1])),
                end_m=(float(end[0]), float(end[1])),
                height_m=float(rng.uniform(*terrain.ridge_height_m)),
                width_m=float(rng.uniform(*terrain.ridge_width_m)),
            )
        )
    return tuple(ridges)


def sample_disk_in_map(
    center: ArrayLike, radius_m: float, n: int, size_m: Sequence[float], rng: np.random.Generator
) -> FloatArray:
    """n points uniform over the disk (center, radius) intersected with the map, shape (n, 2).

    Rejection sampling; if the disk barely touches the map (a robot outside it) and too few
    points land inside, the remainder are drawn in the disk and clipped onto the map.
    """
    c = np.asarray(center, dtype=float).reshape(2)
    size = np.asarray(size_m, dtype=float)
    kept: list[FloatArray] = []
    need = n
    for _ in range(8):
        if need <= 0:
            break
        pts = _uniform_disk(c, radius_m, 4 * need + 4, rng)
        pts = pts[np.all((pts >= 0.0) & (pts <= size), axis=1)][:need]
        kept.append(pts)
        need -= len(pts)
    if need > 0:
        kept.append(np.clip(_uniform_disk(c, radius_m, need, rng), 0.0, size))
    return np.concatenate(kept, axis=0) if kept else np.zeros((0, 2))


def _uniform_disk(c: FloatArray, radius: float, n: int, rng: np.random.Generator) -> FloatArray:
    # r = R sqrt(u) makes the density uniform in area
    r = radius * np.sqrt(rng.uniform(0.0, 1.0, n))
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    return c + np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)


def draw_belief_points(
    scenario: Scenario, rng: np.random.Generator
) -> tuple[BeliefPointConfig, ...]:
    """The initial belief B (SPEC section 2): the explicit points, or `n_random_points` drawn.

    Drawn points are uniform inside the map with a margin of BELIEF_MARGIN_FRACTION of its size
    on every side and at least `belief.min_start_distance_m` from every robot's start (a point
    too close is drawn again), with confidence radii uniform in `belief.confidence_range_m`.
    Consumes no randomness when the points are explicit.
    """
    belief = scenario.belief
    if belief.points:
        return belief.points
    size = np.asarray(scenario.map.size_m, dtype=float)
    margin = BELIEF_MARGIN_FRACTION * size
    xy = np.array([_draw_clear(scenario, lambda: rng.uniform(margin, size - margin), "a belief "
                               "point") for _ in range(belief.n_random_points)]).reshape(-1, 2)
    conf = rng.uniform(*belief.confidence_range_m, belief.n_random_points)
    return tuple(
        BeliefPointConfig(position_m=(float(p[0]), float(p[1])), confidence_m=float(c))
        for p, c in zip(xy, conf, strict=True)
    )


MAX_CLEAR_DRAWS = 1000
"""Draws of a belief point or subject before giving up on keeping clear of the starts."""


def _draw_clear(scenario: Scenario, draw: Callable[[], FloatArray], what: str) -> FloatArray:
    """Draw until the point keeps `belief.min_start_distance_m` from every robot's start."""
    starts = np.array([r.start[:2] for r in scenario.robots], dtype=float).reshape(-1, 2)
    d_min = scenario.belief.min_start_distance_m
    for _ in range(MAX_CLEAR_DRAWS):
        p = draw()
        if not len(starts) or np.min(np.hypot(*(starts - p).T)) >= d_min:
            return p
    raise ValueError(f"could not draw {what} {d_min:g} m from every robot's start in "
                     f"{MAX_CLEAR_DRAWS} tries: lower belief.min_start_distance_m or move the "
                     "belief points")


def _belief_point(p: Any) -> BeliefPointConfig:
    if isinstance(p, BeliefPointConfig):
        return p
    xy, c = p
    return BeliefPointConfig(position_m=(float(xy[0]), float(xy[1])), confidence_m=float(c))


def draw_subject_positions(
    scenario: Scenario,
    belief_points: Sequence[BeliefPointConfig | tuple[ArrayLike, float]],
    rng: np.random.Generator,
) -> FloatArray:
    """True subject positions (n_subjects, 2) in scenario order: explicit, or drawn from
    N(belief point `near_belief`, subject_draw_std_m^2 I), clipped into the map, and drawn again
    while closer than `belief.min_start_distance_m` to a robot's start.

    Only subjects without an explicit position consume randomness (two normal draws a try).
    """
    points = [_belief_point(p) for p in belief_points]
    size = np.asarray(scenario.map.size_m, dtype=float)
    std = scenario.belief.subject_draw_std_m
    out = np.zeros((len(scenario.subjects), 2))
    for i, subject in enumerate(scenario.subjects):
        if subject.position_m is not None:
            out[i] = subject.position_m
            continue
        if not 0 <= subject.near_belief < len(points):
            raise ValueError(
                f"subject {subject.id}: near_belief = {subject.near_belief} but there are "
                f"{len(points)} belief points"
            )
        mean = np.asarray(points[subject.near_belief].position_m, dtype=float)

        def draw_near(mean: FloatArray = mean) -> FloatArray:  # bind this subject's mean
            return np.clip(mean + std * rng.standard_normal(2), 0.0, size)

        out[i] = _draw_clear(scenario, draw_near, f"subject {subject.id}")
    return out


class World:
    """The true environment of one mission: terrain, subjects, wind, and the robots' sensors.

    `belief_points` is the initial belief B (from `draw_belief_points`, shared with whoever
    builds the belief map); subjects without an explicit position are drawn near theirs here,
    with `rng`. `subject_positions` (n_subjects, 2) are the true initial positions in scenario
    order (`subject_ids` names the rows); the mission moves carried subjects itself and passes
    current positions to `detect_subjects`.
    """

    def __init__(
        self,
        scenario: Scenario,
        belief_points: Sequence[BeliefPointConfig | tuple[ArrayLike, float]],
        rng: np.random.Generator,
    ) -> None:
        self.scenario = scenario
        self.map = scenario.map
        self.sensing: SensingConfig = scenario.sensing
        self.terrain: TrueTerrain = true_terrain_of(scenario)
        self.belief_points: tuple[BeliefPointConfig, ...] = tuple(
            _belief_point(p) for p in belief_points
        )
        self.subject_ids: tuple[str, ...] = tuple(x.id for x in scenario.subjects)
        self.subject_positions: FloatArray = draw_subject_positions(
            scenario, self.belief_points, rng
        )
        self.wind_zones: tuple[WindZoneConfig, ...] = scenario.environment.wind_zones
        """Replaceable (e.g. by a GUI that adds zones); the mission's wind toggle is separate."""
        self.wind_areas: tuple[Area, ...] = areas_of(scenario.environment.wind_areas)
        """Polygon wind zones (docs/zones.md), fixed for the mission."""

    # --- geometry ---------------------------------------------------------------------------

    @property
    def size_m(self) -> FloatArray:
        return np.asarray(self.map.size_m, dtype=float)

    def in_map(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether points (..., 2) lie in [0, size_x] x [0, size_y]."""
        p = np.asarray(xy, dtype=float)
        inside: NDArray[np.bool_] = np.all((p >= 0.0) & (p <= self.size_m), axis=-1)
        return inside

    def clip_to_map(self, xy: ArrayLike) -> FloatArray:
        clipped: FloatArray = np.clip(np.asarray(xy, dtype=float), 0.0, self.size_m)
        return clipped

    def wind_mask(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point (..., 2) lies in some wind zone (closed disks) or wind area."""
        p, lead = flat_points(xy)
        inside = np.zeros(len(p), dtype=bool)
        for zone in self.wind_zones:
            inside |= np.sum((p - np.asarray(zone.center_m)) ** 2, axis=1) <= zone.radius_m**2
        if self.wind_areas:
            inside |= contains(self.wind_areas, p)
        return inside.reshape(lead)

    def wind_at(self, xy: ArrayLike) -> bool:
        """O_E1 ground truth at one point (2,): inside a wind zone."""
        return bool(self.wind_mask(np.asarray(xy, dtype=float).reshape(2)))

    # --- sensors (SPEC section 2) -----------------------------------------------------------

    def terrain_radius_m(self, kind: str) -> float:
        """Radius of a robot kind's elevation-sensing footprint [m]."""
        return profile(kind).sensing(self.scenario).footprint_radius_m()

    def detect_radius_m(self, kind: str) -> float:
        """A robot of this kind detects subjects within this distance [m]."""
        return profile(kind).sensing(self.scenario).detect_radius_m

    def sense_terrain(
        self, robot_xy: ArrayLike, kind: str, rng: np.random.Generator,
        radius_m: float | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """One step's elevation measurements: points (k, 2) and noisy elevations (k,) [m].

        k = biped_terrain_samples / quad_terrain_samples points uniform over the footprint disk of
        `radius_m` (default: the kind's nominal footprint, 1.5 m biped, 3 m quadrotor) inside the
        map, each with Gaussian noise of std terrain_noise_std_m.
        """
        xy, noise = self.draw_terrain_samples(robot_xy, kind, rng, radius_m)
        return xy, self.measure_elevations(xy, noise)

    def draw_terrain_samples(
        self, robot_xy: ArrayLike, kind: str, rng: np.random.Generator,
        radius_m: float | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """The random part of `sense_terrain`, in its order: the points (k, 2), then their
        standard-normal noise draws (k,). A team's points are then measured together
        (`measure_elevations`): one evaluation of the ground truth, not one per robot."""
        n = profile(kind).sensing(self.scenario).terrain_samples
        radius = self.terrain_radius_m(kind) if radius_m is None else radius_m
        xy = sample_disk_in_map(robot_xy, radius, n, self.map.size_m, rng)
        return xy, rng.standard_normal(n)

    def measure_elevations(self, xy: FloatArray, noise: FloatArray) -> FloatArray:
        """Noisy elevations [m] at points (k, 2) from standard-normal draws (k,)."""
        z: FloatArray = self.terrain.elevation(xy) + self.sensing.terrain_noise_std_m * noise
        return z

    def detect_subjects(
        self,
        robot_xy: ArrayLike,
        kind: str,
        subjects: Mapping[str, ArrayLike] | None = None,
    ) -> list[str]:
        """Ids of the subjects within the kind's detection radius (inclusive), in given order.

        `subjects` maps id -> current (x, y); default: the true initial positions. Pass only
        the subjects that can still be found (e.g. not yet found ones) to get only those.
        """
        if subjects is None:
            subjects = dict(zip(self.subject_ids, self.subject_positions, strict=True))
        ids = tuple(subjects)
        xy = np.array([np.asarray(p, dtype=float).reshape(-1)[:2] for p in subjects.values()],
                      dtype=float).reshape(-1, 2)
        return self.detect_among(robot_xy, kind, ids, xy)

    def detect_among(self, robot_xy: ArrayLike, kind: str, ids: Sequence[str],
                     xy: FloatArray) -> list[str]:
        """`detect_subjects` for subjects given as ids and positions (n, 2): a team's sensing
        builds the array once a step, not once per robot."""
        radius = self.detect_radius_m(kind)
        robot = np.asarray(robot_xy, dtype=float).reshape(-1)[:2]
        d = xy - robot
        near = np.hypot(d[:, 0], d[:, 1]) <= radius
        return [sid for sid, hit in zip(ids, near, strict=True) if hit]

    def no_subject_samples(
        self,
        robot_xy: ArrayLike,
        kind: str,
        rng: np.random.Generator,
    ) -> FloatArray:
        """Points (k, 2) over the detection footprint where the robot reports "no subject":
        `no_subject_samples` points uniform over the detection disk, inside the map.

        What a detector can claim: nothing fired within its radius. It never depends on where
        undetected subjects are (an earlier version dropped the samples near hidden
        subjects, which used the ground truth); a subject inside the disk is detected in the
        same step (`detect_subjects`), and its belief sample then replaces these in its cell.
        """
        radius = self.detect_radius_m(kind)
        return sample_disk_in_map(
            robot_xy, radius, self.sensing.no_subject_samples, self.map.size_m, rng
        )

    def initial_terrain_data(self, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        """The a-priori terrain data T (paper Sec. II): n_initial_samples uniform over the map,
        with the sensing noise. Points (n, 2), elevations (n,)."""
        n = self.scenario.terrain_gp.n_initial_samples
        xy = rng.uniform(0.0, self.size_m, (n, 2))
        z = self.terrain.elevation(xy) + self.sensing.terrain_noise_std_m * rng.standard_normal(n)
        return xy, z
