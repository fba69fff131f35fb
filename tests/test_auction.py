"""Tests of sar_viz.planner.auction against independent references.

- score terms: a per-robot, per-candidate loop over the paper's Eq. 12-15;
- ellipse geometry: the focal-distance definition of an ellipse;
- segment intersection: an exact rational (fractions.Fraction) parametric test, a different
  algorithm from the orientation test under test;
- consensus: brute force over every target tuple;
- the bounded assignment: today's algorithm, frozen in tests/auction_reference.py,
  which it must reproduce bit for bit on small T, and brute force on pruned cases.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import statistics
from dataclasses import replace
from fractions import Fraction

import auction_reference as today
import numpy as np
import pytest

from sar_viz.config import AssignmentConfig, KindWeights, MapConfig
from sar_viz.planner.auction import (
    ELLIPSE_MIN_SEMI_MAJOR_M,
    AssignmentBudget,
    AssignmentInputs,
    GridIndex,
    assign,
    candidate_grid,
    conflict_matrix,
    conflicting_pairs,
    consensus,
    ellipse_axes,
    ellipse_samples,
    segments_intersect,
    segments_intersect_many,
    unit_disk_samples,
)

V_MAX = {"biped": 0.4, "quadrotor": 1.5}


# --------------------------------------------------------------------------- references


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1])


def _crs(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1]


def _on_segment_ref(x, a, b) -> bool:
    if a == b:
        return x == a
    ab, ax = _sub(b, a), _sub(x, a)
    return _crs(ab, ax) == 0 and 0 <= _dot(ax, ab) <= _dot(ab, ab)


def ref_intersect(p1, p2, q1, q2) -> bool:
    """Closed segments meet: solve p1 + s r = q1 + u s' for s, u in [0, 1] (no division, so it
    is exact on Fractions), with the parallel / collinear / zero-length cases spelled out."""
    r, s, qp = _sub(p2, p1), _sub(q2, q1), _sub(q1, p1)
    den = _crs(r, s)
    if den != 0:
        tn, un = _crs(qp, s), _crs(qp, r)
        if den < 0:
            den, tn, un = -den, -tn, -un
        return 0 <= tn <= den and 0 <= un <= den
    if r == (0, 0) and s == (0, 0):
        return p1 == q1
    if r == (0, 0):
        return _on_segment_ref(p1, q1, q2)
    if s == (0, 0):
        return _on_segment_ref(q1, p1, p2)
    if _crs(qp, r) != 0:
        return False  # parallel, distinct lines
    rr = _dot(r, r)
    t0 = _dot(qp, r)
    t1 = t0 + _dot(s, r)
    return min(t0, t1) <= rr and max(t0, t1) >= 0  # overlap of the projections, scaled by rr


def ref_intersect_exact(p1, p2, q1, q2) -> bool:
    f = [tuple(Fraction(float(c)) for c in v) for v in (p1, p2, q1, q2)]
    return ref_intersect(*f)


def slope_fn(points: np.ndarray) -> np.ndarray:
    """A smooth, non-trivial |grad| field: gradient magnitude of two Gaussian hills + tilt."""
    x, y = points[:, 0], points[:, 1]
    gx = np.full_like(x, 0.02)
    gy = np.full_like(y, 0.01)
    for cx, cy, h, w in ((6.0, 7.0, 1.0, 2.0), (14.0, 12.0, -0.6, 2.5)):
        e = h * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * w * w))
        gx += -e * (x - cx) / (w * w)
        gy += -e * (y - cy) / (w * w)
    return np.hypot(gx, gy)


def _belief_bump(cand: np.ndarray, centre, width_m: float, peak: float = 4.0) -> np.ndarray:
    return 0.2 + peak * np.exp(-((cand - np.asarray(centre)) ** 2).sum(axis=1) / (2 * width_m**2))


# --------------------------------------------------------------------------- candidates


def test_candidate_grid_square_default():
    c = candidate_grid((20.0, 20.0), 100)
    assert c.shape == (100, 2)
    odd = np.arange(1.0, 20.0, 2.0)
    assert sorted(set(c[:, 0])) == list(odd)
    assert sorted(set(c[:, 1])) == list(odd)
    assert len({tuple(v) for v in c}) == 100


@pytest.mark.parametrize(("n", "shape"), [(50, (8, 7)), (90, (10, 9)), (10, (4, 3)), (1, (1, 1))])
def test_candidate_grid_non_square_is_complete(n, shape):
    size = (30.0, 12.0)
    c = candidate_grid(size, n)
    nx, ny = shape
    assert c.shape == (nx * ny, 2) and nx * ny >= n
    xs, ys = np.unique(c[:, 0]), np.unique(c[:, 1])
    np.testing.assert_allclose(xs, (np.arange(nx) + 0.5) * size[0] / nx)
    np.testing.assert_allclose(ys, (np.arange(ny) + 0.5) * size[1] / ny)


# --------------------------------------------------------------------------- ellipse


def test_ellipse_samples_inside_and_cover_the_ellipse():
    rng = np.random.default_rng(1)
    robots = rng.uniform(0, 20, (3, 2))
    cands = np.vstack([rng.uniform(0, 20, (5, 2)), robots[0] + [0.05, 0.0]])  # + a short one
    disk = unit_disk_samples(rng, 4000)
    ratio = 0.5
    pts = ellipse_samples(robots, cands, disk, ratio)
    assert pts.shape == (3, 6, 4000, 2)
    _, major, a, b = ellipse_axes(robots, cands, ratio)
    for i in range(3):
        for j in range(6):
            f1, f2 = robots[i], cands[j]
            c = np.linalg.norm(f2 - f1) / 2
            # Foci exact: a^2 - b^2 = c^2; ratio as configured unless floored by the minimum.
            assert a[i, j] ** 2 - b[i, j] ** 2 == pytest.approx(c * c, abs=1e-9)
            if c / math.sqrt(1 - ratio**2) >= ELLIPSE_MIN_SEMI_MAJOR_M:
                assert b[i, j] / a[i, j] == pytest.approx(ratio)
                assert a[i, j] == pytest.approx(c / math.sqrt(1 - ratio**2))
            s = np.linalg.norm(pts[i, j] - f1, axis=1) + np.linalg.norm(pts[i, j] - f2, axis=1)
            assert s.max() <= 2 * a[i, j] + 1e-9
            assert s.max() >= 0.97 * 2 * a[i, j]  # reaches the boundary: not shrunk
            rel = pts[i, j] - (f1 + f2) / 2
            minor = np.array([-major[i, j, 1], major[i, j, 0]])
            assert np.abs(rel @ minor).max() >= 0.95 * b[i, j]  # full width used
            assert np.abs(rel @ major[i, j]).max() >= 0.95 * a[i, j]


def test_ellipse_degenerate_robot_on_candidate_is_disk():
    disk = unit_disk_samples(np.random.default_rng(2), 2000)
    p = np.array([[4.0, 5.0]])
    pts = ellipse_samples(p, p.copy(), disk, 0.5)
    r = np.linalg.norm(pts[0, 0] - p[0], axis=1)
    assert np.all(np.isfinite(pts))
    assert r.max() <= ELLIPSE_MIN_SEMI_MAJOR_M + 1e-12
    assert r.max() >= 0.95 * ELLIPSE_MIN_SEMI_MAJOR_M


def test_ellipse_ratio_validated():
    with pytest.raises(ValueError, match="ellipse_width_ratio"):
        ellipse_axes(np.zeros((1, 2)), np.ones((1, 2)), 1.0)


# --------------------------------------------------------------------------- scores


def _reference_scores(robots, kinds, cands, ucb, cfg, disk, weights_by_kind):
    """Loop over robots and candidates, evaluating the paper's Eq. 12-15 directly."""
    n_r, n_t = len(robots), len(cands)
    s_b = [[0.0] * n_t for _ in range(n_r)]
    s_t = [[0.0] * n_t for _ in range(n_r)]
    s_d = [[0.0] * n_t for _ in range(n_r)]
    tot = [[0.0] * n_t for _ in range(n_r)]
    rho = cfg.ellipse_width_ratio
    for i in range(n_r):
        w = weights_by_kind[kinds[i]]
        px, py = robots[i]
        for j in range(n_t):
            tx, ty = cands[j]
            dist = math.hypot(tx - px, ty - py)
            s_b[i][j] = float(ucb[j])
            s_d[i][j] = -dist / V_MAX[kinds[i]]
            if cfg.traversability and w.w_t > 0:
                c = dist / 2
                a = max(c / math.sqrt(1 - rho * rho), ELLIPSE_MIN_SEMI_MAJOR_M)
                b = math.sqrt(a * a - c * c)
                ux, uy = ((tx - px) / dist, (ty - py) / dist) if dist > 0 else (1.0, 0.0)
                slopes = []
                for du, dv in disk:
                    x = (px + tx) / 2 + a * du * ux - b * dv * uy
                    y = (py + ty) / 2 + a * du * uy + b * dv * ux
                    slopes.append(float(slope_fn(np.array([[x, y]]))[0]))
                s_t[i][j] = -statistics.fmean(slopes) - cfg.alpha_t * statistics.pstdev(slopes)
            w_t = w.w_t if cfg.traversability else 0.0
            tot[i][j] = w.w_b * s_b[i][j] + w_t * s_t[i][j] + w.w_d * s_d[i][j]
    return (np.array(m) for m in (s_b, s_t, s_d, tot))


