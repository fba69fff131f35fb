# Frozen copy of sar_viz/auction.py at commit 656811f (before the bounded assignment of issue
# 11), kept verbatim as the reference the current implementation must reproduce exactly on small
# T: same targets, same scores, same rng consumption. Do not edit; it is not imported by sar_viz.
"""Search-target assignment: auction scores + consensus conflict resolution (paper Sec. V-A).

Auction phase: every searching robot scores every candidate target t (paper Eq. 12-15,
SPEC section 5) and bids on its best one:

    S_b(t) = mu_b(t) + alpha_b sigma_b(t)                   belief UCB (caller supplies it)
    S_t(t) = -mean_M |grad mu_e| - alpha_t std_M |grad mu_e|  over M ellipse samples
    S_d(t) = -|t - p0| / v_max
    S(t)   = w_b S_b + w_t S_t + w_d S_d                    weights per robot kind

Consensus phase: two robots conflict when their robot-to-target segments intersect (closed
segments: touching, shared endpoints -- hence also the same target -- and collinear overlaps all
count). A conflicting pair is given the pair of targets with the highest summed score among the
conflict-free pairs; this repeats until no conflict is left or `max_rounds` is hit.

Everything here is a pure function of its arguments; the only randomness is one draw of
unit-disk samples from the caller's `numpy.random.Generator` per `assign` call.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from sar_viz.config import AssignmentConfig, KindWeights, MapConfig

SlopeFn = Callable[[np.ndarray], np.ndarray]
"""`slope_magnitude(points (k, 2)) -> (k,)`: |grad mu_e| of the terrain map (paper Eq. 9-11)."""

ELLIPSE_MIN_SEMI_MAJOR_M = 0.25
"""Smallest semi-major axis of a sampling ellipse [m]; a robot standing on the candidate gets a
disk of this radius instead of a degenerate point (see `ellipse_axes`)."""

_CONFLICT_SAME_TARGET = "same_target"
_CONFLICT_CROSSING = "crossing"


# --------------------------------------------------------------------------- candidates


def candidate_grid(size_m: tuple[float, float], n: int) -> np.ndarray:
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


# --------------------------------------------------------------------------- ellipse sampling


def unit_disk_samples(rng: np.random.Generator, m: int) -> np.ndarray:
    """M points uniform in the unit disk -> (M, 2); drawn once and mapped onto every ellipse."""
    if m < 1:
        raise ValueError(f"unit_disk_samples: m must be >= 1, got {m}")
    u = rng.random((m, 2))
    # sqrt of the radius draw makes the density uniform in area, not in radius.
    radius = np.sqrt(u[:, 0])
    angle = 2.0 * math.pi * u[:, 1]
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])


def ellipse_axes(
    robot_xy: np.ndarray,
    candidates: np.ndarray,
    width_ratio: float,
    min_semi_major_m: float = ELLIPSE_MIN_SEMI_MAJOR_M,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Geometry of the ellipses with foci p (robot) and t (candidate), broadcast over (R, T).

    With focal half-distance c = |t - p| / 2 and the configured ratio rho = b / a (paper Fig. 3b):
    a = c / sqrt(1 - rho^2), so that a^2 - b^2 = c^2 and the foci are exactly p and t.
    Short segments are floored: a = max(a, min_semi_major_m) and then b = sqrt(a^2 - c^2), which
    keeps the foci exact and turns smoothly into a disk of radius `min_semi_major_m` when p == t
    (the ratio is then wider than rho; it equals rho whenever c >= min_semi_major_m
    sqrt(1 - rho^2)). The major axis points from p to t (along +x when p == t).

    Returns centre (R, T, 2), major unit vector (R, T, 2), a (R, T), b (R, T).
    """
    if not 0.0 < width_ratio < 1.0:
        raise ValueError(f"ellipse_width_ratio must be in (0, 1), got {width_ratio}")
    if min_semi_major_m <= 0.0:
        raise ValueError(f"min_semi_major_m must be > 0, got {min_semi_major_m}")
    p = np.asarray(robot_xy, dtype=float)[:, None, :]
    t = np.asarray(candidates, dtype=float)[None, :, :]
    d = t - p
    dist = np.hypot(d[..., 0], d[..., 1])
    c = 0.5 * dist
    a = np.maximum(c / math.sqrt(1.0 - width_ratio**2), min_semi_major_m)
    b = np.sqrt(np.maximum(a * a - c * c, 0.0))
    safe = np.where(dist > 0.0, dist, 1.0)
    major = np.where((dist > 0.0)[..., None], d / safe[..., None], np.array([1.0, 0.0]))
    centre = 0.5 * (p + t)
    return np.broadcast_to(centre, d.shape), major, a, b


