"""Where a generated scenario's belief points, subjects and wind zones lie (its ground truth).

The generator writes the true subject positions (the planner never reads them: it sees only
the belief points, as the paper's reports). Belief points are two per subject (the paper's 4
for 2): they are spread over the map by best-candidate sampling (each new point the farthest
from the earlier ones of `BEST_OF` draws), inside the margins the loader's random points keep
(10 % of each side) and at least `belief.min_start_distance_m` from every start; then a random
half of them get a subject each, drawn near its point as the loader draws one (a normal of
std `belief.subject_draw_std_m`), again clear of the starts. Points and subjects go on gentle
ground where there is some (the true terrain's steepest |slope| within 1.5 m below 80 % of
`environment.slope_limit`), so a subject is not untraversable by construction (as `rugged`
keeps its subjects in the valleys).

Wind zones (`--wind`) cover half of the subjects whose formula has a wind branch (at least
one): each zone holds its subject inside half its radius, off centre, so that the zone does not
mark the subject's spot for a viewer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from sar_viz.config import (
    BELIEF_MARGIN_FRACTION,
    BeliefConfig,
    BeliefPointConfig,
    EnvironmentConfig,
    WindZoneConfig,
)
from sar_viz.simulator.world import ProceduralTerrain

__all__ = ["BeliefLayout", "NoRoom", "StartKeepOut", "TrueSlope", "place_belief", "place_wind"]

FloatArray = NDArray[np.float64]

BELIEF_POINTS_PER_SUBJECT = 2
BEST_OF = 24
"""Draws per spread point (Mitchell's best-candidate sampling)."""
SUBJECT_TRIES = 16
"""Draws of a subject near its belief point before taking the gentlest clear one."""
GENTLE_FRACTION = 0.8
SLOPE_PROBE_RADIUS_M = 1.5
CLEARANCE_PAD_M = 0.05
"""Extra distance from the starts while drawing, so that rounding to 0.01 m keeps a point clear."""
EDGE_INSET_M = 0.5
"""A subject keeps this far inside the map."""
REGION_GRID = 200
"""Points per axis of the grid the clear region is found on (bounded work on any map)."""
CONFIDENCE_M = (1.0, 3.0)
"""The paper's confidence radii (BeliefConfig's default range)."""
WIND_RADIUS_M = (2.0, 3.5)
"""Wind zone radii (`windy`'s is 2.5 m)."""
WIND_OFFSET_FRACTION = 0.5
"""A covered subject lies within this fraction of its zone's radius from the centre."""
DECIMALS = 2

_angles = np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False)
_PROBES = np.concatenate([np.zeros((1, 2)),
                          0.5 * np.column_stack([np.cos(_angles), np.sin(_angles)]),
                          np.column_stack([np.cos(_angles), np.sin(_angles)])])


class NoRoom(Exception):
    """No point inside the margins is far enough from every start."""


class StartKeepOut:
    """The part of the margins at least `d_min` (+ pad) from every start, found on a grid."""

    def __init__(self, size_m: tuple[float, float], starts: FloatArray, d_min: float) -> None:
        size = np.asarray(size_m, dtype=float)
        self.lo = BELIEF_MARGIN_FRACTION * size
        self.hi = size - self.lo
        self.starts = starts
        self.d_min = d_min + CLEARANCE_PAD_M
        xs = np.linspace(self.lo[0], self.hi[0], REGION_GRID)
        ys = np.linspace(self.lo[1], self.hi[1], REGION_GRID)
        grid = np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1).reshape(-1, 2)
        self.cells = grid[self.clear(grid)]
        self.half_cell = (self.hi - self.lo) / (2 * (REGION_GRID - 1))
        if not len(self.cells):
            raise NoRoom

    def clear(self, points: FloatArray) -> NDArray[np.bool_]:
        d = np.linalg.norm(points[:, None, :] - self.starts[None, :, :], axis=2)
        clear: NDArray[np.bool_] = np.min(d, axis=1) >= self.d_min
        return clear

    def draw(self, rng: np.random.Generator, k: int) -> FloatArray:
        """k points near random clear grid points (jittered within a cell), kept clear."""
        picked = self.cells[rng.integers(0, len(self.cells), size=k)]
        jittered = np.clip(picked + rng.uniform(-1.0, 1.0, (k, 2)) * self.half_cell,
                           self.lo, self.hi)
        ok = self.clear(jittered)
        out: FloatArray = np.where(ok[:, None], jittered, picked)
        return out