@pytest.mark.parametrize("traversability", [True, False])
def test_score_terms_match_loop_reference(traversability):
    rng = np.random.default_rng(3)
    robots = rng.uniform(0, 20, (3, 2))
    kinds = ["biped", "quadrotor", "biped"]
    cands = np.vstack([rng.uniform(0, 20, (8, 2)), robots[2]])  # incl. a degenerate ellipse
    ucb = rng.uniform(0, 4, 9)
    cfg = replace(
        AssignmentConfig(),
        n_ellipse_samples=6,
        traversability=traversability,
        conflict_resolution=False,
        reach_m=0.0,
        biped=KindWeights(3.0, 2.0, 1.0),
    )
    calls = []

    def counting_slope(points):
        calls.append(len(points))
        return slope_fn(points)

    res = assign(
        AssignmentInputs(
            ["b0", "q0", "b1"], robots, kinds, cands, ucb, counting_slope, cfg, V_MAX,
        ),
        np.random.default_rng(11),
    )
    disk = unit_disk_samples(np.random.default_rng(11), 6)  # assign's one documented draw
    weights = {"biped": cfg.biped, "quadrotor": cfg.quadrotor}
    s_b, s_t, s_d, tot = _reference_scores(robots, kinds, cands, ucb, cfg, disk, weights)
    np.testing.assert_allclose(res.belief_scores, s_b, rtol=1e-12)
    np.testing.assert_allclose(res.traversability_scores, s_t, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.time_scores, s_d, rtol=1e-12)
    np.testing.assert_allclose(res.total_scores, tot, rtol=1e-9, atol=1e-12)
    # Only the two bipeds are sampled (quadrotor w_t = 0), in a single call; none when off.
    assert calls == ([2 * 9 * 6] if traversability else [])
    assert np.all(res.traversability_scores[1] == 0.0)
    if traversability:
        assert np.all(res.traversability_scores[[0, 2]] < 0.0)
    # Without consensus every robot takes its own argmax over the candidates farther than
    # reach_m (b1 stands on candidate 8, which it may not take); per-robot fields follow.
    far = np.linalg.norm(cands[None] - robots[:, None], axis=2) > cfg.reach_m
    assert far.sum() == 3 * 9 - 1
    best = np.argmax(np.where(far, tot, -np.inf), axis=1)
    assert list(res.target_index) == list(best)
    for i, rid in enumerate(res.robot_ids):
        j = int(best[i])
        one = res.for_robot(rid)
        assert one.target_index == j and one.target_xy == tuple(cands[j])
        assert one.total == pytest.approx(tot[i, j])
        assert (one.belief, one.time) == pytest.approx((s_b[i, j], s_d[i, j]))
        assert one.traversability == pytest.approx(s_t[i, j])


def test_weights_override_and_map_clipping():
    rng = np.random.default_rng(4)
    robots = np.array([[0.5, 0.5], [19.5, 0.3]])
    cands = candidate_grid((20.0, 20.0), 16)
    seen = []

    def recording_slope(points):
        seen.append(points.copy())
        return slope_fn(points)

    override = {"b1": KindWeights(0.0, 0.0, 1.0), "biped": KindWeights(1.0, 1.0, 0.0)}
    res = assign(
        AssignmentInputs(
            ["b0", "b1"], robots, ["biped", "biped"], cands, rng.uniform(0, 4, 16),
            recording_slope, AssignmentConfig(conflict_resolution=False), V_MAX,
            weights_override=override, map_cfg=MapConfig(size_m=(20.0, 20.0)),
        ),
        rng,
    )
    assert res.weights == (override["biped"], override["b1"])
    # b1 weighs only time: it takes the nearest eligible candidate.
    d = np.linalg.norm(cands - robots[1], axis=1)
    assert res.target_index[1] == int(np.argmin(d))
    pts = np.concatenate(seen)
    assert pts.min() >= 0.0 and pts.max() <= 20.0


def test_reach_radius_makes_near_candidates_ineligible():
    cands = candidate_grid((20.0, 20.0), 100)
    robots = np.array([[5.0, 5.0]])  # standing on a candidate with the highest belief
    ucb = _belief_bump(cands, (5.0, 5.0), 1.0)
    res = assign(
        AssignmentInputs(
            ["q0"], robots, ["quadrotor"], cands, ucb, slope_fn, AssignmentConfig(), V_MAX,
        ),
        np.random.default_rng(0),
    )
    assert not res.eligible[0, 22]  # the candidate at (5, 5)
    assert np.linalg.norm(res.target_xy[0] - robots[0]) > AssignmentConfig().reach_m