def ellipse_samples(
    robot_xy: np.ndarray,
    candidates: np.ndarray,
    unit_disk: np.ndarray,
    width_ratio: float,
    min_semi_major_m: float = ELLIPSE_MIN_SEMI_MAJOR_M,
) -> np.ndarray:
    """The M unit-disk samples mapped affinely into each (robot, candidate) ellipse -> (R, T, M, 2).

    x = centre + a u_1 e_major + b u_2 e_minor: an affine image of a uniform disk sample is
    uniform in the ellipse, and |u| <= 1 puts it inside (sum of focal distances <= 2a).
    """
    centre, major, a, b = ellipse_axes(robot_xy, candidates, width_ratio, min_semi_major_m)
    minor = np.stack([-major[..., 1], major[..., 0]], axis=-1)
    ud = np.asarray(unit_disk, dtype=float)
    along = a[..., None] * ud[None, None, :, 0]  # (R, T, M)
    across = b[..., None] * ud[None, None, :, 1]
    return (
        centre[:, :, None, :]
        + along[..., None] * major[:, :, None, :]
        + across[..., None] * minor[:, :, None, :]
    )


# --------------------------------------------------------------------------- score terms


def belief_scores(belief_ucb: np.ndarray, n_robots: int) -> np.ndarray:
    """S_b (paper Eq. 12): the belief UCB at each candidate, the same for every robot -> (R, T)."""
    ucb = np.asarray(belief_ucb, dtype=float)
    return np.broadcast_to(ucb, (n_robots, ucb.shape[0])).copy()


def traversability_scores(
    samples: np.ndarray, slope_magnitude: SlopeFn, alpha_t: float
) -> np.ndarray:
    """S_t (paper Eq. 13): -mean - alpha_t std of |slope| over the M samples -> (R, T).

    `samples` is (R, T, M, 2); the slope function is called once on all R*T*M points. The std is
    the population std (ddof = 0) of the M values, as the paper's "std of the M slopes".
    """
    r, t, m, _ = samples.shape
    if r == 0:
        return np.zeros((0, t))
    slopes = np.asarray(slope_magnitude(samples.reshape(-1, 2)), dtype=float)
    if slopes.shape != (r * t * m,):
        raise ValueError(f"slope_magnitude must return shape ({r * t * m},), got {slopes.shape}")
    slopes = slopes.reshape(r, t, m)
    return -slopes.mean(axis=2) - alpha_t * slopes.std(axis=2)


def time_scores(robot_xy: np.ndarray, candidates: np.ndarray, v_max_mps: np.ndarray) -> np.ndarray:
    """S_d (paper Eq. 14): -|t - p0| / v_max per robot -> (R, T)."""
    d = np.asarray(candidates, dtype=float)[None, :, :] - np.asarray(robot_xy, dtype=float)[:, None]
    return -np.hypot(d[..., 0], d[..., 1]) / np.asarray(v_max_mps, dtype=float)[:, None]


def total_scores(
    s_b: np.ndarray, s_t: np.ndarray, s_d: np.ndarray, weights: Sequence[KindWeights]
) -> np.ndarray:
    """S_total = w_b S_b + w_t S_t + w_d S_d with each robot's weights (paper Eq. 15) -> (R, T)."""
    w = np.array([[k.w_b, k.w_t, k.w_d] for k in weights], dtype=float).reshape(-1, 3)
    return w[:, 0:1] * s_b + w[:, 1:2] * s_t + w[:, 2:3] * s_d


# --------------------------------------------------------------------------- segment geometry


def _cross(o_x, o_y, a_x, a_y, b_x, b_y):
    """z of (a - o) x (b - o): > 0 when o -> a -> b turns left, 0 when collinear."""
    return (a_x - o_x) * (b_y - o_y) - (a_y - o_y) * (b_x - o_x)


def _in_box(a_x, a_y, b_x, b_y, x, y):
    """x lies in the bounding box of segment a-b (used only once x is known to be collinear)."""
    return (
        (np.minimum(a_x, b_x) <= x)
        & (x <= np.maximum(a_x, b_x))
        & (np.minimum(a_y, b_y) <= y)
        & (y <= np.maximum(a_y, b_y))
    )


