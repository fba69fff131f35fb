"""Where the scenario loader refuses things by distance, as discs Edit mode draws (no viser).

The loader (`sar_viz.scenario`) refuses two kinds of position by their distance to a robot's
start:
- a subject or a belief point closer than `belief.min_start_distance_m` to any robot's start
  (so that every mission searches): the `subjects` discs;
- a biped start closer than `mpc.d_lower_m - mpc.eps_m` to another biped's (the team MPC keeps
  bipeds that far apart, SPEC section 7, so a closer start is infeasible from the first tick):
  the `bipeds` discs.

`keep_out_discs` lists them for the edit state's robots. The subject discs overlap (on `tiny`
all four nearly coincide), so they are drawn as their union inside the map, shaded once
(`union_fill`; a translucent disc per start would be darker where they overlap), hatched
(`hatch_segments`: the terrain's own colours stay readable under it) and outlined
(`union_edge`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from sar_viz.config import Scenario

KeepOutRule = Literal["subjects", "bipeds"]

FILL_CELLS = 96
"""Grid cells along the map's longer side for the union's fill (its edge is snapped onto the
circles, so it follows them closely; the outlines are drawn exactly)."""


@dataclass(frozen=True)
class KeepOut:
    """One disc inside which the loader refuses something."""

    robot_index: int
    """Whose start it surrounds: the robot's index in `scenario.robots`."""
    robot_id: str
    center_m: tuple[float, float]
    radius_m: float
    rule: KeepOutRule
    """`subjects`: no subject or belief point inside; `bipeds`: no other biped start inside."""


def keep_out_discs(scenario: Scenario) -> tuple[KeepOut, ...]:
    """The loader's distance rules around `scenario`'s robot starts, in robot order: a
    `subjects` disc around every start (none when the distance is 0), then a `bipeds` disc
    around every biped's."""
    d_subjects = float(scenario.belief.min_start_distance_m)
    d_bipeds = float(scenario.mpc.d_lower_m - scenario.mpc.eps_m)
    out: list[KeepOut] = []
    if d_subjects > 0.0:
        out += [KeepOut(i, r.id, (float(r.start[0]), float(r.start[1])), d_subjects,
                        "subjects") for i, r in enumerate(scenario.robots)]
    if d_bipeds > 0.0:
        out += [KeepOut(i, r.id, (float(r.start[0]), float(r.start[1])), d_bipeds, "bipeds")
                for i, r in enumerate(scenario.robots) if r.kind == "biped"]
    return tuple(out)


def union_distance(points: np.ndarray, discs: Sequence[KeepOut]) -> np.ndarray:
    """For points (..., 2): how far outside the nearest disc each is [m] (<= 0: inside one)."""
    pts = np.asarray(points, dtype=np.float64)
    centers = np.array([d.center_m for d in discs], dtype=np.float64).reshape(-1, 2)
    radii = np.array([d.radius_m for d in discs], dtype=np.float64)
    gaps = np.linalg.norm(pts[..., None, :] - centers, axis=-1) - radii
    return np.asarray(gaps.min(axis=-1))


def union_fill(discs: Sequence[KeepOut], size_m: Sequence[float],
               cells: int = FILL_CELLS) -> tuple[np.ndarray, np.ndarray]:
    """The union of `discs` inside the map [0, w] x [0, h] as triangles: vertices (V, 2) [m]
    and faces (F, 3). A grid cell with a corner inside some disc is drawn, its corners outside
    moved onto the nearest disc's circle (then into the map), so the edge follows the circles
    to well within a cell instead of stepping along the grid."""
    if not discs:
        return np.zeros((0, 2)), np.zeros((0, 3), dtype=np.uint32)
    w, h = float(size_m[0]), float(size_m[1])
    step = max(w, h) / cells
    nx, ny = max(1, round(w / step)), max(1, round(h / step))
    gx, gy = np.meshgrid(np.linspace(0.0, w, nx + 1), np.linspace(0.0, h, ny + 1))
    grid = np.stack([gx, gy], axis=-1)  # (ny + 1, nx + 1, 2)
    inside = union_distance(grid, discs) <= 0.0
    drawn = inside[:-1, :-1] | inside[1:, :-1] | inside[:-1, 1:] | inside[1:, 1:]
    # corners outside every disc, moved onto the circle of the disc they are nearest
    centers = np.array([d.center_m for d in discs], dtype=np.float64)
    radii = np.array([d.radius_m for d in discs], dtype=np.float64)
    offsets = grid[..., None, :] - centers
    dist = np.linalg.norm(offsets, axis=-1)
    nearest = np.argmin(dist - radii, axis=-1)
    off = np.take_along_axis(offsets, nearest[..., None, None], axis=-2)[..., 0, :]
    d = np.take_along_axis(dist, nearest[..., None], axis=-1)[..., 0]
    on_circle = centers[nearest] + off * (radii[nearest] / np.maximum(d, 1e-12))[..., None]
    on_circle = np.clip(on_circle, [0.0, 0.0], [w, h])
    verts = np.where(inside[..., None], grid, on_circle).reshape(-1, 2)
    iy, ix = np.nonzero(drawn)
    a = iy * (nx + 1) + ix  # the cell's corners: a (lower left), b, c (upper right), e
    b, e = a + 1, a + nx + 1
    c = e + 1
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, e], 1)]).astype(np.uint32)
    used = np.unique(faces)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return verts[used], remap[faces].astype(np.uint32)