# --------------------------------------------------------------------------- segments


DEGENERATE_CASES = [
    # (p1, p2, q1, q2, expected, label)
    ((0, 0), (2, 2), (0, 2), (2, 0), True, "proper crossing"),
    ((0, 0), (2, 0), (2, 0), (3, 1), True, "shared endpoint"),
    ((0, 0), (2, 0), (0, 0), (2, 0), True, "identical"),
    ((0, 0), (3, 0), (1, 0), (5, 0), True, "collinear overlapping"),
    ((0, 0), (2, 0), (2, 0), (4, 0), True, "collinear touching at an end"),
    ((0, 0), (1, 0), (2, 0), (3, 0), False, "collinear disjoint"),
    ((0, 0), (0, 1), (0, 2), (0, 3), False, "collinear disjoint vertical"),
    ((0, 0), (2, 0), (0, 1), (2, 1), False, "parallel"),
    ((0, 0), (4, 0), (2, 0), (2, 3), True, "T-junction"),
    ((0, 0), (4, 0), (2, 1), (2, 3), False, "T almost (gap)"),
    ((1, 1), (1, 1), (0, 0), (2, 2), True, "point on segment"),
    ((1, 1), (1, 1), (0, 0), (2, 1), False, "point off segment"),
    ((3, 3), (3, 3), (0, 0), (2, 2), False, "point on the line, beyond the end"),
    ((1, 1), (1, 1), (1, 1), (1, 1), True, "equal points"),
    ((1, 1), (1, 1), (1, 2), (1, 2), False, "distinct points"),
    ((0, 0), (4, 4), (1, 1), (3, 3), True, "contained collinear"),
]


@pytest.mark.parametrize(("p1", "p2", "q1", "q2", "expected", "label"), DEGENERATE_CASES)
def test_segment_degenerate_cases(p1, p2, q1, q2, expected, label):
    assert ref_intersect_exact(p1, p2, q1, q2) is expected, label  # the reference itself
    for a, b, c, d in ((p1, p2, q1, q2), (p2, p1, q1, q2), (q1, q2, p1, p2), (q2, q1, p2, p1)):
        assert segments_intersect(a, b, c, d) is expected, label


def test_segment_intersection_exhaustive_small_grid_vs_exact():
    # Every segment pair on a 3 x 3 integer lattice: 6561 cases, dense in collinear, touching
    # and zero-length configurations; float products are exact here, so equality must be exact.
    pts = list(itertools.product(range(3), repeat=2))
    quads = np.array(list(itertools.product(pts, repeat=4)), dtype=float)  # (6561, 4, 2)
    got = segments_intersect_many(quads[:, 0], quads[:, 1], quads[:, 2], quads[:, 3])
    want = np.array([ref_intersect(*map(tuple, q.astype(int))) for q in quads])
    assert got.shape == want.shape
    assert np.array_equal(got, want)
    assert 0.2 < want.mean() < 0.9  # both outcomes well represented


def test_segment_intersection_random_floats_vs_exact():
    rng = np.random.default_rng(5)
    quads = rng.uniform(0, 20, (1500, 4, 2))
    got = segments_intersect_many(quads[:, 0], quads[:, 1], quads[:, 2], quads[:, 3])
    want = np.array([ref_intersect_exact(*q) for q in quads])
    assert np.array_equal(got, want)
    assert 0.05 < want.mean() < 0.95


# --------------------------------------------------------------------------- consensus


def _random_instance(rng, n_robots, n_cand, map_m=20.0):
    cands = candidate_grid((map_m, map_m), n_cand)
    robots = rng.uniform(0, map_m, (n_robots, 2))
    kinds = list(rng.choice(["biped", "quadrotor"], n_robots))
    # A concentrated belief makes robots bid on the same area, so conflicts are common.
    ucb = _belief_bump(cands, rng.uniform(0, map_m, 2), rng.uniform(2.0, 6.0))
    ucb = ucb + rng.uniform(0, 0.3, len(cands))
    ids = [f"r{k}" for k in range(n_robots)]
    return ids, robots, kinds, cands, ucb


def _final_conflicts_ref(robots, targets_xy):
    n = len(robots)
    return [
        (i, j)
        for i in range(n)
        for j in range(i + 1, n)
        if ref_intersect_exact(robots[i], targets_xy[i], robots[j], targets_xy[j])
    ]


def test_consensus_always_conflict_free_random_instances():
    rng = np.random.default_rng(6)
    n_with_conflicts = 0
    for trial in range(150):
        n_r = int(rng.integers(2, 7))
        ids, robots, kinds, cands, ucb = _random_instance(rng, n_r, 100)
        res = assign(
            AssignmentInputs(ids, robots, kinds, cands, ucb, slope_fn, AssignmentConfig(), V_MAX),
            rng,
        )
        n_with_conflicts += bool(res.conflicts)
        assert _final_conflicts_ref(robots, res.target_xy) == [], trial
        assert res.conflict_free and not res.hit_round_limit and res.unresolved == ()
        assert len(set(res.target_index.tolist())) == n_r
        assert np.all(res.eligible[np.arange(n_r), res.target_index])
        for c in res.conflicts:
            i, j = c.robot_indices
            s = res.total_scores
            assert c.score_after == pytest.approx(s[i, c.new_targets[0]] + s[j, c.new_targets[1]])
            assert c.new_targets != c.old_targets
        if not res.conflicts:
            assert list(res.target_index) == list(res.auction_target_index)
    assert n_with_conflicts >= 50  # the instances do exercise the consensus phase


