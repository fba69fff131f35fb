"""The sampling ellipses of the traversability score (paper Fig. 3b, Eq. 13): M unit-disk
samples drawn once per `assign` call and mapped affinely into every (robot, candidate) ellipse."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from sar_viz.planner.auction.aliases import FloatArray

ELLIPSE_MIN_SEMI_MAJOR_M = 0.25
"""Smallest semi-major axis of a sampling ellipse [m]; a robot standing on the candidate gets a
disk of this radius instead of a degenerate point (see `ellipse_axes`)."""


def unit_disk_samples(rng: np.random.Generator, m: int) -> FloatArray:
    """M points uniform in the unit disk -> (M, 2); drawn once and mapped onto every ellipse."""
    if m < 1:
        raise ValueError(f"unit_disk_samples: m must be >= 1, got {m}")
    u = rng.random((m, 2))
    # sqrt of the radius draw makes the density uniform in area, not in radius.
    radius = np.sqrt(u[:, 0])
    angle = 2.0 * math.pi * u[:, 1]
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])


def axes_between(
    p: FloatArray, t: FloatArray, width_ratio: float, min_semi_major_m: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """`ellipse_axes` on foci arrays p, t that broadcast against each other, (..., 2)."""
    if not 0.0 < width_ratio < 1.0:
        raise ValueError(f"ellipse_width_ratio must be in (0, 1), got {width_ratio}")
    if min_semi_major_m <= 0.0:
        raise ValueError(f"min_semi_major_m must be > 0, got {min_semi_major_m}")
    d = t - p
    dist = np.hypot(d[..., 0], d[..., 1])
    c = 0.5 * dist
    a = np.maximum(c / math.sqrt(1.0 - width_ratio**2), min_semi_major_m)
    b = np.sqrt(np.maximum(a * a - c * c, 0.0))
    safe = np.where(dist > 0.0, dist, 1.0)
    major = np.where((dist > 0.0)[..., None], d / safe[..., None], np.array([1.0, 0.0]))
    centre = 0.5 * (p + t)
    return np.broadcast_to(centre, d.shape), major, a, b


def ellipse_axes(
    robot_xy: ArrayLike,
    candidates: ArrayLike,
    width_ratio: float,
    min_semi_major_m: float = ELLIPSE_MIN_SEMI_MAJOR_M,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Geometry of the ellipses with foci p (robot) and t (candidate), broadcast over (R, T).

    With focal half-distance c = |t - p| / 2 and the configured ratio rho = b / a (paper Fig. 3b):
    a = c / sqrt(1 - rho^2), so that a^2 - b^2 = c^2 and the foci are exactly p and t.
    Short segments are floored: a = max(a, min_semi_major_m) and then b = sqrt(a^2 - c^2), which
    keeps the foci exact and turns smoothly into a disk of radius `min_semi_major_m` when p == t
    (the ratio is then wider than rho; it equals rho whenever c >= min_semi_major_m
    sqrt(1 - rho^2)). The major axis points from p to t (along +x when p == t).

    Returns centre (R, T, 2), major unit vector (R, T, 2), a (R, T), b (R, T).
    """
    p = np.asarray(robot_xy, dtype=float)[:, None, :]
    t = np.asarray(candidates, dtype=float)[None, :, :]
    return axes_between(p, t, width_ratio, min_semi_major_m)


def map_unit_disk(
    axes: tuple[FloatArray, FloatArray, FloatArray, FloatArray], unit_disk: ArrayLike
) -> FloatArray:
    """x = centre + a u_1 e_major + b u_2 e_minor for every ellipse (...) -> (..., M, 2)."""
    centre, major, a, b = axes
    minor = np.stack([-major[..., 1], major[..., 0]], axis=-1)
    ud = np.asarray(unit_disk, dtype=float)
    along = a[..., None] * ud[:, 0]  # (..., M)
    across = b[..., None] * ud[:, 1]
    out: FloatArray = (
        centre[..., None, :]
        + along[..., None] * major[..., None, :]
        + across[..., None] * minor[..., None, :]
    )
    return out


def ellipse_samples(
    robot_xy: ArrayLike,
    candidates: ArrayLike,
    unit_disk: ArrayLike,
    width_ratio: float,
    min_semi_major_m: float = ELLIPSE_MIN_SEMI_MAJOR_M,
) -> FloatArray:
    """The M unit-disk samples mapped affinely into each (robot, candidate) ellipse -> (R, T, M, 2).

    x = centre + a u_1 e_major + b u_2 e_minor: an affine image of a uniform disk sample is
    uniform in the ellipse, and |u| <= 1 puts it inside (sum of focal distances <= 2a).
    """
    return map_unit_disk(
        ellipse_axes(robot_xy, candidates, width_ratio, min_semi_major_m), unit_disk
    )
