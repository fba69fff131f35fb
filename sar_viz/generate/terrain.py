"""The ground truth of a generated scenario: large_area's recipe for any area, times roughness.

At roughness 0.5 (scale s = 2 x roughness = 1) the terrain has paper_default's features at
paper_default's density, as large_area scaled them: one random hill per 400/9 ~ 44 m^2 (its 4
explicit + 5 random hills on 400 m^2) with large_area's height and width ranges, the same
length of ridge per m^2 (paper_default's one 11.3 m ridge on 400 m^2), one explicit ridge across
the line from the start corner to R (the bipeds must cross it, as in paper_default and
large_area), and a tilt whose rise over the map grows with the square root of its side (0.6 m
over paper_default's 20 m, ~1.3 m over large_area's 100 m). Roughness scales the counts, the
heights and the tilt by s: 0 is a flat plane, 1 twice the hills, twice as tall. Widths stay the
paper's (features of the same physical size: the GP lengthscale is 1.75 m).

Random hills and ridges are the loader's own (`terrain.seed`, `n_random_*`, the ranges), so
the file stays short; the same seed at a higher roughness keeps the lower one's hills (taller)
and adds more, because a random hill's height is its uniform draw scaled into the range.
"""

from __future__ import annotations

import math

import numpy as np

from sar_viz.config import MAX_HILLS, MAX_RIDGES, MAX_SEED, RidgeConfig, TerrainConfig
from sar_viz.simulator.world import RIDGE_LENGTH_FRACTION

__all__ = ["REFERENCE_AREA_M2", "roughness_scale", "terrain_config"]

REFERENCE_AREA_M2 = 400.0
"""paper_default's 20 x 20 m, the area every density below is given for."""
HILLS_PER_REFERENCE = 9
"""paper_default's hills (4 explicit + 5 random) on 400 m^2."""
RIDGE_M_PER_REFERENCE = 11.3
"""paper_default's ridge length on 400 m^2 [m]."""
HILL_HEIGHT_M = (-0.6, 1.0)
HILL_WIDTH_M = (1.5, 3.0)
RIDGE_HEIGHT_M = (0.4, 0.8)
RIDGE_WIDTH_M = (0.8, 1.5)
"""Ranges of the random features at s = 1 (large_area's, the loader's ridge defaults)."""
CROSSING_RIDGE = (0.3, 0.7, 1.2)
"""The explicit ridge across the start-to-R line: its length as a fraction of that line, its
height at s = 1 and its width [m] (large_area's: 42 m across its 134 m line, 0.7 m, 1.2 m)."""
TILT = (0.02, 0.01)
"""paper_default's tilt [m/m] on its 20 m side; on a side L it is TILT x sqrt(20 / L)."""
REFERENCE_SIDE_M = 20.0


def roughness_scale(roughness: float) -> float:
    """s: the factor on counts, heights and tilt (1 at the bundled scenarios' 0.5)."""
    return 2.0 * roughness


def _span(low_high: tuple[float, float], s: float) -> tuple[float, float]:
    return (round(low_high[0] * s, 3) + 0.0, round(low_high[1] * s, 3) + 0.0)  # never -0.0


def _crossing_ridge(start: tuple[float, float], rescue: tuple[float, float],
                    size_m: tuple[float, float], s: float) -> RidgeConfig:
    """Centred on the start-to-R line, perpendicular to it; ends clipped into the map."""
    a, b = np.asarray(start), np.asarray(rescue)
    along = b - a
    length = float(np.hypot(*along))
    mid = (a + b) / 2.0
    normal = np.array([-along[1], along[0]]) / max(length, 1e-9)
    half = CROSSING_RIDGE[0] * length / 2.0
    lo, hi = np.zeros(2), np.asarray(size_m)
    p = np.clip(mid - half * normal, lo, hi)
    q = np.clip(mid + half * normal, lo, hi)
    return RidgeConfig(start_m=(round(float(p[0]), 2), round(float(p[1]), 2)),
                       end_m=(round(float(q[0]), 2), round(float(q[1]), 2)),
                       height_m=round(CROSSING_RIDGE[1] * s, 3), width_m=CROSSING_RIDGE[2])


def terrain_config(size_m: tuple[float, float], roughness: float,
                   start: tuple[float, float], rescue: tuple[float, float],
                   rng: np.random.Generator) -> TerrainConfig:
    """The `[terrain]` of a map: the recipe above; its seed and tilt signs drawn from `rng`."""
    w, h = size_m
    s = roughness_scale(roughness)
    area_ratio = w * h / REFERENCE_AREA_M2
    seed = int(rng.integers(0, MAX_SEED + 1))
    signs = rng.choice([-1.0, 1.0], size=2)
    tilt_scale = s * math.sqrt(REFERENCE_SIDE_M / max(w, h))
    tilt = (round(float(signs[0]) * TILT[0] * tilt_scale, 4),
            round(float(signs[1]) * TILT[1] * tilt_scale, 4))
    ridges: tuple[RidgeConfig, ...] = ()
    explicit_ridge_m = 0.0
    if s > 0:
        ridge = _crossing_ridge(start, rescue, size_m, s)
        ridges = (ridge,)
        explicit_ridge_m = math.dist(ridge.start_m, ridge.end_m)
    mean_random_ridge_m = float(np.mean(RIDGE_LENGTH_FRACTION)) * min(w, h)
    ridge_m = s * RIDGE_M_PER_REFERENCE * area_ratio - explicit_ridge_m
    return TerrainConfig(
        seed=seed,
        tilt=(tilt[0] + 0.0, tilt[1] + 0.0),  # never -0.0
        ridges=ridges,
        n_random_hills=min(MAX_HILLS, round(s * HILLS_PER_REFERENCE * area_ratio)),
        hill_height_m=_span(HILL_HEIGHT_M, s),
        hill_width_m=HILL_WIDTH_M,
        n_random_ridges=min(MAX_RIDGES, max(0, round(ridge_m / mean_random_ridge_m))),
        ridge_height_m=_span(RIDGE_HEIGHT_M, s),
        ridge_width_m=RIDGE_WIDTH_M,
    )