def _exact_clash_matrix(p, q, cands):
    """(T, T): segment p -> cands[a] meets q -> cands[b], exactly. A filtered predicate: where
    every orientation is far from 0 (|cross| > 1e-9, whose float sign is then certain) the
    segments meet iff they cross properly; the others go to the rational test."""
    a = cands[:, None, :]
    b = cands[None, :, :]

    def orient(o, u, v):
        return (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (u[..., 1] - o[..., 1]) * (
            v[..., 0] - o[..., 0])

    d = [orient(p, a, q), orient(p, a, b), orient(q, b, p), orient(q, b, a)]
    d = [np.broadcast_to(x, (len(cands), len(cands))) for x in d]
    sure = np.all([np.abs(x) > 1e-9 for x in d], axis=0)
    out = (d[0] * d[1] < 0) & (d[2] * d[3] < 0)
    for ia, ib in zip(*np.nonzero(~sure), strict=True):
        out[ia, ib] = ref_intersect_exact(p, cands[ia], q, cands[ib])
    return out


def _brute_force(robots, cands, scores, fixed=None):
    """Best conflict-free target tuple by enumeration; `fixed` pins some robots' targets.

    Exact arithmetic matters here: in floats a shared endpoint can round to "just missed"."""
    n_r, n_t = scores.shape
    clash = {
        (i, j): _exact_clash_matrix(robots[i], robots[j], cands)
        for i in range(n_r)
        for j in range(i + 1, n_r)
    }
    # Every tuple at once on an (T,) * R grid (T^R <= 262k here): the value sum, masked by the
    # pairwise clashes and the pinned / ineligible choices; argmax = first best in product order.
    value = np.zeros((1,) * n_r)
    ok = np.ones((1,) * n_r, dtype=bool)
    for i in range(n_r):
        shape = [1] * n_r
        shape[i] = n_t
        allowed = np.isfinite(scores[i])
        if fixed and i in fixed:
            allowed = np.arange(n_t) == fixed[i]
        value = value + np.where(allowed, scores[i], 0.0).reshape(shape)
        ok = ok & allowed.reshape(shape)
    for (i, j), c in clash.items():
        shape = [1] * n_r
        shape[i], shape[j] = n_t, n_t
        ok = ok & ~c.reshape(shape)
    value = np.where(ok, value, -np.inf)
    flat = int(np.argmax(value))
    if not np.isfinite(value.flat[flat]):
        return -math.inf, None
    return float(value.flat[flat]), tuple(int(v) for v in np.unravel_index(flat, value.shape))


def _gap_study(n_robots, n_cand, n_trials, seed, budget=None):
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n_trials):
        ids, robots, kinds, cands, ucb = _random_instance(rng, n_robots, n_cand, map_m=12.0)
        res = assign(
            AssignmentInputs(
                ids, robots, kinds, cands, ucb, slope_fn, AssignmentConfig(), V_MAX, budget=budget,
            ),
            rng,
        )
        scores = np.where(res.eligible, res.total_scores, -np.inf)
        bf, _ = _brute_force(robots, cands, scores)
        cons = float(res.total.sum())
        upper = float(scores.max(axis=1).sum())  # each robot's own best: the auction's bid
        spread = float(sum(np.ptp(scores[i][np.isfinite(scores[i])]) for i in range(n_robots)))
        rows.append((res, robots, cands, scores, bf, cons, upper, spread))
    return rows


def test_consensus_two_robots_equals_brute_force():
    # With two robots the pair search IS the enumeration of all conflict-free pairs: exact.
    rows = _gap_study(2, 16, 60, seed=7)
    assert sum(bool(r[0].conflicts) for r in rows) >= 10
    for _res, _, _, _, bf, cons, upper, _ in rows:
        assert cons == pytest.approx(bf, abs=1e-9)
        assert bf <= upper + 1e-9


def test_consensus_three_robots_vs_brute_force():
    rows = _gap_study(3, 9, 30, seed=8) + _gap_study(3, 16, 30, seed=9)
    gaps, single = [], 0
    for res, robots, cands, scores, bf, cons, upper, spread in rows:
        # conflict-free => never above the best conflict-free tuple; which is below the bids.
        assert cons <= bf + 1e-9 <= upper + 2e-9
        if not res.conflicts:
            assert cons == pytest.approx(upper)  # auction already conflict-free: optimal
        auction_hits = conflict_matrix(robots, cands[res.auction_target_index])
        pairs = list(zip(*np.nonzero(np.triu(auction_hits)), strict=True))
        if len(pairs) == 1 and not any(c.relaxed for c in res.conflicts):
            # One conflicting pair, the third robot untouched: the consensus result is the best
            # conflict-free assignment reachable by changing only that pair.
            ((i, j),) = pairs
            k = ({0, 1, 2} - {int(i), int(j)}).pop()
            restricted, _ = _brute_force(
                robots, cands, scores, fixed={k: int(res.auction_target_index[k])}
            )
            assert cons == pytest.approx(restricted, abs=1e-9)
            single += 1
        gaps.append((bf - cons) / spread)
    gaps = np.array(gaps)
    assert single >= 5
    # Gap to brute force as a fraction of the robots' summed score range. Observed over 300
    # instances (other seeds): 85-88 % optimal, mean 0.5-0.7 %, max 15 %; these 60: mean 1.1 %,
    # max 21 %. The losses come from resolving several conflicting pairs one after another.
    assert np.mean(gaps <= 1e-12) >= 0.7
    assert gaps.mean() <= 0.03 and gaps.max() <= 0.3


def test_belief_in_one_corner_spreads_robots_only_with_consensus():
    cands = candidate_grid((20.0, 20.0), 100)
    corner = np.array([19.0, 19.0])
    ucb = _belief_bump(cands, corner, 2.5)
    robots = np.array([[8.0, 8.5], [9.5, 7.0], [7.0, 10.0], [10.0, 10.2]])
    ids = ["q0", "q1", "q2", "q3"]
    kinds = ["quadrotor"] * 4
    near_corner = lambda xy: np.linalg.norm(xy - corner, axis=1) <= 3.0  # noqa: E731
    on = assign(
        AssignmentInputs(ids, robots, kinds, cands, ucb, slope_fn, AssignmentConfig(), V_MAX),
        np.random.default_rng(0),
    )
    off = assign(
        AssignmentInputs(
            ids, robots, kinds, cands, ucb, slope_fn, AssignmentConfig(conflict_resolution=False),
            V_MAX,
        ),
        np.random.default_rng(0),
    )
    assert np.all(off.target_xy == corner)  # all pile onto the belief peak
    assert not off.conflict_free and len(off.unresolved) == 6
    assert len(set(on.target_index.tolist())) == 4 and on.conflict_free
    assert not np.all(near_corner(on.target_xy))
    # A mixed team near the corner also ends on distinct, non-crossing targets.
    mixed = assign(
        AssignmentInputs(
            ids, np.array([[15.2, 16.4], [16.3, 14.6], [14.0, 14.0], [13.0, 15.5]]),
            ["biped", "biped", "quadrotor", "quadrotor"], cands, ucb, slope_fn, AssignmentConfig(),
            V_MAX,
        ),
        np.random.default_rng(0),
    )
    assert len(set(mixed.target_index.tolist())) == 4 and mixed.conflict_free


# --------------------------------------------------------------------------- edge cases


def test_no_robot_and_single_robot():
    cands = candidate_grid((20.0, 20.0), 16)
    ucb = np.linspace(0, 1, 16)
    empty = assign(
        AssignmentInputs(
            [], np.zeros((0, 2)), [], cands, ucb, slope_fn, AssignmentConfig(), V_MAX,
        ),
        np.random.default_rng(0),
    )
    assert empty.target_index.shape == (0,) and empty.total_scores.shape == (0, 16)
    assert empty.conflict_free and empty.rounds_used == 0
    one = assign(
        AssignmentInputs(
            ["b0"], np.array([[3.0, 3.0]]), ["biped"], cands, ucb, slope_fn, AssignmentConfig(),
            V_MAX,
        ),
        np.random.default_rng(0),
    )
    assert one.target_index[0] == int(np.argmax(one.total_scores[0]))


