"""Colour maps and palettes for the scene and its legend (no matplotlib: cheap to import).

Each ramp is a small table of RGB stops; `ramp` interpolates it linearly, `css_gradient` writes
the same stops as a CSS `linear-gradient`, so the legend's colour bar is exactly the scene's map.
"""

from __future__ import annotations

import numpy as np

RGB = tuple[int, int, int]

# Viridis sampled at 9 points; linear interpolation between them is visually indistinguishable
# from the full table at the resolution of a terrain mesh.
VIRIDIS: tuple[RGB, ...] = (
    (68, 1, 84), (71, 44, 122), (59, 81, 139), (44, 113, 142), (33, 144, 141),
    (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37),
)
"""Terrain std / slope: perceptually uniform, readable in grey."""
HEAT: tuple[RGB, ...] = (
    (20, 12, 60), (110, 30, 130), (210, 60, 90), (250, 150, 60), (252, 240, 170),
)
"""Belief (magma-like): dark = no belief, bright = a subject is likely here."""
ICE: tuple[RGB, ...] = (
    (25, 45, 85), (30, 110, 170), (60, 190, 230), (205, 248, 255),
)
"""Candidate scores: a cyan ramp, unlike both terrain ramps, so markers stay distinct."""

STATUS_RGB: dict[str, RGB] = {
    "unknown": (150, 150, 150),
    "found": (250, 200, 30),
    "carried": (240, 120, 20),
    "rescued": (40, 200, 80),
    "unsatisfiable": (200, 30, 30),
}
"""Subject colour by `SubjectState.status`."""

ROBOT_PALETTE: tuple[RGB, ...] = (
    (235, 140, 40), (200, 70, 160), (40, 120, 230), (20, 170, 170),
    (150, 90, 40), (110, 110, 230), (230, 80, 80), (90, 160, 60),
)


def ramp(values: np.ndarray, table: tuple[RGB, ...], lo: float | None = None,
         hi: float | None = None) -> np.ndarray:
    """uint8 RGB of `values` on `table` over [lo, hi] (None: the finite data's min / max),
    shape values.shape + (3,); NaN maps to the low end, values outside [lo, hi] saturate."""
    v = np.asarray(values, dtype=np.float64)
    stops = np.asarray(table, dtype=np.float64)
    lo, hi = data_range(v, lo, hi)
    span = hi - lo if hi - lo > 1e-12 else 1.0
    t = np.clip(np.where(np.isfinite(v), (v - lo) / span, 0.0), 0.0, 1.0)
    pos = t * (len(stops) - 1)
    i0 = np.minimum(pos.astype(np.int64), len(stops) - 2)
    frac = (pos - i0)[..., None]
    rgb: np.ndarray = (stops[i0] * (1.0 - frac) + stops[i0 + 1] * frac).astype(np.uint8)
    return rgb


def data_range(values: np.ndarray, lo: float | None = None,
               hi: float | None = None) -> tuple[float, float]:
    """(lo, hi) with None filled from the finite values ((0, 1) when there are none)."""
    v = np.asarray(values, dtype=np.float64)
    finite = v[np.isfinite(v)]
    if lo is None:
        lo = float(finite.min()) if finite.size else 0.0
    if hi is None:
        hi = float(finite.max()) if finite.size else 1.0
    return float(lo), float(hi)


def viridis(values: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """uint8 RGB, shape values.shape + (3,); NaN maps to the low end."""
    return ramp(values, VIRIDIS, lo, hi)


def heat(values: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """uint8 RGB heat ramp, shape values.shape + (3,)."""
    return ramp(values, HEAT, lo, hi)


def css_rgb(rgb: RGB | tuple[float, ...]) -> str:
    return "rgb({},{},{})".format(*(int(c) for c in rgb[:3]))


def css_gradient(table: tuple[RGB, ...], direction: str = "to right") -> str:
    """The ramp as a CSS `linear-gradient` (evenly spaced stops, as `ramp` spaces them)."""
    n = len(table) - 1
    stops = ", ".join(f"{css_rgb(c)} {100.0 * i / n:.1f}%" for i, c in enumerate(table))
    return f"linear-gradient({direction}, {stops})"


def robot_rgb(index: int) -> RGB:
    return ROBOT_PALETTE[index % len(ROBOT_PALETTE)]