def segments_intersect_many(
    p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray
) -> np.ndarray:
    """Closed-segment intersection of [p1, p2] and [q1, q2], broadcast over leading axes.

    Orientation test (CLRS 33.1): a proper crossing has q1, q2 strictly on opposite sides of line
    p and p1, p2 strictly on opposite sides of line q; otherwise the segments meet only if an
    endpoint is collinear with the other segment and inside its bounding box. This covers, with
    no special cases, shared endpoints, T-junctions, collinear overlaps (collinear but disjoint
    segments fail the box test), and zero-length segments (a point meets a segment iff it lies on
    it). Touching counts as intersecting. The signs are those of the float cross products; with
    inputs whose products are exact (e.g. small integers, the candidate grid) the test is exact.
    """
    p1, p2, q1, q2 = (np.asarray(v, dtype=float) for v in (p1, p2, q1, q2))
    p1x, p1y, p2x, p2y = p1[..., 0], p1[..., 1], p2[..., 0], p2[..., 1]
    q1x, q1y, q2x, q2y = q1[..., 0], q1[..., 1], q2[..., 0], q2[..., 1]
    d1 = np.sign(_cross(p1x, p1y, p2x, p2y, q1x, q1y))
    d2 = np.sign(_cross(p1x, p1y, p2x, p2y, q2x, q2y))
    d3 = np.sign(_cross(q1x, q1y, q2x, q2y, p1x, p1y))
    d4 = np.sign(_cross(q1x, q1y, q2x, q2y, p2x, p2y))
    proper = (d1 * d2 < 0) & (d3 * d4 < 0)
    touch = (
        ((d1 == 0) & _in_box(p1x, p1y, p2x, p2y, q1x, q1y))
        | ((d2 == 0) & _in_box(p1x, p1y, p2x, p2y, q2x, q2y))
        | ((d3 == 0) & _in_box(q1x, q1y, q2x, q2y, p1x, p1y))
        | ((d4 == 0) & _in_box(q1x, q1y, q2x, q2y, p2x, p2y))
    )
    return proper | touch


def segments_intersect(p1, p2, q1, q2) -> bool:
    """Scalar form of `segments_intersect_many` for two segments given as (x, y) pairs."""
    return bool(segments_intersect_many(p1, p2, q1, q2))


def conflict_matrix(robot_xy: np.ndarray, target_xy: np.ndarray) -> np.ndarray:
    """(R, R) bool: robots i != j whose segments p_i -> t_i and p_j -> t_j intersect."""
    p = np.asarray(robot_xy, dtype=float)
    t = np.asarray(target_xy, dtype=float)
    hit = segments_intersect_many(p[:, None], t[:, None], p[None, :], t[None, :])
    np.fill_diagonal(hit, False)
    return hit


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
    kind: str
    target_index: int
    target_xy: tuple[float, float]
    total: float
    belief: float
    traversability: float
    time: float
    weights: KindWeights


@dataclass(frozen=True, eq=False)
class AssignmentResult:
    """Output of `assign`. Rows follow `robot_ids`; columns follow `candidates`."""

    robot_ids: tuple[str, ...]
    robot_kinds: tuple[str, ...]
    candidates: np.ndarray
    """(T, 2) candidate targets [m]."""
    target_index: np.ndarray
    """(R,) chosen candidate per robot, after consensus."""
    target_xy: np.ndarray
    """(R, 2) chosen target per robot [m]."""
    auction_target_index: np.ndarray
    """(R,) each robot's own best bid before the consensus phase."""
    total: np.ndarray
    """(R,) S_total at the chosen target."""
    belief: np.ndarray
    """(R,) S_b at the chosen target (unweighted)."""
    traversability: np.ndarray
    """(R,) S_t at the chosen target (unweighted; 0 where not computed)."""
    time: np.ndarray
    """(R,) S_d at the chosen target (unweighted)."""
    weights: tuple[KindWeights, ...]
    """Weights used per robot."""
    total_scores: np.ndarray
    """(R, T) S_total, for display."""
    belief_scores: np.ndarray
    """(R, T) S_b."""
    traversability_scores: np.ndarray
    """(R, T) S_t (zeros for robots with w_t = 0 or with traversability off)."""
    time_scores: np.ndarray
    """(R, T) S_d."""
    eligible: np.ndarray
    """(R, T) candidates a robot may take (farther than `reach_m`, see `assign`)."""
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

    @property
    def targets_xy(self) -> np.ndarray:
        """Alias of `target_xy` (the name sar_viz.mission reads)."""
        return self.target_xy

    @property
    def score_matrix(self) -> np.ndarray:
        """Alias of `total_scores` (the name sar_viz.mission reads)."""
        return self.total_scores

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