def test_robots_on_the_same_spot_are_reported_unresolved():
    # Their segments always share the start point, so no conflict-free pair exists.
    cands = candidate_grid((20.0, 20.0), 16)
    robots = np.array([[4.0, 4.0], [4.0, 4.0], [12.0, 3.0]])
    res = assign(
        AssignmentInputs(
            ["a", "b", "c"], robots, ["quadrotor"] * 3, cands, np.ones(16), slope_fn,
            AssignmentConfig(), V_MAX,
        ),
        np.random.default_rng(0),
    )
    assert ("a", "b") in res.unresolved and not res.conflict_free
    assert not res.hit_round_limit


def test_round_limit_is_reported():
    cands = candidate_grid((20.0, 20.0), 100)
    ucb = _belief_bump(cands, (19.0, 19.0), 2.5)
    robots = np.array([[8.0, 8.5], [9.5, 7.0], [7.0, 10.0]])
    res = assign(
        AssignmentInputs(
            ["a", "b", "c"], robots, ["quadrotor"] * 3, cands, ucb, slope_fn,
            AssignmentConfig(max_rounds=0), V_MAX,
        ),
        np.random.default_rng(0),
    )
    assert res.hit_round_limit and res.rounds_used == 0 and res.conflicts == ()
    assert list(res.target_index) == list(res.auction_target_index)
    ok = assign(
        AssignmentInputs(
            ["a", "b", "c"], robots, ["quadrotor"] * 3, cands, ucb, slope_fn, AssignmentConfig(),
            V_MAX,
        ),
        np.random.default_rng(0),
    )
    assert not ok.hit_round_limit and ok.conflict_free and ok.rounds_used >= 1


def test_same_seed_same_result_and_bad_input():
    rng_a, rng_b = np.random.default_rng(12), np.random.default_rng(12)
    ids, robots, kinds, cands, ucb = _random_instance(np.random.default_rng(1), 4, 100)
    a = assign(
        AssignmentInputs(ids, robots, kinds, cands, ucb, slope_fn, AssignmentConfig(), V_MAX),
        rng_a,
    )
    b = assign(
        AssignmentInputs(ids, robots, kinds, cands, ucb, slope_fn, AssignmentConfig(), V_MAX),
        rng_b,
    )
    assert np.array_equal(a.target_index, b.target_index)
    assert np.array_equal(a.total_scores, b.total_scores)
    with pytest.raises(ValueError, match="unknown kind"):
        assign(
            AssignmentInputs(
                ["x"], np.zeros((1, 2)), ["rover"], cands, ucb, slope_fn, AssignmentConfig(),
                {"rover": 1.0},
            ),
            rng_a,
        )
    with pytest.raises(ValueError, match="belief_ucb"):
        assign(
            AssignmentInputs(
                ["x"], np.zeros((1, 2)), ["biped"], cands, ucb[:5], slope_fn, AssignmentConfig(),
                V_MAX,
            ),
            rng_a,
        )


def test_a_kept_target_is_never_moved_and_the_others_plan_around_it():
    cands = candidate_grid((20.0, 20.0), 100)
    ucb = _belief_bump(cands, (19.0, 19.0), 2.5)
    robots = np.array([[8.0, 8.5], [9.5, 7.0], [7.0, 10.0]])
    free = assign(
        AssignmentInputs(
            ["a", "b", "c"], robots, ["quadrotor"] * 3, cands, ucb, slope_fn, AssignmentConfig(),
            V_MAX,
        ),
        np.random.default_rng(0),
    )
    # keep "a" on the target "b" was given: without the constraint they would now clash
    kept = int(free.target_index[1])
    res = assign(
        AssignmentInputs(
            ["a", "b", "c"], robots, ["quadrotor"] * 3, cands, ucb, slope_fn, AssignmentConfig(),
            V_MAX, keep={"a": kept},
        ),
        np.random.default_rng(0),
    )
    assert res.target_index[0] == kept
    assert res.conflict_free
    assert not conflict_matrix(robots, cands[res.target_index]).any()
    assert res.target_index[1] != kept


# =========================================================================== bounded work
# The bounded assignment against today's algorithm (tests/auction_reference.py, a
# frozen copy of the module before the change) and against brute force.

EVERYTHING = AssignmentBudget(
    full_below=0, reach_periods=1e6, n_far=10**6, far_pool=None, pair_k_max=10**6
)
"""The bounded code path, made to score every candidate and search pairs uncapped."""


