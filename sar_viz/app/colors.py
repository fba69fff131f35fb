"""Colour maps and palettes for the scene (no matplotlib: the tick must stay cheap to import)."""

from __future__ import annotations

import numpy as np

# Viridis sampled at 9 points; linear interpolation between them is visually indistinguishable
# from the full table at the resolution of a terrain mesh.
_VIRIDIS = np.array(
    [
        [68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
        [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37],
    ],
    dtype=np.float64,
)
# Magma-like ramp for the belief heatmap (dark = no belief, bright = likely subject).
_HEAT = np.array(
    [[20, 12, 60], [110, 30, 130], [210, 60, 90], [250, 150, 60], [252, 240, 170]],
    dtype=np.float64,
)

STATUS_RGB: dict[str, tuple[int, int, int]] = {
    "unknown": (150, 150, 150),
    "found": (250, 200, 30),
    "carried": (240, 120, 20),
    "rescued": (40, 200, 80),
    "unsatisfiable": (200, 30, 30),
}
"""Subject colour by `SubjectState.status`."""

ROBOT_PALETTE: tuple[tuple[int, int, int], ...] = (
    (235, 140, 40), (200, 70, 160), (40, 120, 230), (20, 170, 170),
    (150, 90, 40), (110, 110, 230), (230, 80, 80), (90, 160, 60),
)


def _ramp(values: np.ndarray, table: np.ndarray, lo: float | None, hi: float | None) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    if lo is None:
        lo = float(v[finite].min()) if finite.any() else 0.0
    if hi is None:
        hi = float(v[finite].max()) if finite.any() else 1.0
    span = hi - lo if hi - lo > 1e-12 else 1.0
    t = np.clip(np.where(finite, (v - lo) / span, 0.0), 0.0, 1.0)
    pos = t * (len(table) - 1)
    i0 = np.minimum(pos.astype(np.int64), len(table) - 2)
    frac = (pos - i0)[..., None]
    rgb = table[i0] * (1.0 - frac) + table[i0 + 1] * frac
    return rgb.astype(np.uint8)


def viridis(values: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """uint8 RGB, shape values.shape + (3,); NaN maps to the low end."""
    return _ramp(values, _VIRIDIS, lo, hi)


def heat(values: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """uint8 RGB heat ramp, shape values.shape + (3,)."""
    return _ramp(values, _HEAT, lo, hi)


def robot_rgb(index: int) -> tuple[int, int, int]:
    return ROBOT_PALETTE[index % len(ROBOT_PALETTE)]