def _best_pair(
    i: int,
    j: int,
    robot_xy: np.ndarray,
    candidates: np.ndarray,
    scores: np.ndarray,
    targets: np.ndarray,
    avoid_others: bool,
) -> tuple[int, int] | None:
    """argmax over (a, b) in T x T of S_i[a] + S_j[b] among conflict-free pairs, or None.

    `scores` holds -inf at ineligible candidates. With `avoid_others`, both new segments must also
    keep clear of every other robot's current segment, so a resolution never creates a conflict.
    """
    pi, pj = robot_xy[i], robot_xy[j]
    # (T, T): segment p_i -> t_a against p_j -> t_b; a shared target touches, so it is included.
    clash = segments_intersect_many(
        pi[None, None, :], candidates[:, None, :], pj[None, None, :], candidates[None, :, :]
    )
    ok_i = np.isfinite(scores[i])
    ok_j = np.isfinite(scores[j])
    if avoid_others:
        others = [k for k in range(robot_xy.shape[0]) if k not in (i, j)]
        if others:
            pk = robot_xy[others]
            tk = candidates[targets[others]]
            # (T, K) each candidate segment of i (resp. j) against each other robot's segment.
            ok_i &= ~segments_intersect_many(
                pi[None, None, :], candidates[:, None, :], pk[None], tk[None]
            ).any(axis=1)
            ok_j &= ~segments_intersect_many(
                pj[None, None, :], candidates[:, None, :], pk[None], tk[None]
            ).any(axis=1)
    value = scores[i][:, None] + scores[j][None, :]
    value = np.where(~clash & ok_i[:, None] & ok_j[None, :], value, -np.inf)
    flat = int(np.argmax(value))
    if not np.isfinite(value.flat[flat]):
        return None
    a, b = divmod(flat, candidates.shape[0])
    return a, b


def consensus(
    robot_xy: np.ndarray,
    candidates: np.ndarray,
    scores: np.ndarray,
    targets: np.ndarray,
    max_rounds: int,
    robot_ids: Sequence[str] | None = None,
) -> tuple[np.ndarray, list[ResolvedConflict], list[tuple[int, int]], int, bool]:
    """Consensus phase (paper Sec. V-A2) on initial `targets` -> (targets, resolved, unresolved
    index pairs, rounds_used, hit_round_limit).

    A round lists the conflicting pairs (i < j, lexicographic) of the current assignment and
    walks them in order, skipping pairs an earlier resolution already cleared. A pair gets the
    best pair of targets that is conflict-free with itself AND with every other robot's current
    segment (so a resolution never adds a conflict and a round usually ends conflict-free); if no
    such pair exists, the paper's rule (conflict-free with each other only) is used; if even that
    is impossible (e.g. two robots on the same spot, whose segments always touch) the pair stays
    unresolved. Rounds repeat until no conflict is left, a round changes nothing, or `max_rounds`.
    """
    n = robot_xy.shape[0]
    ids = list(robot_ids) if robot_ids is not None else [str(k) for k in range(n)]
    targets = np.array(targets, dtype=int)
    resolved: list[ResolvedConflict] = []
    rounds_used = 0
    hit_limit = False
    while True:
        hit = conflict_matrix(robot_xy, candidates[targets])
        if not hit.any():
            break
        if rounds_used >= max_rounds:
            hit_limit = True
            break
        rounds_used += 1
        changed = False
        for i, j in zip(*np.nonzero(np.triu(hit)), strict=True):
            i, j = int(i), int(j)
            p, t = robot_xy, candidates[targets]
            if not segments_intersect(p[i], t[i], p[j], t[j]):
                continue  # cleared by an earlier resolution this round
            relaxed = False
            best = _best_pair(i, j, robot_xy, candidates, scores, targets, avoid_others=True)
            if best is None:
                relaxed = True
                best = _best_pair(i, j, robot_xy, candidates, scores, targets, avoid_others=False)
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
    hit = conflict_matrix(robot_xy, candidates[targets])
    unresolved = [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(hit)), strict=True)]
    return targets, resolved, unresolved, rounds_used, hit_limit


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