def _assert_same(a, b, rng_a, rng_b):
    """Same targets, same scores (bit for bit), same conflicts, same rng consumption."""
    assert np.array_equal(a.target_index, b.target_index)
    assert np.array_equal(a.auction_target_index, b.auction_target_index)
    for name in ("total_scores", "belief_scores", "traversability_scores", "time_scores",
                 "eligible", "total", "belief", "traversability", "time", "target_xy"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert [dataclasses.astuple(c) for c in a.conflicts] == [
        dataclasses.astuple(c) for c in b.conflicts
    ]
    assert (a.unresolved, a.rounds_used, a.hit_round_limit, a.conflict_free) == (
        b.unresolved, b.rounds_used, b.hit_round_limit, b.conflict_free
    )
    assert a.weights == b.weights
    assert rng_a.bit_generator.state == rng_b.bit_generator.state


def _small_case(rng, n_cand=None, n_robots=None, paper=False):
    """A random call as the mission makes it, dense in the cases that stress the consensus:
    bunched teams, ties (flat belief, integer positions on the candidate grid's lines), kept
    targets, ablations, round limits."""
    n_t = n_cand or int(rng.choice([16, 56, 100, 196, 400]))
    cand = candidate_grid((20.0, 20.0), n_t)
    n_r = n_robots or int(rng.integers(1, 7))
    if rng.random() < 0.5:
        robots = rng.uniform(3, 17, 2) + rng.uniform(-2, 2, (n_r, 2))
    else:
        robots = rng.uniform(0, 20, (n_r, 2))
    if rng.random() < 0.2:
        robots = np.round(robots)
    kinds = ["biped", "biped", "quadrotor", "quadrotor"] if paper else list(
        rng.choice(["biped", "quadrotor"], n_r))
    ucb = _belief_bump(cand, rng.uniform(0, 20, 2), rng.uniform(1, 6)) + rng.uniform(
        0, 0.3, len(cand))
    if rng.random() < 0.1:
        ucb = np.ones(len(cand))
    cfg = AssignmentConfig(
        conflict_resolution=paper or bool(rng.random() < 0.85),
        traversability=paper or bool(rng.random() < 0.85),
        max_rounds=20 if paper else int(rng.choice([0, 1, 20, 20])),
    )
    ids = [f"r{k}" for k in range(n_r)]
    keep = {ids[k]: int(rng.integers(len(cand))) for k in range(n_r) if rng.random() < 0.25}
    map_cfg = MapConfig() if paper or rng.random() < 0.5 else None
    return dict(robot_ids=ids, robot_xy=robots, robot_kinds=kinds, candidates=cand,
                belief_ucb=ucb, slope_magnitude=slope_fn, cfg=cfg, v_max_by_kind=V_MAX,
                map_cfg=map_cfg, keep=keep)


@pytest.mark.parametrize("seed", range(4))
def test_small_cases_identical_to_todays_algorithm(seed):
    # T <= 400 (default budget: full mode): identical to the frozen copy in every output, with
    # the UCB as an array or as a callable (then asked once, for all T).
    rng = np.random.default_rng(100 + seed)
    modes = set()
    for _ in range(100):
        case = _small_case(rng)
        s = int(rng.integers(1 << 30))
        rng_a, rng_b = np.random.default_rng(s), np.random.default_rng(s)
        a = today.assign(**case, rng=rng_a)
        if rng.random() < 0.5:
            ucb, asked = case["belief_ucb"], []
            case["belief_ucb"] = lambda idx, ucb=ucb, asked=asked: (asked.append(idx), ucb[idx])[1]
            b = assign(AssignmentInputs(**case), rng_b)
            assert len(asked) == 1 and np.array_equal(asked[0], np.arange(len(ucb)))
        else:
            b = assign(AssignmentInputs(**case), rng_b)
        _assert_same(a, b, rng_a, rng_b)
        assert b.work.mode == "full" and bool(b.scored.all())
        modes.add(bool(a.conflicts))
    assert modes == {True, False}


def test_paper_default_identical_to_todays_algorithm():
    # paper_default: T = 100, 2 bipeds + 2 quadrotors, map clipping, kept targets.
    rng = np.random.default_rng(7)
    with_conflicts = 0
    for _ in range(200):
        case = _small_case(rng, n_cand=100, n_robots=4, paper=True)
        rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
        a = today.assign(**case, rng=rng_a)
        b = assign(AssignmentInputs(**case), rng_b)
        _assert_same(a, b, rng_a, rng_b)
        with_conflicts += bool(a.conflicts)
    assert with_conflicts >= 40


def test_bounded_path_scoring_everything_is_todays_algorithm():
    # The bounded code path (per-robot candidate sets, capped pair search) with sets and K
    # covering all T reproduces today's algorithm bit for bit: same arithmetic per candidate.
    rng = np.random.default_rng(8)
    for _ in range(60):
        case = _small_case(rng)
        rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
        a = today.assign(**case, rng=rng_a)
        b = assign(AssignmentInputs(**case, budget=EVERYTHING), rng_b)
        assert b.work.mode == "bounded"
        _assert_same(a, b, rng_a, rng_b)


def test_consensus_top_k_equals_full_pair_search_with_ties():
    # Integer scores make exact ties common; pair_k = 1 doubles K many times. The certified
    # top-K search must return exactly the T x T argmax (same tie-breaking: smallest (a, b)).
    rng = np.random.default_rng(9)
    resolved = 0
    for _ in range(300):
        n_t = int(rng.choice([9, 16, 36]))
        cand = candidate_grid((6.0, 6.0), n_t)
        n_r = int(rng.integers(2, 7))
        robots = rng.integers(0, 7, (n_r, 2)).astype(float) if rng.random() < 0.5 else (
            rng.uniform(0, 6, (n_r, 2)))
        scores = rng.integers(-3, 3, (n_r, n_t)).astype(float)
        scores[rng.random((n_r, n_t)) < 0.15] = -np.inf
        scores[np.arange(n_r), rng.integers(0, n_t, n_r)] = 5.0  # every robot has a bid
        targets = np.argmax(scores, axis=1)
        ids = [str(k) for k in range(n_r)]
        a = today.consensus(robots, cand, scores, targets, 20, ids)
        b = consensus(robots, cand, scores, targets, 20, ids, pair_k=1)
        assert np.array_equal(a[0], b[0])
        assert [dataclasses.astuple(c) for c in a[1]] == [dataclasses.astuple(c) for c in b[1]]
        assert a[2:] == b[2:]
        resolved += len(a[1])
    assert resolved >= 200


def test_conflicting_pairs_is_the_upper_triangle_of_the_conflict_matrix():
    rng = np.random.default_rng(10)
    pruned = 0
    for trial in range(400):
        n = int(rng.integers(0, 14))
        if trial % 2:  # integer lattice: shared endpoints, collinear, zero-length segments
            p = rng.integers(0, 4, (n, 2)).astype(float)
            t = rng.integers(0, 4, (n, 2)).astype(float)
        else:
            p = rng.uniform(0, 40, (n, 2))
            t = p + rng.normal(0, 4, (n, 2))
        want = [(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(conflict_matrix(p, t))),
                                                  strict=True)] if n else []
        tests = [0]
        assert conflicting_pairs(p, t, tests) == want
        assert tests[0] <= n * (n - 1) // 2
        pruned += tests[0] < n * (n - 1) // 2
    assert pruned >= 150  # the sweep does skip pairs whose boxes are apart


@pytest.mark.parametrize(("size", "n"), [((20.0, 20.0), 100), ((30.0, 12.0), 50),
                                         ((100.0, 100.0), 2500), ((5.0, 40.0), 7)])
def test_grid_index_matches_a_distance_scan(size, n):
    cand = candidate_grid(size, n)
    grid = GridIndex.of(cand)
    assert grid is not None
    rng = np.random.default_rng(11)
    for _ in range(200):
        xy = rng.uniform(-5, max(size) + 5, 2)
        r = float(rng.uniform(0, max(size) / 2))
        want = np.flatnonzero(np.linalg.norm(cand - xy, axis=1) <= r)
        assert np.array_equal(np.sort(grid.within(xy, r)), want)
    for max_points in (1, 10, 30, len(cand)):
        pool = grid.pool(max_points)
        assert 1 <= len(pool) <= max_points and len(set(pool.tolist())) == len(pool)
        assert len(pool) == len(cand) or max_points < len(cand)
    shuffled = cand[np.random.default_rng(0).permutation(len(cand))]
    assert len(cand) < 3 or GridIndex.of(shuffled) is None


def _two_robot_brute_force(robots, cand, bid):
    """max over all (a, b) of bid_0[a] + bid_1[b] with non-intersecting segments."""
    clash = today.segments_intersect_many(robots[0], cand[:, None], robots[1], cand[None, :])
    value = np.where(clash, -np.inf, bid[0][:, None] + bid[1][None, :])
    return float(value.max())


