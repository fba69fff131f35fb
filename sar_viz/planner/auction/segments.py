"""Segment geometry of the consensus phase (paper Sec. V-A2): two robots conflict when their
robot-to-target segments intersect (closed segments: touching, shared endpoints -- hence also
the same target -- and collinear overlaps all count)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sar_viz.planner.auction.aliases import BoolArray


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