def hatch_segments(discs: Sequence[KeepOut], size_m: Sequence[float], spacing_m: float,
                   step_m: float) -> np.ndarray:
    """Diagonal hatching of the union of `discs` inside the map: segments (K, 2, 2) [m] along
    the lines x - y = const, `spacing_m` apart, each spanning `step_m` in y (short enough to be
    laid on the terrain), kept where both ends are inside a disc."""
    if not discs:
        return np.zeros((0, 2, 2))
    w, h = float(size_m[0]), float(size_m[1])
    offsets = np.arange(-h + spacing_m / 2.0, w, spacing_m)  # x = y + offset
    ys = np.arange(0.0, h + step_m, step_m)[:, None]  # samples along each line
    xs = ys + offsets[None, :]
    pts = np.stack(np.broadcast_arrays(xs, ys), axis=-1)  # (n_samples, n_lines, 2)
    keep = (union_distance(pts, discs) <= 0.0) & (pts[..., 0] >= 0.0) & (pts[..., 0] <= w) \
        & (pts[..., 1] <= h)
    both = keep[:-1] & keep[1:]
    return np.stack([pts[:-1][both], pts[1:][both]], axis=1)


def union_edge(discs: Sequence[KeepOut], size_m: Sequence[float],
               segments: int) -> np.ndarray:
    """The union's outline inside the map: the pieces of each disc's circle (`segments` per
    circle) outside every other disc, as segments (K, 2, 2) [m]."""
    out: list[np.ndarray] = []
    for k, disc in enumerate(discs):
        a = np.linspace(0.0, 2.0 * np.pi, segments + 1)
        ring = np.asarray(disc.center_m) + disc.radius_m * np.column_stack([np.cos(a),
                                                                             np.sin(a)])
        seg = np.stack([ring[:-1], ring[1:]], axis=1)
        middle = seg.mean(axis=1)
        others = [d for j, d in enumerate(discs) if j != k]
        outside = union_distance(middle, others) > 0.0 if others else np.ones(len(seg), bool)
        on_map = np.all((middle >= 0.0) & (middle <= np.asarray(size_m, dtype=float)), axis=1)
        out.append(seg[outside & on_map])
    return np.concatenate(out) if out else np.zeros((0, 2, 2))


def legend(scenario: Scenario) -> str:
    """What the discs mean, in the loader's keys (the Edit folder shows it while editing)."""
    d_subjects = scenario.belief.min_start_distance_m
    d_bipeds = scenario.mpc.d_lower_m - scenario.mpc.eps_m
    parts = []
    if d_subjects > 0.0:
        parts.append(f"red: no subject or belief point within {d_subjects:g} m of a robot's "
                     "start (belief.min_start_distance_m)")
    if d_bipeds > 0.0:
        parts.append(f"white rings: no biped start within {d_bipeds:g} m of another's "
                     "(mpc.d_lower_m - mpc.eps_m)")
    return ("Keep-out - " + "; ".join(parts) + ".") if parts else ""


__all__ = ["FILL_CELLS", "KeepOut", "KeepOutRule", "hatch_segments", "keep_out_discs",
           "legend", "union_distance", "union_edge", "union_fill"]