def test_bounded_two_robots_on_400_candidates_vs_brute_force():
    # T = 400 on a 40 m map, bounded mode forced. With every candidate scored and K >= T the
    # answer is the brute-force optimum exactly; with the default sets and K capped at 2 it is
    # within a small fraction of the summed score range.
    rng = np.random.default_rng(12)
    cand = candidate_grid((40.0, 40.0), 400)
    small_k = AssignmentBudget(full_below=0, pair_k=2, pair_k_max=2)
    gaps, conflicts = [], 0
    for _ in range(60):
        home = rng.uniform(5, 35, 2)
        robots = home + rng.uniform(-3, 3, (2, 2))
        kinds = list(rng.choice(["biped", "quadrotor"], 2))
        ucb = _belief_bump(cand, home + rng.uniform(-6, 6, 2), rng.uniform(1, 3)) + rng.uniform(
            0, 0.3, 400)
        args = (["a", "b"], robots, kinds, cand, ucb, slope_fn, AssignmentConfig(), V_MAX)
        full = assign(AssignmentInputs(*args, budget=EVERYTHING), np.random.default_rng(0))
        bid = np.where(full.eligible, full.total_scores, -np.inf)
        best = _two_robot_brute_force(robots, cand, bid)
        assert float(full.total.sum()) == pytest.approx(best, abs=1e-9)
        conflicts += bool(full.conflicts)
        bounded = assign(AssignmentInputs(*args, budget=small_k), np.random.default_rng(0))
        assert bounded.work.mode == "bounded" and bounded.conflict_free
        exact = float(full.total_scores[[0, 1], bounded.target_index].sum())
        spread = float(np.ptp(full.total_scores, axis=1).sum())
        gaps.append((best - exact) / spread)
    gaps = np.array(gaps)
    assert conflicts >= 20
    # Observed (this seed and 3 others, 240 cases): 97-100 % optimal, largest loss 3.2 % of
    # the score range; 0-2 capped searches per 60. The default K (16 .. 64) was optimal in all.
    assert np.all(gaps >= -1e-12)
    assert np.mean(gaps <= 1e-12) >= 0.9 and gaps.max() <= 0.05


def test_bounded_many_robots_on_400_candidates_vs_todays_algorithm():
    # 3-8 robots, T = 400, bounded mode forced with the default sets and K: the answer is
    # conflict-free and mostly identical to today's full algorithm (itself not optimal).
    rng = np.random.default_rng(13)
    cand = candidate_grid((40.0, 40.0), 400)
    bounded_budget = AssignmentBudget(full_below=0)
    same, gaps = 0, []
    n_cases = 40
    for _ in range(n_cases):
        n_r = int(rng.integers(3, 9))
        home = rng.uniform(6, 34, 2)
        robots = home + rng.uniform(-4, 4, (n_r, 2))
        kinds = list(rng.choice(["biped", "quadrotor"], n_r))
        ucb = _belief_bump(cand, home + rng.uniform(-8, 8, 2), rng.uniform(1, 3)) + rng.uniform(
            0, 0.3, 400)
        ids = [f"r{k}" for k in range(n_r)]
        args = (ids, robots, kinds, cand, ucb, slope_fn, AssignmentConfig(), V_MAX)
        ref = today.assign(*args, np.random.default_rng(0), map_cfg=MapConfig((40.0, 40.0)))
        res = assign(
            AssignmentInputs(*args, map_cfg=MapConfig((40.0, 40.0)), budget=bounded_budget),
            np.random.default_rng(0),
        )
        assert res.conflict_free == ref.conflict_free
        assert _final_conflicts_ref(robots, res.target_xy) == [] or not ref.conflict_free
        # scored where a score is shown; bids only on scored candidates
        assert np.all(np.isnan(res.total_scores) == ~res.scored)
        assert not np.any(res.eligible & ~res.scored)
        np.testing.assert_array_equal(res.total_scores[res.scored], ref.total_scores[res.scored])
        same += bool(np.array_equal(res.target_index, ref.target_index))
        exact = float(ref.total_scores[np.arange(n_r), res.target_index].sum())
        spread = float(np.ptp(ref.total_scores, axis=1).sum())
        gaps.append((float(ref.total.sum()) - exact) / spread)
    # Observed (this seed and 2 others): 120 / 120 identical.
    assert same >= 0.9 * n_cases
    assert max(abs(g) for g in gaps) <= 0.05


def test_work_per_robot_is_flat_as_the_map_grows():
    # Same team and 2 m candidate spacing on 40 ... 140 m maps (T = 400 ... 4900): candidates
    # scored per robot, slope look-ups and UCB evaluations do not grow with T.
    figures = {}
    for size in (40.0, 60.0, 100.0, 140.0):
        n_t = int(round(100 * (size / 20) ** 2))
        cand = candidate_grid((size, size), n_t)
        rng = np.random.default_rng(14)
        robots = rng.uniform(0, size, (12, 2))
        kinds = ["biped"] * 6 + ["quadrotor"] * 6
        asked = []
        ucb = _belief_bump(cand, rng.uniform(0, size, 2), 5.0)

        def ucb_fn(idx, ucb=ucb, asked=asked):
            asked.append(len(idx))
            return ucb[idx]

        res = assign(
            AssignmentInputs(
                [f"r{k}" for k in range(12)], robots, kinds, cand, ucb_fn, slope_fn,
                AssignmentConfig(), V_MAX, map_cfg=MapConfig((size, size)),
                budget=AssignmentBudget(full_below=0),
            ),
            np.random.default_rng(0),
        )
        w = res.work
        assert len(asked) == 1 and asked[0] == w.ucb_points == int(np.any(res.scored, axis=0).sum())
        assert w.slope_points == sum(w.scored_per_robot[:6]) * AssignmentConfig().n_ellipse_samples
        figures[size] = (max(w.scored_per_robot[:6]), max(w.scored_per_robot[6:]), w.ucb_points)
    biped, quad, ucb_points = zip(*figures.values(), strict=True)
    # biped: <= 2 m-grid disk of 4.8 m (~22) + 32 far + kept; quadrotor: 18 m disk (~260) + pool
    assert max(biped) <= 60 and max(quad) <= 260 + 400
    assert max(biped[1:]) <= min(biped[1:]) + 5  # flat once the map is larger than the reach
    assert max(ucb_points) <= 12 * 260 + 400 and ucb_points[-1] < 0.5 * 4900


