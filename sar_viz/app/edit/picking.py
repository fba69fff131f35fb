"""Picking: where a click on the scene lands, on an item or on the terrain estimate.

Nothing here imports viser. A click arrives as a ray (`click_from_event` makes viser's event
an `commands.EditClick`); `Picker` answers the two questions the editor asks of it:

- which item's marker the ray passes closest to, within the pick radius (`item_under`): a click
  on an item selects it instead of placing a new one;
- where the ray first meets the terrain estimate, the GP-mean height field the scene draws
  (`terrain_hit`, by `ray_hit_heightfield`: march along the ray inside the map, then bisect the
  first crossing).

It also gives the height of the terrain estimate anywhere (`height_at`), which is where the
edit items are drawn, so an item stands where a click on it lands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sar_viz.app.commands import EditClick
from sar_viz.app.edit.editing import EditError, EditState
from sar_viz.grids import bilinear
from sar_viz.record import MissionView

FloatArray = NDArray[np.float64]

PICK_RADIUS_M = 0.6
"""A click whose ray passes this close to an item (on a 20 m map; it grows with the map like
the scene's symbols) selects the item instead of placing a new one [m]."""
RAY_STEPS_PER_CELL = 2
"""Ray-marching samples per grid cell: a crossing cannot hide between two samples unless the
surface folds within half a cell (the GP mean is smooth over its lengthscale, 1.75 m)."""
BISECTIONS = 50
"""Halvings of the first crossing's interval (from half a cell to far below a float's grain)."""
MAX_RAY_COORDINATE = 1e15
"""Largest origin or direction component a click may have (a browser's ray is map-sized)."""


def click_from_event(event: Any) -> EditClick | None:
    """viser's scene click event (or anything with `client_id`, `ray_origin`, `ray_direction`)
    as an `EditClick`; None when its ray is not two triples of numbers."""
    try:
        origin = tuple(float(v) for v in event.ray_origin)
        direction = tuple(float(v) for v in event.ray_direction)
    except (TypeError, ValueError):
        return None
    if len(origin) != 3 or len(direction) != 3:
        return None
    return EditClick(int(event.client_id), (origin[0], origin[1], origin[2]),
                     (direction[0], direction[1], direction[2]))


class Picker:
    """Clicks against the running mission's terrain estimate (`bind` sets the mission)."""

    def __init__(self) -> None:
        self.mission: MissionView | None = None

    def bind(self, mission: MissionView) -> None:
        self.mission = mission

    def terrain(self) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """The terrain estimate's grid (xs, ys, GP mean), or None before a mission is bound."""
        if self.mission is None:
            return None
        grid = self.mission.terrain_grid()
        return grid.xs, grid.ys, grid.layers["mean"]

    def height_at(self, xy: FloatArray) -> FloatArray:
        """Terrain estimate (GP mean) at xy (M, 2): where items stand and clicks land."""
        terrain = self.terrain()
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if terrain is None:
            return np.zeros(len(xy))
        return bilinear(*terrain, xy)

    @staticmethod
    def check_ray(command: EditClick) -> None:
        """EditError unless the click's ray is a ray: finite, map-sized, with a direction."""
        ray = np.array([*command.origin, *command.direction], dtype=np.float64)
        if not (np.all(np.isfinite(ray)) and np.all(np.abs(ray) <= MAX_RAY_COORDINATE)
                and np.any(ray[3:] != 0.0)):
            raise EditError("the click's ray is not a ray (non-finite, huge or zero)")

    def item_under(self, state: EditState, command: EditClick) -> str | None:
        """The key of the item whose marker the ray passes closest to, within the pick radius
        (None: the click is not on an item)."""
        items = state.items()
        if not items:
            return None
        xy = np.array([i.xy for i in items], dtype=np.float64)
        z = np.asarray(self.height_at(xy), dtype=np.float64)
        dist = ray_point_distance(command.origin, command.direction, np.column_stack([xy, z]))
        best = int(np.argmin(dist))
        radius = PICK_RADIUS_M * max(1.0, state.map_scale_m / 20.0)
        return items[best].key if dist[best] <= radius else None

    def terrain_hit(self, command: EditClick) -> tuple[float, float]:
        """Where the click's ray first meets the terrain estimate (x, y) [m]; EditError when it
        misses it."""
        terrain = self.terrain()
        hit = None if terrain is None else ray_hit_heightfield(command.origin,
                                                               command.direction, *terrain)
        if hit is None:
            raise EditError("the click missed the terrain")
        return float(hit[0]), float(hit[1])


# ---------------------------------------------------------------------------------------------
# Ray casting onto a height field


def ray_hit_heightfield(origin: Sequence[float], direction: Sequence[float], xs: FloatArray,
                        ys: FloatArray, z: FloatArray) -> FloatArray | None:
    """Where the ray `origin + t direction` (t >= 0) first meets the height field z(x, y)
    (`grids.bilinear` over the uniform grid `xs` x `ys`, `z` of shape (len(ys), len(xs))), or
    None when it misses it (passes beside the map, above the highest point, or points away).

    The ray is clipped to the grid's box and to the field's height range (slab method), sampled
    `RAY_STEPS_PER_CELL` times a cell, and the first sign change of ray height minus surface
    height is bisected. A ray that starts below the surface hits where it first comes out
    above it is never reported: only a downward crossing (from above) counts.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    if len(xs) < 2 or len(ys) < 2 or z.shape != (len(ys), len(xs)):
        return None
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d)) and np.all(np.isfinite(z))):
        return None
    norm = float(np.linalg.norm(d))
    if not norm > 0.0 or not math.isfinite(norm):
        return None
    d = d / norm
    # The box around the height field, 1 m higher and lower: a far origin (a camera 1e15 m
    # away) loses that much precision in o + t d, so the ray is clipped to the box, moved to
    # where it enters it, and clipped again from there with numbers of the map's size.
    lo = np.array([xs[0], ys[0], float(z.min()) - 1.0])
    hi = np.array([xs[-1], ys[-1], float(z.max()) + 1.0])
    clipped = _clip_to_box(o, d, lo, hi)
    if clipped is None:
        return None
    o = o + clipped[0] * d
    clipped = _clip_to_box(o, d, lo - 1e-9, hi + 1e-9)
    if clipped is None:
        return None
    t0, t1 = clipped
    cell = min(float(np.min(np.diff(xs))), float(np.min(np.diff(ys))))
    horizontal = math.hypot(d[0], d[1])
    # A step moves at most half a cell sideways; a (nearly) vertical ray needs only two samples.
    step = cell / RAY_STEPS_PER_CELL / max(horizontal, 1e-9)
    n = int(min(max(2, math.ceil((t1 - t0) / step) + 1), 200_000))
    ts = np.linspace(t0, t1, n)
    pts = o + ts[:, None] * d
    gap = pts[:, 2] - bilinear(xs, ys, z, pts[:, :2])
    above = gap > 0.0
    down = np.nonzero(above[:-1] & ~above[1:])[0]
    if not len(down):
        return None
    a, b = float(ts[down[0]]), float(ts[down[0] + 1])
    for _ in range(BISECTIONS):
        mid = 0.5 * (a + b)
        p = o + mid * d
        g = p[2] - float(bilinear(xs, ys, z, p[None, :2])[0])
        if g > 0.0:
            a = mid
        else:
            b = mid
    hit: FloatArray = o + b * d
    return hit


def _clip_to_box(o: FloatArray, d: FloatArray, lo: FloatArray, hi: FloatArray
                 ) -> tuple[float, float] | None:
    """The ray's parameter interval [t0, t1] (t >= 0) inside the box (slab method)."""
    t0, t1 = 0.0, math.inf
    for k in range(3):
        if abs(d[k]) < 1e-15:
            if not lo[k] <= o[k] <= hi[k]:
                return None
            continue
        a, b = (lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    if not t0 <= t1 or not math.isfinite(t1):
        return None
    return t0, t1


def ray_point_distance(origin: Sequence[float], direction: Sequence[float],
                       points: FloatArray) -> FloatArray:
    """Distance from each point (M, 3) to the ray (behind the origin: to the origin)."""
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    d = d / max(float(np.linalg.norm(d)), 1e-300)
    rel = np.asarray(points, dtype=np.float64).reshape(-1, 3) - o
    t = np.maximum(rel @ d, 0.0)
    out: FloatArray = np.linalg.norm(rel - t[:, None] * d, axis=1)
    return out