def assign(
    robot_ids: Sequence[str],
    robot_xy: np.ndarray,
    robot_kinds: Sequence[str],
    candidates: np.ndarray,
    belief_ucb: np.ndarray,
    slope_magnitude: SlopeFn,
    cfg: AssignmentConfig,
    v_max_by_kind: Mapping[str, float],
    rng: np.random.Generator,
    weights_override: Mapping[str, KindWeights] | None = None,
    *,
    map_cfg: MapConfig | None = None,
    keep: Mapping[str, int] | None = None,
) -> AssignmentResult:
    """Auction + consensus for the searching robots (paper Sec. V-A, SPEC section 5).

    Pass only the robots that search; rescuing / mapping robots are not obstacles here.
    - `belief_ucb` (T,): mu_b + alpha_b sigma_b at each candidate, computed by the caller.
    - `slope_magnitude`: |grad mu_e| of the terrain estimate; called once per call on the
      ellipse samples of the robots whose w_t > 0, and not at all when `cfg.traversability` is off.
    - `rng`: exactly one `unit_disk_samples(rng, cfg.n_ellipse_samples)` draw is taken from it.
    - `weights_override`: KindWeights keyed by robot id or by kind (id wins), else cfg's.
    - `map_cfg`: when given, ellipse samples are clipped into the map. Clipping is a projection
      onto a convex set holding both foci, so clipped samples stay inside their ellipse; without
      it the slope function is queried outside the map, where a GP mean flattens to its prior and
      would make paths along the border look easy.
    Candidates within `cfg.reach_m` of a robot are not eligible for it (they would count as
    reached at once and trigger an immediate retarget), unless no candidate is farther away.
    - `keep`: robot id -> candidate index the robot keeps (it is not due for a new target): its
      only eligible candidate, so the consensus plans around it and never moves it.
    """
    ids = tuple(str(r) for r in robot_ids)
    kinds = tuple(str(k) for k in robot_kinds)
    p = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
    cand = np.asarray(candidates, dtype=float).reshape(-1, 2)
    ucb = np.asarray(belief_ucb, dtype=float).reshape(-1)
    n_r, n_t = p.shape[0], cand.shape[0]
    if len(ids) != n_r or len(kinds) != n_r:
        raise ValueError(f"assign: {len(ids)} ids, {len(kinds)} kinds, {n_r} positions")
    if len(set(ids)) != n_r:
        raise ValueError(f"assign: robot ids are not unique: {ids}")
    if n_t == 0 or ucb.shape[0] != n_t:
        raise ValueError(f"assign: {n_t} candidates but belief_ucb has {ucb.shape[0]} values")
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
    unit_disk = unit_disk_samples(rng, cfg.n_ellipse_samples)

    # Auction phase: score terms (paper Eq. 12-15).
    s_b = belief_scores(ucb, n_r)
    s_d = time_scores(p, cand, v_max)
    s_t = np.zeros((n_r, n_t))
    rows = [k for k, w in enumerate(weights) if w.w_t > 0.0] if cfg.traversability else []
    if rows:
        samples = ellipse_samples(p[rows], cand, unit_disk, cfg.ellipse_width_ratio)
        if map_cfg is not None:
            hi = np.array(map_cfg.size_m, dtype=float)
            samples = np.clip(samples, 0.0, hi)
        s_t[rows] = traversability_scores(samples, slope_magnitude, cfg.alpha_t)
    w_eff = (
        weights if cfg.traversability else tuple(KindWeights(w.w_b, 0.0, w.w_d) for w in weights)
    )
    total = total_scores(s_b, s_t, s_d, w_eff)

    dist = np.hypot(*(cand[None, :, :] - p[:, None, :]).transpose(2, 0, 1))
    eligible = dist > cfg.reach_m
    eligible[~eligible.any(axis=1)] = True
    for rid, index in (keep or {}).items():
        row = ids.index(rid)
        eligible[row] = False
        eligible[row, int(index)] = True
    bid = np.where(eligible, total, -np.inf)
    auction_targets = np.argmax(bid, axis=1) if n_r else np.zeros(0, dtype=int)

    # Consensus phase (paper Sec. V-A2).
    if cfg.conflict_resolution and n_r > 1:
        targets, resolved, unresolved, rounds, hit_limit = consensus(
            p, cand, bid, auction_targets, cfg.max_rounds, ids
        )
    else:
        targets = auction_targets.copy()
        resolved, rounds, hit_limit = [], 0, False
        hit = conflict_matrix(p, cand[targets]) if n_r else np.zeros((0, 0), dtype=bool)
        unresolved = [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(hit)), strict=True)]

    rr = np.arange(n_r)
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
    )