def test_bounded_keep_and_callable_checks():
    cand = candidate_grid((60.0, 60.0), 900)
    robots = np.array([[10.0, 10.0], [11.0, 10.5], [50.0, 50.0]])
    ucb = _belief_bump(cand, (12.0, 12.0), 2.0)
    far = int(np.argmin(np.linalg.norm(cand - [45.0, 5.0], axis=1)))  # kept, far from a
    res = assign(
        AssignmentInputs(
            ["a", "b", "c"], robots, ["biped", "biped", "quadrotor"], cand, ucb, slope_fn,
            AssignmentConfig(), V_MAX, keep={"a": far},
        ),
        np.random.default_rng(0),
    )
    assert res.work.mode == "bounded"
    assert res.target_index[0] == far and res.scored[0, far] and res.conflict_free
    assert res.eligible[0].sum() == 1
    with pytest.raises(ValueError, match="belief_ucb returned shape"):
        assign(
            AssignmentInputs(
                ["a"], robots[:1], ["biped"], cand, lambda idx: np.zeros(3), slope_fn,
                AssignmentConfig(), V_MAX,
            ),
            np.random.default_rng(0),
        )
    with pytest.raises(ValueError, match="keep names robot 'z'"):
        assign(
            AssignmentInputs(
                ["a"], robots[:1], ["biped"], cand, ucb, slope_fn, AssignmentConfig(), V_MAX,
                keep={"z": 3},
            ),
            np.random.default_rng(0),
        )
    with pytest.raises(ValueError, match="AssignmentBudget.pair_k"):
        AssignmentBudget(pair_k=0)
    with pytest.raises(ValueError, match="AssignmentBudget.far_pool"):
        AssignmentBudget(far_pool=0)


def test_bounded_three_robots_small_k_vs_brute_force():
    # 3 robots, T = 36 / 64, bounded mode with K capped at 2: against the best conflict-free
    # triple by enumeration. The consensus is greedy pair by pair, so neither it nor today's
    # algorithm is optimal; the small K must not make it much worse than the paper's own gap.
    budget = AssignmentBudget(full_below=0, pair_k=2, pair_k_max=2)
    rows = _gap_study(3, 36, 25, seed=15, budget=budget) + _gap_study(3, 64, 15, seed=16,
                                                                       budget=budget)
    gaps = []
    for res, _robots, _cands, _scores, bf, cons, upper, spread in rows:
        assert res.work.mode == "bounded" and res.conflict_free
        assert cons <= bf + 1e-9 <= upper + 2e-9
        gaps.append((bf - cons) / spread)
    gaps = np.array(gaps)
    # Observed: 92.5 % optimal, mean 0.1 %, max 2.3 % of the summed score range -- the same
    # answers as with K uncapped (no search needed more than K = 2 here).
    assert np.mean(gaps <= 1e-12) >= 0.7
    assert gaps.mean() <= 0.03 and gaps.max() <= 0.3


def test_filtered_exact_clash_matrix_equals_the_rational_test():
    rng = np.random.default_rng(17)
    cands = candidate_grid((12.0, 12.0), 16)
    for p, q in [(rng.uniform(0, 12, 2), rng.uniform(0, 12, 2)) for _ in range(6)] + [
        (cands[3], cands[9]), (np.array([1.0, 5.0]), np.array([1.0, 9.0]))  # on grid lines
    ]:
        want = np.array([[ref_intersect_exact(p, a, q, b) for b in cands] for a in cands])
        assert np.array_equal(_exact_clash_matrix(p, q, cands), want)


# ------------------------------------------------------------------- the consensus rule (#27)


def _kept_pair_case(rng, rule):
    """Two robots, the first not due: it keeps a target the second one also bids on (a
    same-target conflict) or whose segment the second's bid crosses."""
    ids, robots, kinds, cands, ucb = _random_instance(rng, 2, 36, map_m=12.0)
    cfg = replace(AssignmentConfig(), consensus=rule)
    free = assign(AssignmentInputs(ids, robots, kinds, cands, ucb, slope_fn, cfg, V_MAX),
                  np.random.default_rng(0))
    kept = int(free.target_index[1]) if rng.random() < 0.5 else int(rng.integers(len(cands)))
    inputs = AssignmentInputs(ids, robots, kinds, cands, ucb, slope_fn, cfg, V_MAX,
                              keep={ids[0]: kept})
    return inputs, robots, cands, kept


@pytest.mark.parametrize("rule", ["paper", "due_only"])
def test_consensus_rule_matches_brute_force_on_a_kept_pair(rule):
    # paper (Sec. V-A2): both robots of the conflicting pair are re-optimized over all T x T
    # target pairs, the one that was not due included; due_only: it keeps its target and only
    # the due robot moves. Both against enumeration in exact arithmetic.
    rng = np.random.default_rng(27)
    checked = moved = 0
    for _ in range(400):
        inputs, robots, cands, kept = _kept_pair_case(rng, rule)
        res = assign(inputs, np.random.default_rng(1))
        if not res.bid_conflicts:
            assert res.target_index[0] == kept
            continue
        checked += 1
        far = np.linalg.norm(cands[None] - robots[:, None], axis=2) > inputs.cfg.reach_m
        far[0, kept] = True  # the kept target stays a choice (the planner re-targets a robot
        # that comes within reach_m of its target, so there it never is within reach)
        scores = np.where(far, res.total_scores, -np.inf)
        fixed = {0: kept} if rule == "due_only" else None
        best, pair = _brute_force(robots, cands, scores, fixed)
        if pair is None:
            continue
        got = float(res.total_scores[0, res.target_index[0]]
                    + res.total_scores[1, res.target_index[1]])
        assert got == pytest.approx(best, rel=1e-12, abs=1e-12)
        assert res.conflict_free
        moved += int(res.target_index[0] != kept)
        counts = res.conflict_counts()
        assert counts.same_target + counts.crossing == 1 and counts.resolved >= 1
        same = res.auction_target_index[0] == res.auction_target_index[1]
        assert counts.same_target == int(same)
    assert checked >= 40
    if rule == "paper":
        assert moved > 0  # the robot that was not due is re-assigned in some conflicts
    else:
        assert moved == 0


def test_conflict_counts_are_those_of_the_bids_with_the_consensus_off():
    rng = np.random.default_rng(5)
    seen = 0
    for _ in range(200):
        ids, robots, kinds, cands, ucb = _random_instance(rng, 4, 49, map_m=12.0)
        on = assign(AssignmentInputs(ids, robots, kinds, cands, ucb, slope_fn,
                                     AssignmentConfig(), V_MAX), np.random.default_rng(2))
        off = assign(AssignmentInputs(ids, robots, kinds, cands, ucb, slope_fn,
                                      replace(AssignmentConfig(), conflict_resolution=False),
                                      V_MAX), np.random.default_rng(2))
        ref = _final_conflicts_ref(robots, cands[off.auction_target_index])
        a, b = on.conflict_counts(), off.conflict_counts()
        assert a.same_target + a.crossing == b.same_target + b.crossing == len(ref)
        assert (a.same_target, a.crossing) == (b.same_target, b.crossing)
        same = sum(off.auction_target_index[i] == off.auction_target_index[j] for i, j in ref)
        assert b.same_target == same
        assert (b.resolved, b.rounds) == (0, 0)
        assert a.resolved == len(on.conflicts) and a.rounds == on.rounds_used
        seen += bool(ref)
    assert seen >= 20
