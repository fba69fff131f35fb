"""Search-target assignment: auction scores + consensus conflict resolution (paper Sec. V-A).

Auction phase: every searching robot scores candidate targets t (paper Eq. 12-15, SPEC
section 5) and bids on its best one:

    S_b(t) = mu_b(t) + alpha_b sigma_b(t)                   belief UCB (caller supplies it)
    S_t(t) = -mean_M |grad mu_e| - alpha_t std_M |grad mu_e|  over M ellipse samples
    S_d(t) = -|t - p0| / v_max
    S(t)   = w_b S_b + w_t S_t + w_d S_d                    weights per robot kind

Consensus phase: two robots conflict when their robot-to-target segments intersect (closed
segments: touching, shared endpoints -- hence also the same target -- and collinear overlaps all
count). A conflicting pair is given the pair of targets with the highest summed score among the
conflict-free pairs; this repeats until no conflict is left or `max_rounds` is hit.

Work per robot is bounded, so large teams on large maps stay real time (`AssignmentBudget`):
- Scoring. With T <= `full_below` every robot scores every candidate (the paper's algorithm).
  Above it a robot scores exactly the candidates within the distance it covers in a few
  re-targeting periods, found by index arithmetic on the candidate grid, plus the `n_far` best
  far ones by a cheap upper bound (w_b S_b + w_d S_d: S_t <= 0, so leaving it out can only
  overrate a candidate). Only those get the M ellipse slope look-ups.
- Consensus. The pair search walks each robot's candidates best first and stops at the first K
  (doubling from `pair_k`) for which a bound proves that no pair outside the top K can beat the
  best conflict-free pair inside it; the answer is then exactly that of the T x T search. In the
  bounded mode K stops at `pair_k_max`. Conflicts are detected only among robots whose segments'
  bounding boxes overlap (a sweep along x).

Everything here is a pure function of its arguments; the only randomness is one draw of
unit-disk samples from the caller's `numpy.random.Generator` per `assign` call.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sar_viz.config import AssignmentConfig, KindWeights, MapConfig, MPCConfig

FloatArray: TypeAlias = NDArray[np.float64]
IntArray: TypeAlias = NDArray[np.intp]
BoolArray: TypeAlias = NDArray[np.bool_]

SlopeFn = Callable[[FloatArray], ArrayLike]
"""`slope_magnitude(points (k, 2)) -> (k,)`: |grad mu_e| of the terrain map (paper Eq. 9-11)."""

UcbFn = Callable[[IntArray], ArrayLike]
"""`belief_ucb(candidate indices (k,)) -> (k,)`: mu_b + alpha_b sigma_b at those candidates."""

UcbSource: TypeAlias = "ArrayLike | UcbFn"
"""The belief UCB at the candidates: an array (T,) or a function of candidate indices."""

ELLIPSE_MIN_SEMI_MAJOR_M = 0.25
"""Smallest semi-major axis of a sampling ellipse [m]; a robot standing on the candidate gets a
disk of this radius instead of a degenerate point (see `ellipse_axes`)."""

_CONFLICT_SAME_TARGET = "same_target"
_CONFLICT_CROSSING = "crossing"


# --------------------------------------------------------------------------- budget


@dataclass(frozen=True)
class AssignmentBudget:
    """Bounds on the work per robot of `assign`, so a tick stays bounded on large maps. The
    defaults leave T <= 400 (every bundled 20-40 m scenario) exactly as the paper's algorithm,
    bit for bit."""

    full_below: int = 400
    """T <= this: every robot scores every candidate and the pair search is exact (uncapped).
    Above it the bounded mode runs. 400 keeps the paper's T = 100 and the 40 m maps' T <= 400
    exact while their full cost is still small (6 bipeds x 400 x 15 look-ups ~ 2 ms)."""
    reach_periods: float = 3.0
    """Local reach = reach_periods x v_max x retarget_every_steps x step_s [m] (at least two
    candidate spacings, so the ring around the robot is always scored). A robot re-decides every
    period, so a target beyond a few periods' travel is re-evaluated long before it is reached;
    its fine traversability differences matter less than belief and time, which the cheap bound
    ranks exactly. Three periods: 4.8 m for a 0.4 m/s biped (about 18 candidates on a 2 m grid),
    18 m for a 1.5 m/s quadrotor, on a 4 s period (10 steps of 0.4 s)."""
    n_far: int = 32
    """Candidates beyond the local reach that a robot with w_t > 0 scores exactly: the best by
    the cheap bound w_b S_b + w_d S_d. Robots with w_t = 0 (or traversability off) score every
    candidate of the far pool: their exact score IS the cheap bound."""
    far_pool: int | None = 400
    """Far candidates come from a coarse sub-grid of the candidates with at most this many
    points (every s-th column and row), so a callable `belief_ucb` is evaluated only at the local
    reaches and this pool; None: every candidate (needs the UCB at all T)."""
    pair_k: int = 16
    """First K of the consensus pair search (each robot's K best candidates); doubled until the
    bound certifies the answer."""
    pair_k_max: int = 64
    """Largest K in the bounded mode, once a conflict-free pair is found (until then K keeps
    doubling, so a feasible pair is never missed); the answer of a search stopped here without
    a certificate is the best pair within the top K (counted in `AssignmentWork.pair_capped`).
    Full mode: no cap, so the pair search always equals the T x T one."""

    def __post_init__(self) -> None:
        for name, least in (("full_below", 0), ("n_far", 0), ("pair_k", 1), ("pair_k_max", 1)):
            value = getattr(self, name)
            if value < least:
                raise ValueError(f"AssignmentBudget.{name}: must be >= {least}, got {value}")
        if not self.reach_periods > 0.0:
            raise ValueError(f"AssignmentBudget.reach_periods: must be > 0, got "
                             f"{self.reach_periods}")
        if self.far_pool is not None and self.far_pool < 1:
            raise ValueError(f"AssignmentBudget.far_pool: must be >= 1 or None, got "
                             f"{self.far_pool}")


@dataclass(frozen=True)
class AssignmentWork:
    """What one `assign` call did: the counts that must stay flat as the map grows."""

    mode: str
    """`full` (every robot scores every candidate) or `bounded`."""
    scored_per_robot: tuple[int, ...]
    """Candidates with an exact S_total per robot."""
    slope_points: int
    """Points passed to `slope_magnitude` (M per traversability-scored candidate)."""
    ucb_points: int
    """Candidates at which the belief UCB was read (or evaluated, for a callable)."""
    pair_searches: int
    """Consensus pair searches (one per resolution attempt, two when relaxed)."""
    pair_tests: int
    """Segment-pair tests inside them (K_i x K_j, plus each top-K segment against the others)."""
    pair_k_largest: int
    """Largest K a pair search needed."""
    pair_capped: int
    """Searches that stopped at `pair_k_max` without a certificate of optimality."""
    conflict_tests: int
    """Exact segment tests in conflict detection (the pairs whose bounding boxes overlap)."""
    scoring_s: float
    """Wall time of the auction phase [s]."""
    consensus_s: float
    """Wall time of the consensus phase [s]."""


# --------------------------------------------------------------------------- candidates


def candidate_grid(size_m: tuple[float, float], n: int) -> FloatArray:
    """Candidate targets t_i: cell centres of a uniform grid over [0, sx] x [0, sy] -> (T, 2).

    The grid has `nx = ceil(sqrt(n))` columns (along x) and `ny = ceil(n / nx)` rows (along y),
    so T = nx * ny: exactly n when the grid is full (n=100 -> 10 x 10 at 1, 3, ..., 19 on a
    20 m map; n=90 -> 10 x 9), and otherwise slightly MORE than n (n=50 -> 8 x 7 = 56): the grid
    is kept complete rather than dropping cells, which would leave one side of the map with fewer
    candidates. Callers use len(result). The cell count is the same along x for any map aspect.
    Points are ordered row by row (x fastest).
    """
    if n < 1:
        raise ValueError(f"candidate_grid: n must be >= 1, got {n}")
    sx, sy = float(size_m[0]), float(size_m[1])
    if not (sx > 0 and sy > 0):
        raise ValueError(f"candidate_grid: size_m must be positive, got {size_m}")
    nx = math.ceil(math.sqrt(n))
    ny = math.ceil(n / nx)
    xs = (np.arange(nx) + 0.5) * (sx / nx)
    ys = (np.arange(ny) + 0.5) * (sy / ny)
    gx, gy = np.meshgrid(xs, ys, indexing="xy")
    return np.column_stack([gx.ravel(), gy.ravel()])


@dataclass(frozen=True)
class _GridIndex:
    """Index arithmetic on candidates that form a regular grid, row by row (x fastest) -- the
    layout of `candidate_grid`; other candidate sets fall back to a distance scan."""

    candidates: FloatArray
    x0: float
    y0: float
    dx: float
    dy: float
    nx: int
    ny: int

    @staticmethod
    def of(candidates: FloatArray) -> _GridIndex | None:
        n_t = len(candidates)
        row_change = np.flatnonzero(candidates[:, 1] != candidates[0, 1])
        nx = int(row_change[0]) if row_change.size else n_t
        if n_t % nx:
            return None
        ny = n_t // nx
        xs, ys = candidates[:nx, 0], candidates[::nx, 1]
        if not (
            np.array_equal(candidates[:, 0], np.tile(xs, ny))
            and np.array_equal(candidates[:, 1], np.repeat(ys, nx))
        ):
            return None
        dx = float(xs[1] - xs[0]) if nx > 1 else math.inf
        dy = float(ys[1] - ys[0]) if ny > 1 else math.inf
        if not (dx > 0 and dy > 0):
            return None
        if (nx > 2 and not np.allclose(np.diff(xs), dx)) or (
            ny > 2 and not np.allclose(np.diff(ys), dy)
        ):
            return None
        return _GridIndex(candidates, float(xs[0]), float(ys[0]), dx, dy, nx, ny)

    @property
    def spacing_m(self) -> float:
        finite = [s for s in (self.dx, self.dy) if math.isfinite(s)]
        return max(finite) if finite else 0.0

    def _span(self, lo: float, hi: float, origin: float, step: float, n: int) -> range:
        if not math.isfinite(step):
            return range(0, n)
        # One cell of slack either side; the exact distance test below decides.
        first = max(0, math.floor((lo - origin) / step) - 1)
        last = min(n - 1, math.ceil((hi - origin) / step) + 1)
        return range(first, last + 1)

    def within(self, xy: FloatArray, radius_m: float) -> IntArray:
        """Sorted indices of the candidates with |t - xy| <= radius_m; work ~ radius^2, not T."""
        ix = self._span(xy[0] - radius_m, xy[0] + radius_m, self.x0, self.dx, self.nx)
        iy = self._span(xy[1] - radius_m, xy[1] + radius_m, self.y0, self.dy, self.ny)
        if len(ix) == 0 or len(iy) == 0:
            return np.zeros(0, dtype=np.intp)
        block = (np.arange(iy.start, iy.stop)[:, None] * self.nx
                 + np.arange(ix.start, ix.stop)[None, :]).ravel()
        d = self.candidates[block] - xy
        out: IntArray = block[np.hypot(d[:, 0], d[:, 1]) <= radius_m]
        return out

    def pool(self, max_points: int) -> IntArray:
        """Every s-th column and row (s the smallest stride giving <= max_points), centred."""
        s = 1
        while math.ceil(self.nx / s) * math.ceil(self.ny / s) > max_points:
            s += 1
        cols = np.arange((self.nx - 1) % s // 2, self.nx, s)
        rows = np.arange((self.ny - 1) % s // 2, self.ny, s)
        return (rows[:, None] * self.nx + cols[None, :]).ravel()


def _within_scan(candidates: FloatArray, xy: FloatArray, radius_m: float) -> IntArray:
    d = candidates - xy
    return np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) <= radius_m)


# --------------------------------------------------------------------------- ellipse sampling


def unit_disk_samples(rng: np.random.Generator, m: int) -> FloatArray:
    """M points uniform in the unit disk -> (M, 2); drawn once and mapped onto every ellipse."""
    if m < 1:
        raise ValueError(f"unit_disk_samples: m must be >= 1, got {m}")
    u = rng.random((m, 2))
    # sqrt of the radius draw makes the density uniform in area, not in radius.
    radius = np.sqrt(u[:, 0])
    angle = 2.0 * math.pi * u[:, 1]
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])


def _axes(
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
    return _axes(p, t, width_ratio, min_semi_major_m)


def _map_disk(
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
    return _map_disk(
        ellipse_axes(robot_xy, candidates, width_ratio, min_semi_major_m), unit_disk
    )


# --------------------------------------------------------------------------- score terms


def belief_scores(belief_ucb: ArrayLike, n_robots: int) -> FloatArray:
    """S_b (paper Eq. 12): the belief UCB at each candidate, the same for every robot -> (R, T)."""
    ucb = np.asarray(belief_ucb, dtype=float)
    return np.broadcast_to(ucb, (n_robots, ucb.shape[0])).copy()


def _slope_stats(samples: FloatArray, slope_magnitude: SlopeFn, alpha_t: float) -> FloatArray:
    """-mean - alpha_t std of |slope| over the last-but-one axis of samples (..., M, 2)."""
    lead, m = samples.shape[:-2], samples.shape[-2]
    n = int(np.prod(lead, dtype=np.int64)) * m
    slopes = np.asarray(slope_magnitude(samples.reshape(-1, 2)), dtype=float)
    if slopes.shape != (n,):
        raise ValueError(f"slope_magnitude must return shape ({n},), got {slopes.shape}")
    slopes = slopes.reshape(*lead, m)
    out: FloatArray = -slopes.mean(axis=-1) - alpha_t * slopes.std(axis=-1)
    return out


def traversability_scores(
    samples: FloatArray, slope_magnitude: SlopeFn, alpha_t: float
) -> FloatArray:
    """S_t (paper Eq. 13): -mean - alpha_t std of |slope| over the M samples -> (R, T).

    `samples` is (R, T, M, 2); the slope function is called once on all R*T*M points. The std is
    the population std (ddof = 0) of the M values, as the paper's "std of the M slopes".
    """
    r, t = samples.shape[0], samples.shape[1]
    if r == 0:
        return np.zeros((0, t))
    return _slope_stats(samples, slope_magnitude, alpha_t)


def time_scores(robot_xy: ArrayLike, candidates: ArrayLike, v_max_mps: ArrayLike) -> FloatArray:
    """S_d (paper Eq. 14): -|t - p0| / v_max per robot -> (R, T)."""
    d = np.asarray(candidates, dtype=float)[None, :, :] - np.asarray(robot_xy, dtype=float)[:, None]
    out: FloatArray = -np.hypot(d[..., 0], d[..., 1]) / np.asarray(v_max_mps, dtype=float)[:, None]
    return out


def total_scores(
    s_b: FloatArray, s_t: FloatArray, s_d: FloatArray, weights: Sequence[KindWeights]
) -> FloatArray:
    """S_total = w_b S_b + w_t S_t + w_d S_d with each robot's weights (paper Eq. 15) -> (R, T)."""
    w = np.array([[k.w_b, k.w_t, k.w_d] for k in weights], dtype=float).reshape(-1, 3)
    out: FloatArray = w[:, 0:1] * s_b + w[:, 1:2] * s_t + w[:, 2:3] * s_d
    return out


# --------------------------------------------------------------------------- segment geometry


def _cross(o_x: Any, o_y: Any, a_x: Any, a_y: Any, b_x: Any, b_y: Any) -> Any:
    """z of (a - o) x (b - o): > 0 when o -> a -> b turns left, 0 when collinear."""
    return (a_x - o_x) * (b_y - o_y) - (a_y - o_y) * (b_x - o_x)


def _in_box(a_x: Any, a_y: Any, b_x: Any, b_y: Any, x: Any, y: Any) -> Any:
    """x lies in the bounding box of segment a-b (used only once x is known to be collinear)."""
    return (
        (np.minimum(a_x, b_x) <= x)
        & (x <= np.maximum(a_x, b_x))
        & (np.minimum(a_y, b_y) <= y)
        & (y <= np.maximum(a_y, b_y))
    )


def segments_intersect_many(
    p1: ArrayLike, p2: ArrayLike, q1: ArrayLike, q2: ArrayLike
) -> BoolArray:
    """Closed-segment intersection of [p1, p2] and [q1, q2], broadcast over leading axes.

    Orientation test (CLRS 33.1): a proper crossing has q1, q2 strictly on opposite sides of line
    p and p1, p2 strictly on opposite sides of line q; otherwise the segments meet only if an
    endpoint is collinear with the other segment and inside its bounding box. This covers, with
    no special cases, shared endpoints, T-junctions, collinear overlaps (collinear but disjoint
    segments fail the box test), and zero-length segments (a point meets a segment iff it lies on
    it). Touching counts as intersecting. The signs are those of the float cross products; with
    inputs whose products are exact (e.g. small integers, the candidate grid) the test is exact.
    """
    a1, a2, b1, b2 = (np.asarray(v, dtype=float) for v in (p1, p2, q1, q2))
    p1x, p1y, p2x, p2y = a1[..., 0], a1[..., 1], a2[..., 0], a2[..., 1]
    q1x, q1y, q2x, q2y = b1[..., 0], b1[..., 1], b2[..., 0], b2[..., 1]
    d1 = np.sign(_cross(p1x, p1y, p2x, p2y, q1x, q1y))
    d2 = np.sign(_cross(p1x, p1y, p2x, p2y, q2x, q2y))
    d3 = np.sign(_cross(q1x, q1y, q2x, q2y, p1x, p1y))
    d4 = np.sign(_cross(q1x, q1y, q2x, q2y, p2x, p2y))
    out: BoolArray = np.asarray((d1 * d2 < 0) & (d3 * d4 < 0))  # proper crossings
    # Touching needs a zero orientation, which is rare: test the boxes only then (same result).
    for d, a_x, a_y, b_x, b_y, x, y in (
        (d1, p1x, p1y, p2x, p2y, q1x, q1y),
        (d2, p1x, p1y, p2x, p2y, q2x, q2y),
        (d3, q1x, q1y, q2x, q2y, p1x, p1y),
        (d4, q1x, q1y, q2x, q2y, p2x, p2y),
    ):
        zero = d == 0
        if zero.any():
            out = out | (zero & _in_box(a_x, a_y, b_x, b_y, x, y))
    return out


def segments_intersect(p1: ArrayLike, p2: ArrayLike, q1: ArrayLike, q2: ArrayLike) -> bool:
    """Scalar form of `segments_intersect_many` for two segments given as (x, y) pairs."""
    return bool(segments_intersect_many(p1, p2, q1, q2))


def conflict_matrix(robot_xy: ArrayLike, target_xy: ArrayLike) -> BoolArray:
    """(R, R) bool: robots i != j whose segments p_i -> t_i and p_j -> t_j intersect."""
    p = np.asarray(robot_xy, dtype=float)
    t = np.asarray(target_xy, dtype=float)
    hit = segments_intersect_many(p[:, None], t[:, None], p[None, :], t[None, :])
    np.fill_diagonal(hit, False)
    return hit


def conflicting_pairs(
    robot_xy: ArrayLike, target_xy: ArrayLike, counter: list[int] | None = None
) -> list[tuple[int, int]]:
    """Pairs i < j whose segments p_i -> t_i and p_j -> t_j intersect, lexicographic: the
    upper triangle of `conflict_matrix`, but only pairs whose (closed) bounding boxes overlap are
    tested -- a sweep along x -- since segments that meet share a point of both boxes. The
    number of exact tests is added to `counter[0]` when given."""
    p = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
    t = np.asarray(target_xy, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    if n < 2:
        return []
    lo, hi = np.minimum(p, t), np.maximum(p, t)
    order = np.argsort(lo[:, 0], kind="stable")
    ends = np.searchsorted(lo[order, 0], hi[order, 0], side="right")
    first: list[int] = []
    second: list[int] = []
    for s in range(n - 1):
        a = int(order[s])
        others = order[s + 1 : max(int(ends[s]), s + 1)]
        if others.size == 0:
            continue
        others = others[(lo[others, 1] <= hi[a, 1]) & (lo[a, 1] <= hi[others, 1])]
        first.extend(min(a, int(b)) for b in others)
        second.extend(max(a, int(b)) for b in others)
    if counter is not None:
        counter[0] += len(first)
    if not first:
        return []
    i, j = np.array(first), np.array(second)
    hit = segments_intersect_many(p[i], t[i], p[j], t[j])
    return sorted(zip(i[hit].tolist(), j[hit].tolist(), strict=True))


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class ResolvedConflict:
    """One conflicting pair handled by the consensus phase."""

    round: int
    """Consensus round (1-based) in which the pair was resolved."""
    robots: tuple[str, str]
    """Ids of the two robots."""
    robot_indices: tuple[int, int]
    """Their rows in the result's arrays."""
    reason: str
    """`same_target` or `crossing` (segments intersect or touch)."""
    old_targets: tuple[int, int]
    """Candidate indices before the resolution."""
    new_targets: tuple[int, int]
    """Candidate indices after it."""
    score_before: float
    """S_total of robot a + robot b at the old targets."""
    score_after: float
    """...and at the new ones."""
    relaxed: bool
    """True when no pair was free of the other robots' segments too, so only the pair's own
    conflict was removed (the paper's rule); the other robots' conflicts are left to later
    rounds."""


@dataclass(frozen=True, eq=False)
class RobotAssignment:
    """One robot's target and the score terms there (raw, unweighted; see `weights`)."""

    robot_id: str
    """Robot id."""
    kind: str
    """`biped` or `quadrotor`."""
    target_index: int
    """Chosen candidate."""
    target_xy: tuple[float, float]
    """Its position [m]."""
    total: float
    """S_total there."""
    belief: float
    """S_b there (unweighted)."""
    traversability: float
    """S_t there (unweighted)."""
    time: float
    """S_d there (unweighted)."""
    weights: KindWeights
    """Weights used."""


@dataclass(frozen=True, eq=False)
class AssignmentResult:
    """Output of `assign`. Rows follow `robot_ids`; columns follow `candidates`. In the bounded
    mode the (R, T) score matrices hold NaN at the candidates a robot did not score (`scored`)."""

    robot_ids: tuple[str, ...]
    """Searching robots, in the order given."""
    robot_kinds: tuple[str, ...]
    """Their kinds."""
    candidates: FloatArray
    """(T, 2) candidate targets [m]."""
    target_index: IntArray
    """(R,) chosen candidate per robot, after consensus."""
    target_xy: FloatArray
    """(R, 2) chosen target per robot [m]."""
    auction_target_index: IntArray
    """(R,) each robot's own best bid before the consensus phase."""
    total: FloatArray
    """(R,) S_total at the chosen target."""
    belief: FloatArray
    """(R,) S_b at the chosen target (unweighted)."""
    traversability: FloatArray
    """(R,) S_t at the chosen target (unweighted; 0 where not computed)."""
    time: FloatArray
    """(R,) S_d at the chosen target (unweighted)."""
    weights: tuple[KindWeights, ...]
    """Weights used per robot."""
    total_scores: FloatArray
    """(R, T) S_total, for display."""
    belief_scores: FloatArray
    """(R, T) S_b."""
    traversability_scores: FloatArray
    """(R, T) S_t (zeros for robots with w_t = 0 or with traversability off)."""
    time_scores: FloatArray
    """(R, T) S_d."""
    eligible: BoolArray
    """(R, T) candidates a robot may take (scored, and farther than `reach_m`, see `assign`)."""
    conflicts: tuple[ResolvedConflict, ...]
    """Conflicts resolved by the consensus phase, in order."""
    unresolved: tuple[tuple[str, str], ...]
    """Pairs still in conflict at the end: no conflict-free pair of targets existed, the round
    limit was hit, or the consensus phase is off (then: every conflict of the auction result)."""
    rounds_used: int
    """Consensus rounds that found at least one conflict (0: the auction was conflict-free)."""
    hit_round_limit: bool
    """True when `max_rounds` rounds ran and conflicts were left (they are in `unresolved`)."""
    conflict_free: bool
    """No two final segments intersect."""
    scored: BoolArray | None = None
    """(R, T) candidates with an exact S_total (all True in the full mode)."""
    work: AssignmentWork | None = None
    """Counts and timings of this call."""

    def for_robot(self, robot_id: str) -> RobotAssignment:
        i = self.robot_ids.index(robot_id)
        return RobotAssignment(
            robot_id=robot_id,
            kind=self.robot_kinds[i],
            target_index=int(self.target_index[i]),
            target_xy=(float(self.target_xy[i, 0]), float(self.target_xy[i, 1])),
            total=float(self.total[i]),
            belief=float(self.belief[i]),
            traversability=float(self.traversability[i]),
            time=float(self.time[i]),
            weights=self.weights[i],
        )


# --------------------------------------------------------------------------- consensus


@dataclass
class _PairStats:
    """Mutable tallies of the pair searches of one consensus phase."""

    searches: int = 0
    tests: int = 0
    k_largest: int = 0
    capped: int = 0
    conflict_tests: list[int] | None = None


def _ranked(scores: FloatArray) -> list[tuple[IntArray, FloatArray]]:
    """Per robot: its finite-score candidates best first (ties: lower index first), and scores."""
    out = []
    for row in scores:
        idx = np.flatnonzero(np.isfinite(row))
        order = idx[np.argsort(-row[idx], kind="stable")]
        out.append((order, row[order]))
    return out


class _Survivors:
    """One robot's ranked candidates whose segments keep clear of the other robots' segments,
    found lazily: the ranking is walked in chunks and only as far as the search asks, so the
    tests grow with the K needed, not with the robot's candidate count."""

    def __init__(
        self, order: IntArray, scores: FloatArray, p: FloatArray, candidates: FloatArray,
        pk: FloatArray, tk: FloatArray, stats: _PairStats,
    ) -> None:
        self.order, self.scores, self.p, self.candidates = order, scores, p, candidates
        self.pk, self.tk, self.stats = pk, tk, stats
        self.walked = 0 if len(pk) else len(order)
        self.idx: list[IntArray] = [] if len(pk) else [order]
        self.val: list[FloatArray] = [] if len(pk) else [scores]
        self.count = 0 if len(pk) else len(order)

    def take(self, n: int) -> tuple[IntArray, FloatArray, bool]:
        """At least n survivors (fewer when the ranking is exhausted), best first, and whether
        the ranking is exhausted (then these are all of them)."""
        while self.count < n and self.walked < len(self.order):
            chunk = max(2 * (n - self.count), 16)
            sl = slice(self.walked, self.walked + chunk)
            cand_idx = self.order[sl]
            blocked = segments_intersect_many(
                self.p, self.candidates[cand_idx][:, None, :], self.pk[None], self.tk[None]
            ).any(axis=1)
            self.stats.tests += len(cand_idx) * len(self.pk)
            keep = ~np.asarray(blocked)
            self.idx.append(cand_idx[keep])
            self.val.append(self.scores[sl][keep])
            self.count += int(keep.sum())
            self.walked += len(cand_idx)
        if len(self.idx) > 1:
            self.idx, self.val = [np.concatenate(self.idx)], [np.concatenate(self.val)]
        idx = self.idx[0] if self.idx else np.zeros(0, dtype=np.intp)
        val = self.val[0] if self.val else np.zeros(0)
        return idx, val, self.walked >= len(self.order)


def _best_pair(
    i: int,
    j: int,
    robot_xy: FloatArray,
    candidates: FloatArray,
    ranked: Sequence[tuple[IntArray, FloatArray]],
    targets: IntArray,
    avoid_others: bool,
    pair_k: int,
    pair_k_max: int | None,
    stats: _PairStats,
) -> tuple[int, int] | None:
    """argmax over (a, b) in T x T of S_i[a] + S_j[b] among conflict-free pairs, or None.

    With `avoid_others`, both new segments must also keep clear of every other robot's current
    segment, so a resolution never creates a conflict. The candidates that pass that test are
    walked best first (`_Survivors`), and the pair search runs over the top K x K of them,
    K = pair_k, 2 pair_k, ... With s_i^(K) the (K+1)-th best surviving score of i, no pair outside
    the top K x K is worth more than max(s_i^(K) + s_j^(0), s_i^(0) + s_j^(K)); once the best
    pair inside that does not clash beats that bound strictly, every pair of maximal value lies
    inside, and the smallest (a, b) among them is exactly what the argmax over the flattened
    T x T array returns. `pair_k_max` (None: no cap) stops the doubling once a conflict-free
    pair has been found; the best pair inside is then returned without that certificate.
    """
    stats.searches += 1
    pi, pj = robot_xy[i], robot_xy[j]
    others = [k for k in range(robot_xy.shape[0]) if k not in (i, j)] if avoid_others else []
    pk, tk = robot_xy[others], candidates[targets[others]]
    walk_i = _Survivors(*ranked[i], pi, candidates, pk, tk, stats)
    walk_j = _Survivors(*ranked[j], pj, candidates, pk, tk, stats)
    k = pair_k if pair_k_max is None else min(pair_k, pair_k_max)
    while True:
        # k + 1 survivors each: the (k+1)-th bounds everything outside the top k.
        a_all, sa_all, done_i = walk_i.take(k + 1)
        b_all, sb_all, done_j = walk_j.take(k + 1)
        n_i, n_j = len(a_all), len(b_all)
        if n_i == 0 or n_j == 0:
            return None
        ki, kj = min(k, n_i), min(k, n_j)
        a_idx, b_idx = a_all[:ki], b_all[:kj]
        # (ki, kj): segment p_i -> t_a against p_j -> t_b; a shared target touches, so it counts.
        clash = segments_intersect_many(
            pi, candidates[a_idx][:, None, :], pj, candidates[b_idx][None, :, :]
        )
        stats.tests += ki * kj
        stats.k_largest = max(stats.k_largest, ki, kj)
        value = np.where(clash, -np.inf, sa_all[:ki, None] + sb_all[None, :kj])
        v = float(value.max())
        bound = -math.inf
        if ki < n_i:
            bound = max(bound, float(sa_all[ki] + sb_all[0]))
        if kj < n_j:
            bound = max(bound, float(sa_all[0] + sb_all[kj]))
        complete = ki == n_i and kj == n_j and done_i and done_j
        certified = v > bound or complete
        # The cap stops the doubling only once a conflict-free pair is in hand: a capped search
        # may miss the best pair, never a feasible one.
        capped = pair_k_max is not None and k >= pair_k_max and math.isfinite(v)
        if certified or capped:
            if not certified:
                stats.capped += 1
            if not math.isfinite(v):
                return None
            a, b = np.nonzero(value == v)
            ca, cb = a_idx[a], b_idx[b]
            first = int(np.lexsort((cb, ca))[0])
            return int(ca[first]), int(cb[first])
        k = 2 * k if pair_k_max is None or k >= pair_k_max else min(2 * k, pair_k_max)


def _consensus(
    robot_xy: FloatArray,
    candidates: FloatArray,
    scores: FloatArray,
    targets_in: ArrayLike,
    max_rounds: int,
    ids: Sequence[str],
    pair_k: int,
    pair_k_max: int | None,
    stats: _PairStats,
) -> tuple[IntArray, list[ResolvedConflict], list[tuple[int, int]], int, bool]:
    ranked = _ranked(scores)
    counter = stats.conflict_tests if stats.conflict_tests is not None else [0]
    targets = np.array(targets_in, dtype=np.intp)
    resolved: list[ResolvedConflict] = []
    rounds_used = 0
    hit_limit = False
    while True:
        pairs = conflicting_pairs(robot_xy, candidates[targets], counter)
        if not pairs:
            break
        if rounds_used >= max_rounds:
            hit_limit = True
            break
        rounds_used += 1
        changed = False
        for i, j in pairs:
            p, t = robot_xy, candidates[targets]
            if not segments_intersect(p[i], t[i], p[j], t[j]):
                continue  # cleared by an earlier resolution this round
            relaxed = False
            best = _best_pair(i, j, robot_xy, candidates, ranked, targets, True,
                              pair_k, pair_k_max, stats)
            if best is None:
                relaxed = True
                best = _best_pair(i, j, robot_xy, candidates, ranked, targets, False,
                                  pair_k, pair_k_max, stats)
            if best is None:
                continue
            old = (int(targets[i]), int(targets[j]))
            reason = _CONFLICT_SAME_TARGET if old[0] == old[1] else _CONFLICT_CROSSING
            targets[i], targets[j] = best
            changed = changed or best != old
            resolved.append(
                ResolvedConflict(
                    round=rounds_used,
                    robots=(ids[i], ids[j]),
                    robot_indices=(i, j),
                    reason=reason,
                    old_targets=old,
                    new_targets=(int(best[0]), int(best[1])),
                    score_before=float(scores[i, old[0]] + scores[j, old[1]]),
                    score_after=float(scores[i, best[0]] + scores[j, best[1]]),
                    relaxed=relaxed,
                )
            )
        if not changed:
            break  # what is left cannot be resolved
    unresolved = conflicting_pairs(robot_xy, candidates[targets], counter)
    return targets, resolved, unresolved, rounds_used, hit_limit


def consensus(
    robot_xy: ArrayLike,
    candidates: ArrayLike,
    scores: ArrayLike,
    targets: ArrayLike,
    max_rounds: int,
    robot_ids: Sequence[str] | None = None,
    *,
    pair_k: int = 16,
    pair_k_max: int | None = None,
) -> tuple[IntArray, list[ResolvedConflict], list[tuple[int, int]], int, bool]:
    """Consensus phase (paper Sec. V-A2) on initial `targets` -> (targets, resolved, unresolved
    index pairs, rounds_used, hit_round_limit). `scores` (R, T) holds -inf where a robot may not go.

    A round lists the conflicting pairs (i < j, lexicographic) of the current assignment and
    walks them in order, skipping pairs an earlier resolution already cleared. A pair gets the
    best pair of targets that is conflict-free with itself AND with every other robot's current
    segment (so a resolution never adds a conflict and a round usually ends conflict-free); if no
    such pair exists, the paper's rule (conflict-free with each other only) is used; if even that
    is impossible (e.g. two robots on the same spot, whose segments always touch) the pair stays
    unresolved. Rounds repeat until no conflict is left, a round changes nothing, or `max_rounds`.
    The pair search is that of `_best_pair`: exact unless `pair_k_max` caps it.
    """
    p = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    ids = list(robot_ids) if robot_ids is not None else [str(k) for k in range(n)]
    return _consensus(p, np.asarray(candidates, dtype=float).reshape(-1, 2),
                      np.asarray(scores, dtype=float), targets, max_rounds, ids, pair_k,
                      pair_k_max, _PairStats())


# --------------------------------------------------------------------------- assign


def _kind_weights(
    cfg: AssignmentConfig,
    robot_id: str,
    kind: str,
    weights_override: Mapping[str, KindWeights] | None,
) -> KindWeights:
    if weights_override:
        if robot_id in weights_override:
            return weights_override[robot_id]
        if kind in weights_override:
            return weights_override[kind]
    if kind == "biped":
        return cfg.biped
    if kind == "quadrotor":
        return cfg.quadrotor
    raise ValueError(f"robot {robot_id!r}: unknown kind {kind!r} (expected biped or quadrotor)")


class _Ucb:
    """The belief UCB at candidates, read from an array or evaluated (once per index) by a
    function of candidate indices; `read` marks the candidates asked for."""

    def __init__(self, source: UcbSource, n_t: int) -> None:
        self.fn: UcbFn | None = None
        self.values = np.full(n_t, np.nan)
        self.read = np.zeros(n_t, dtype=bool)
        if callable(source):
            self.fn = source
        else:
            arr = np.asarray(source, dtype=float).reshape(-1)
            if arr.shape[0] != n_t:
                raise ValueError(
                    f"assign: {n_t} candidates but belief_ucb has {arr.shape[0]} values"
                )
            self.values = arr

    def need(self, idx: IntArray) -> None:
        new = np.unique(idx[~self.read[idx]])
        if new.size == 0:
            return
        self.read[new] = True
        if self.fn is None:
            return
        got = np.asarray(self.fn(new), dtype=float).reshape(-1)
        if got.shape != (new.size,):
            raise ValueError(f"assign: belief_ucb returned shape {got.shape} for {new.size} "
                             f"candidate indices (expected ({new.size},))")
        self.values[new] = got


def _full_scores(
    p: FloatArray,
    cand: FloatArray,
    ucb: FloatArray,
    slope_magnitude: SlopeFn,
    cfg: AssignmentConfig,
    weights: Sequence[KindWeights],
    w_eff: Sequence[KindWeights],
    v_max: FloatArray,
    unit_disk: FloatArray,
    map_cfg: MapConfig | None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, int]:
    """Every robot scores every candidate (the paper's auction) -> s_b, s_t, s_d, total, points."""
    n_r, n_t = p.shape[0], cand.shape[0]
    s_b = belief_scores(ucb, n_r)
    s_d = time_scores(p, cand, v_max)
    s_t = np.zeros((n_r, n_t))
    rows = [k for k, w in enumerate(weights) if w.w_t > 0.0] if cfg.traversability else []
    points = 0
    if rows:
        samples = ellipse_samples(p[rows], cand, unit_disk, cfg.ellipse_width_ratio)
        if map_cfg is not None:
            hi = np.array(map_cfg.size_m, dtype=float)
            samples = np.clip(samples, 0.0, hi)
        s_t[rows] = traversability_scores(samples, slope_magnitude, cfg.alpha_t)
        points = len(rows) * n_t * unit_disk.shape[0]
    return s_b, s_t, s_d, total_scores(s_b, s_t, s_d, w_eff), points


def _bounded_sets(
    p: FloatArray,
    cand: FloatArray,
    ucb: _Ucb,
    costly: Sequence[bool],
    w_eff: Sequence[KindWeights],
    v_max: FloatArray,
    kept: Mapping[int, int],
    cfg: AssignmentConfig,
    budget: AssignmentBudget,
    step_s: float,
    retired: BoolArray | None = None,
) -> list[IntArray]:
    """Per robot, the candidate indices (distinct) it scores exactly in the bounded mode: the
    same whether or not it keeps its target (so its displayed scores do not depend on that),
    plus the kept target."""
    n_r, n_t = p.shape[0], cand.shape[0]
    grid = _GridIndex.of(cand)
    if grid is not None:
        spacing = grid.spacing_m
    else:
        span = np.ptp(cand, axis=0)
        area = float(span[0]) * float(span[1])
        spacing = math.sqrt(area / n_t) if area > 0 else float(span.max()) / max(n_t - 1, 1)
    period_s = cfg.retarget_every_steps * step_s
    local: dict[int, IntArray] = {}
    for r in range(n_r):
        radius = max(budget.reach_periods * float(v_max[r]) * period_s, 2.0 * spacing)
        local[r] = grid.within(p[r], radius) if grid is not None else _within_scan(
            cand, p[r], radius)
    if budget.far_pool is None or budget.far_pool >= n_t:
        pool = np.arange(n_t)
    elif grid is not None:
        pool = grid.pool(budget.far_pool)
    else:
        pool = np.arange(0, n_t, math.ceil(n_t / budget.far_pool))
    parts = [*local.values(), np.array(list(kept.values()), dtype=np.intp)]
    if local:
        parts.append(pool)
    ucb.need(np.concatenate(parts))

    # Set operations by marking a (T,) buffer: work ~ |local| + |pool| per robot, no sorting.
    mark = np.zeros(n_t, dtype=bool)
    sets: list[IntArray] = []
    for r in range(n_r):
        mark[local[r]] = True
        far = pool[~mark[pool]] if retired is None else pool[~mark[pool] & ~retired[pool]]
        mark[local[r]] = False
        if costly[r] and far.size > budget.n_far:
            # Cheap upper bound of S_total (S_t <= 0): rank the far pool, keep the n_far best.
            d = cand[far] - p[r]
            bound = (w_eff[r].w_b * ucb.values[far]
                     - w_eff[r].w_d * np.hypot(d[:, 0], d[:, 1]) / v_max[r])
            far = far[np.argsort(-bound, kind="stable")[: budget.n_far]]
        chosen = np.concatenate([local[r], far])
        if r in kept and not np.any(chosen == kept[r]):
            # A robot keeps its target even when it is neither near nor among the best far.
            chosen = np.append(chosen, kept[r])
        sets.append(chosen)
    return sets


def _bounded_scores(
    p: FloatArray,
    cand: FloatArray,
    ucb: FloatArray,
    sets: Sequence[IntArray],
    costly: Sequence[bool],
    slope_magnitude: SlopeFn,
    cfg: AssignmentConfig,
    w_eff: Sequence[KindWeights],
    v_max: FloatArray,
    unit_disk: FloatArray,
    map_cfg: MapConfig | None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, BoolArray, int]:
    """s_b, s_t, s_d, total, distance at each robot's own candidates (NaN elsewhere), the mask
    of those, and the slope points used. The same arithmetic as
    `_full_scores`, element by element, so a candidate's score does not depend on the mode."""
    n_r, n_t = p.shape[0], cand.shape[0]
    rows = np.concatenate([np.full(len(s), r, dtype=np.intp) for r, s in enumerate(sets)])
    cols = np.concatenate(sets) if sets else np.zeros(0, dtype=np.intp)
    d = cand[cols] - p[rows]
    pair_dist = np.hypot(d[:, 0], d[:, 1])
    pair_s_d = -pair_dist / v_max[rows]
    pair_s_b = ucb[cols]
    pair_s_t = np.zeros(len(cols))
    hard = np.asarray(costly, dtype=bool)[rows]
    points = 0
    if hard.any():
        axes = _axes(p[rows[hard]], cand[cols[hard]], cfg.ellipse_width_ratio,
                     ELLIPSE_MIN_SEMI_MAJOR_M)
        samples = _map_disk(axes, unit_disk)
        if map_cfg is not None:
            samples = np.clip(samples, 0.0, np.array(map_cfg.size_m, dtype=float))
        pair_s_t[hard] = _slope_stats(samples, slope_magnitude, cfg.alpha_t)
        points = samples.shape[0] * samples.shape[1]
    w = np.array([[k.w_b, k.w_t, k.w_d] for k in w_eff], dtype=float).reshape(-1, 3)[rows]
    pair_total = w[:, 0] * pair_s_b + w[:, 1] * pair_s_t + w[:, 2] * pair_s_d
    out = []
    for values in (pair_s_b, pair_s_t, pair_s_d, pair_total, pair_dist):
        m = np.full((n_r, n_t), np.nan)
        m[rows, cols] = values
        out.append(m)
    scored = np.zeros((n_r, n_t), dtype=bool)
    scored[rows, cols] = True
    return out[0], out[1], out[2], out[3], out[4], scored, points


def assign(
    robot_ids: Sequence[str],
    robot_xy: ArrayLike,
    robot_kinds: Sequence[str],
    candidates: ArrayLike,
    belief_ucb: UcbSource,
    slope_magnitude: SlopeFn,
    cfg: AssignmentConfig,
    v_max_by_kind: Mapping[str, float],
    rng: np.random.Generator,
    weights_override: Mapping[str, KindWeights] | None = None,
    *,
    map_cfg: MapConfig | None = None,
    keep: Mapping[str, int] | None = None,
    budget: AssignmentBudget | None = None,
    step_s: float | None = None,
    retired: ArrayLike | None = None,
) -> AssignmentResult:
    """Auction + consensus for the searching robots (paper Sec. V-A, SPEC section 5).

    Pass only the robots that search; rescuing / mapping robots are not obstacles here.
    - `belief_ucb`: mu_b + alpha_b sigma_b at the candidates, computed by the caller: an array
      (T,), or a function of candidate indices (k,) -> (k,), called once per `assign` on the
      indices it needs (all T in the full mode; the local reaches and the far pool otherwise).
    - `slope_magnitude`: |grad mu_e| of the terrain estimate; called once per call on the
      ellipse samples of the robots whose w_t > 0, and not at all when `cfg.traversability` is off.
    - `rng`: exactly one `unit_disk_samples(rng, cfg.n_ellipse_samples)` draw is taken from it.
    - `weights_override`: KindWeights keyed by robot id or by kind (id wins), else cfg's.
    - `map_cfg`: when given, ellipse samples are clipped into the map. Clipping is a projection
      onto a convex set holding both foci, so clipped samples stay inside their ellipse; without
      it the slope function is queried outside the map, where a GP mean flattens to its prior and
      would make paths along the border look easy.
    Candidates within `cfg.reach_m` of a robot are not eligible for it (they would count as
    reached at once and trigger an immediate retarget), unless no scored candidate is farther.
    - `keep`: robot id -> candidate index the robot keeps (it is not due for a new target): its
      only eligible candidate, so the consensus plans around it and never moves it.
    - `budget`: bounds on the work per robot (default `AssignmentBudget()`: the paper's
      algorithm for T <= 400, the bounded mode above).
    - `step_s`: duration of a step [s] (the scenario's `mpc.step_s`, default MPCConfig's), for
      the local reach of the bounded mode (`AssignmentBudget.reach_periods`).
    - `retired`: (T,) bool, candidates no robot may take any more (already reached, see
      `AssignmentConfig.retire_reached`); a robot with nothing else left falls back to them.
    """
    t_start = time.perf_counter()
    budget = budget if budget is not None else AssignmentBudget()
    step_s = float(step_s) if step_s is not None else MPCConfig().step_s
    if not step_s > 0.0:
        raise ValueError(f"assign: step_s must be > 0, got {step_s}")
    ids = tuple(str(r) for r in robot_ids)
    kinds = tuple(str(k) for k in robot_kinds)
    p = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
    cand = np.asarray(candidates, dtype=float).reshape(-1, 2)
    n_r, n_t = p.shape[0], cand.shape[0]
    if len(ids) != n_r or len(kinds) != n_r:
        raise ValueError(f"assign: {len(ids)} ids, {len(kinds)} kinds, {n_r} positions")
    if len(set(ids)) != n_r:
        raise ValueError(f"assign: robot ids are not unique: {ids}")
    if n_t == 0:
        raise ValueError("assign: no candidates")
    ucb = _Ucb(belief_ucb, n_t)
    gone = (np.zeros(n_t, dtype=bool) if retired is None
            else np.asarray(retired, dtype=bool).reshape(-1))
    if gone.shape != (n_t,):
        raise ValueError(f"assign: retired must have shape ({n_t},), got {gone.shape}")
    if cfg.max_rounds < 0:
        raise ValueError(f"assign: max_rounds must be >= 0, got {cfg.max_rounds}")

    weights = tuple(
        _kind_weights(cfg, r, k, weights_override) for r, k in zip(ids, kinds, strict=True)
    )
    try:
        v_max = np.array([float(v_max_by_kind[k]) for k in kinds])
    except KeyError as e:
        raise ValueError(f"assign: no v_max for robot kind {e.args[0]!r}") from None
    if np.any(v_max <= 0.0):
        raise ValueError(f"assign: v_max must be > 0, got {dict(v_max_by_kind)}")
    kept: dict[int, int] = {}
    for rid, index in (keep or {}).items():
        if rid not in ids:
            raise ValueError(f"assign: keep names robot {rid!r}, which is not searching")
        if not 0 <= int(index) < n_t:
            raise ValueError(f"assign: keep[{rid!r}] = {index} is not a candidate index")
        kept[ids.index(rid)] = int(index)
    unit_disk = unit_disk_samples(rng, cfg.n_ellipse_samples)
    w_eff = (
        weights if cfg.traversability else tuple(KindWeights(w.w_b, 0.0, w.w_d) for w in weights)
    )
    costly = [cfg.traversability and w.w_t > 0.0 for w in weights]
    full = n_t <= budget.full_below

    # Auction phase: score terms (paper Eq. 12-15).
    if full:
        if n_r:
            ucb.need(np.arange(n_t))
        s_b, s_t, s_d, total, points = _full_scores(
            p, cand, ucb.values, slope_magnitude, cfg, weights, w_eff, v_max, unit_disk,
            map_cfg)
        scored = np.ones((n_r, n_t), dtype=bool)
        dist = np.hypot(*(cand[None, :, :] - p[:, None, :]).transpose(2, 0, 1))
        eligible = dist > cfg.reach_m
    else:
        sets = _bounded_sets(p, cand, ucb, costly, w_eff, v_max, kept, cfg, budget, step_s,
                             gone)
        s_b, s_t, s_d, total, dist, scored, points = _bounded_scores(
            p, cand, ucb.values, sets, costly, slope_magnitude, cfg, w_eff, v_max, unit_disk,
            map_cfg)
        eligible = scored & (dist > cfg.reach_m)
    if gone.any():
        fresh = eligible & ~gone[None, :]
        eligible = np.where(fresh.any(axis=1, keepdims=True), fresh, eligible)
    none_far = ~eligible.any(axis=1)
    eligible[none_far] = scored[none_far]
    for row, index in kept.items():
        eligible[row] = False
        eligible[row, index] = True
    bid = np.where(eligible, total, -np.inf)
    auction_targets = np.argmax(bid, axis=1) if n_r else np.zeros(0, dtype=np.intp)
    t_scored = time.perf_counter()

    # Consensus phase (paper Sec. V-A2).
    stats = _PairStats(conflict_tests=[0])
    if cfg.conflict_resolution and n_r > 1:
        targets, resolved, unresolved, rounds, hit_limit = _consensus(
            p, cand, bid, auction_targets, cfg.max_rounds, ids, budget.pair_k,
            None if full else budget.pair_k_max, stats)
    else:
        targets = auction_targets.copy()
        resolved, rounds, hit_limit = [], 0, False
        unresolved = conflicting_pairs(p, cand[targets], stats.conflict_tests)
    t_end = time.perf_counter()

    rr = np.arange(n_r)
    work = AssignmentWork(
        mode="full" if full else "bounded",
        scored_per_robot=tuple(int(v) for v in scored.sum(axis=1)),
        slope_points=points,
        ucb_points=int(ucb.read.sum()),
        pair_searches=stats.searches,
        pair_tests=stats.tests,
        pair_k_largest=stats.k_largest,
        pair_capped=stats.capped,
        conflict_tests=stats.conflict_tests[0] if stats.conflict_tests else 0,
        scoring_s=t_scored - t_start,
        consensus_s=t_end - t_scored,
    )
    return AssignmentResult(
        robot_ids=ids,
        robot_kinds=kinds,
        candidates=cand,
        target_index=targets,
        target_xy=cand[targets],
        auction_target_index=auction_targets,
        total=total[rr, targets],
        belief=s_b[rr, targets],
        traversability=s_t[rr, targets],
        time=s_d[rr, targets],
        weights=w_eff,
        total_scores=total,
        belief_scores=s_b,
        traversability_scores=s_t,
        time_scores=s_d,
        eligible=eligible,
        conflicts=tuple(resolved),
        unresolved=tuple((ids[i], ids[j]) for i, j in unresolved),
        rounds_used=rounds,
        hit_round_limit=hit_limit,
        conflict_free=not unresolved,
        scored=scored,
        work=work,
    )