class TrueSlope:
    """The true terrain's steepest |slope| near points, from the features near each point only.

    A map of 1000 hills costs 1000 exponentials per probe; a hill or ridge further than
    `REACH_WIDTHS` of its widths from every probe adds less than 1e-6 to the slope there
    (|h| d / w^2 exp(-d^2 / 2 w^2) at d = 6 w, |h| <= 2 m, w >= 0.8 m), so each point is
    probed on a terrain of its neighbourhood's features (the same tilt)."""

    REACH_WIDTHS = 6.0

    def __init__(self, truth: ProceduralTerrain) -> None:
        self.truth = truth
        self.hills = truth.hills
        self.ridges = truth.ridges
        self._hill_c = np.array([h.center_m for h in self.hills], dtype=float).reshape(-1, 2)
        self._hill_reach = self.REACH_WIDTHS * np.array([h.width_m for h in self.hills])
        self._ridge_a = np.array([r.start_m for r in self.ridges], dtype=float).reshape(-1, 2)
        self._ridge_b = np.array([r.end_m for r in self.ridges], dtype=float).reshape(-1, 2)
        self._ridge_reach = self.REACH_WIDTHS * np.array([r.width_m for r in self.ridges])

    def _local(self, p: FloatArray) -> ProceduralTerrain:
        reach = SLOPE_PROBE_RADIUS_M
        near_h = np.linalg.norm(self._hill_c - p, axis=1) <= self._hill_reach + reach
        ab = self._ridge_b - self._ridge_a
        len2 = np.maximum(np.sum(ab**2, axis=1), 1e-12)
        t = np.clip(np.sum((p - self._ridge_a) * ab, axis=1) / len2, 0.0, 1.0)
        d = np.linalg.norm(p - (self._ridge_a + t[:, None] * ab), axis=1)
        near_r = d <= self._ridge_reach + reach
        cfg = self.truth.config
        local = replace(cfg, hills=tuple(self.hills[i] for i in np.flatnonzero(near_h)),
                        ridges=tuple(self.ridges[i] for i in np.flatnonzero(near_r)),
                        n_random_hills=0, n_random_ridges=0)
        return ProceduralTerrain(local, self.truth.map)

    def steepest_at(self, p: FloatArray) -> float:
        """The largest |gradient| within SLOPE_PROBE_RADIUS_M of the point p (2,)."""
        grad = self._local(p).gradient(p + SLOPE_PROBE_RADIUS_M * _PROBES)
        return float(np.max(np.linalg.norm(grad, axis=-1)))

    def first_gentle(self, points: FloatArray, limit: float) -> FloatArray:
        """The first of `points` (k, 2) whose steepest slope is at most `limit`, else the
        gentlest of them (each point is probed only until one passes)."""
        slopes = []
        for i in range(len(points)):
            slopes.append(self.steepest_at(points[i]))
            if slopes[-1] <= limit:
                break
        else:
            i = int(np.argmin(slopes))
        found: FloatArray = points[i]
        return found


def _rounded(p: FloatArray) -> tuple[float, float]:
    return (round(float(p[0]), DECIMALS) + 0.0, round(float(p[1]), DECIMALS) + 0.0)


@dataclass(frozen=True)
class BeliefLayout:
    points: tuple[BeliefPointConfig, ...]
    subject_xy: tuple[tuple[float, float], ...]
    near_belief: tuple[int, ...]
    """The belief point each subject was drawn near (in subject order)."""


def place_belief(n_subjects: int, keep_out: StartKeepOut, terrain: TrueSlope,
                 belief: BeliefConfig, environment: EnvironmentConfig,
                 rng: np.random.Generator) -> BeliefLayout:
    """Belief points spread over the clear region, a subject near a random half of them."""
    gentle = GENTLE_FRACTION * environment.slope_limit
    chosen: list[FloatArray] = []
    for _ in range(BELIEF_POINTS_PER_SUBJECT * n_subjects):
        draws = keep_out.draw(rng, BEST_OF)
        if chosen:  # the farthest from the earlier points first
            spread = np.min(np.linalg.norm(draws[:, None, :] - np.array(chosen)[None], axis=2),
                            axis=1)
            draws = draws[np.argsort(-spread, kind="stable")]
        chosen.append(terrain.first_gentle(draws, gentle))
    conf = rng.uniform(*CONFIDENCE_M, len(chosen))
    points = tuple(BeliefPointConfig(position_m=_rounded(p), confidence_m=round(float(c), 1))
                   for p, c in zip(chosen, conf, strict=True))
    near = tuple(int(i) for i in rng.permutation(len(points))[:n_subjects])
    subjects = tuple(_subject_near(np.asarray(points[i].position_m), keep_out, terrain,
                                   belief.subject_draw_std_m, gentle, rng) for i in near)
    return BeliefLayout(points=points, subject_xy=subjects, near_belief=near)


def _subject_near(mean: FloatArray, keep_out: StartKeepOut, terrain: TrueSlope,
                  std: float, gentle: float, rng: np.random.Generator) -> tuple[float, float]:
    """A subject drawn as the loader draws one near its belief point, kept clear and gentle."""
    size = keep_out.hi + keep_out.lo
    draws = np.clip(mean + std * rng.standard_normal((SUBJECT_TRIES, 2)), EDGE_INSET_M,
                    size - EDGE_INSET_M)
    draws = np.vstack([draws[keep_out.clear(draws)], mean[None, :]])  # the point itself is clear
    return _rounded(terrain.first_gentle(draws, gentle))


def place_wind(subject_xy: Sequence[tuple[float, float]], windy: Sequence[bool],
               size_m: tuple[float, float], rng: np.random.Generator
               ) -> tuple[tuple[WindZoneConfig, ...], tuple[int, ...]]:
    """Zones over a random half (at least one) of the subjects marked `windy`; the zones and
    the indices of the subjects they were placed over."""
    candidates = [i for i, flag in enumerate(windy) if flag]
    if not candidates:
        return (), ()
    n = max(1, math.ceil(len(candidates) / 2))
    covered = sorted(int(i) for i in rng.choice(candidates, size=n, replace=False))
    zones = []
    for i in covered:
        radius = round(float(rng.uniform(*WIND_RADIUS_M)), 1)
        r = WIND_OFFSET_FRACTION * radius * math.sqrt(float(rng.uniform()))
        phi = float(rng.uniform(0.0, 2.0 * math.pi))
        centre = np.clip(np.asarray(subject_xy[i]) + r * np.array([math.cos(phi), math.sin(phi)]),
                         0.0, np.asarray(size_m))
        # clipping into the map moves the centre towards the subject (inside the map): still
        # within half the radius
        zones.append(WindZoneConfig(center_m=_rounded(centre), radius_m=radius))
    return tuple(zones), tuple(covered)
