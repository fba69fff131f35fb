"""The baseline search and motion policies (`sar_viz.planner.policies.baselines`): each runs a
mission on every bundled scenario, each matches an independent computation of what it claims
to do, and a policy that fails leaves the mission going (a `policy_error` event, targets kept).
The non-interference test over every search policy is in test_roles.py."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import sar_viz
from sar_viz.config import AssignmentConfig, KindWeights, Scenario
from sar_viz.kinds import profile
from sar_viz.kinds.dynamics import quad_dynamics
from sar_viz.mission import Mission
from sar_viz.planner import auction
from sar_viz.planner.policies import registry
from sar_viz.planner.policies.baselines.direct import DirectMotion
from sar_viz.planner.policies.baselines.frontier import DISTANCE_EPS_M, FrontierSearch
from sar_viz.planner.policies.baselines.greedy import GreedySearch
from sar_viz.planner.policies.baselines.hungarian import HungarianSearch, one_to_one
from sar_viz.planner.policies.baselines.lawnmower import (
    LawnmowerSearch,
    cut_axis,
    split_strips,
)
from sar_viz.planner.policies.baselines.random_search import RandomSearch
from sar_viz.planner.policies.protocol import (
    MotionRequest,
    PolicySetup,
    SearchContext,
    Searcher,
    SearchOutcome,
    SearchTarget,
    knowable_scenario,
)
from sar_viz.record import SetPolicy
from sar_viz.scenario import load_scenario

BUNDLED = sorted(p.stem for p in (Path(sar_viz.__file__).parent / "scenarios").glob("*.toml"))
SEARCH = tuple(p.name for p in registry.policies("search") if p.builtin)
MOTION = tuple(p.name for p in registry.policies("motion") if p.builtin)


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario("paper_default")


# -- contexts a policy can be handed without a mission -----------------------------------------
class BumpBelief:
    """A belief UCB of a few Gaussian bumps (what `BeliefMap.ucb` returns, in closed form)."""

    def __init__(self, centres, widths, floor=0.0):
        self.centres, self.widths, self.floor = np.asarray(centres, float), widths, floor

    def ucb(self, xy, alpha_b):
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        out = np.full(len(p), self.floor)
        for c, w in zip(self.centres, self.widths, strict=True):
            out += np.exp(-np.sum((p - c) ** 2, axis=1) / (2 * w**2))
        return out * (1.0 + 0.1 * alpha_b)


class HillTerrain:
    """One Gaussian hill: slopes for S_t, gradients and elevations."""

    def __init__(self, centre=(8.0, 12.0), height=1.0, width=2.5):
        self.c, self.h, self.w = np.asarray(centre, float), height, width

    def elevation_mean(self, xy):
        p = np.asarray(xy, float).reshape(-1, 2)
        return self.h * np.exp(-np.sum((p - self.c) ** 2, axis=1) / (2 * self.w**2))

    def _grad(self, p):
        e = self.elevation_mean(p)
        return -(p - self.c) / self.w**2 * e[:, None]

    def slope_magnitude_lookup(self, xy):
        return np.linalg.norm(self._grad(np.asarray(xy, float).reshape(-1, 2)), axis=1)

    def gradient_grid(self, xs, ys):
        gx, gy = np.meshgrid(np.asarray(xs, float), np.asarray(ys, float))
        g = self._grad(np.column_stack([gx.ravel(), gy.ravel()]))
        return g[:, 0].reshape(gx.shape), g[:, 1].reshape(gx.shape)


def _searcher(rid, kind, xy, due=True, target_index=-1, target=None):
    state = np.zeros(5 if kind == "biped" else 10)
    state[:2] = xy
    return Searcher(id=rid, kind=kind, state=state, task="SEARCH", due=due,
                    target_m=tuple(target if target is not None else xy),
                    target_index=target_index)


def _context(searchers, candidates, *, retired=None, cfg=None, seed=0, belief=None, step=1):
    cfg = cfg or AssignmentConfig()
    return SearchContext(
        step=step, searchers=tuple(searchers), candidates=np.asarray(candidates, float),
        retired=(np.zeros(len(candidates), bool) if retired is None else retired),
        belief=belief or BumpBelief([(15.0, 15.0), (4.0, 16.0)], [3.0, 2.0]),
        terrain=HillTerrain(), assignment=cfg,
        v_max_mps={"biped": 0.4, "quadrotor": 1.5}, rng=np.random.default_rng(seed))


def _team(n_due=4, rng=None):
    rng = rng or np.random.default_rng(3)
    kinds = ("biped", "quadrotor")
    return [_searcher(f"r{i}", kinds[i % 2], rng.uniform(0.0, 20.0, 2)) for i in range(n_due)]


GRID = auction.candidate_grid((20.0, 20.0), 100)


# -- (1) every policy runs a mission -----------------------------------------------------------
def _with(sc: Scenario, search: str | None = None, motion: str | None = None) -> Scenario:
    return replace(sc, planner=replace(sc.planner, search=search or sc.planner.search,
                                       motion=motion or sc.planner.motion))


def _assert_sound(record, sc: Scenario) -> None:
    assert not [e.message for e in record.events if e.kind == "policy_error"]
    sx, sy = sc.map.size_m
    for r in record.robots:
        assert 0.0 <= r.target_m[0] <= sx and 0.0 <= r.target_m[1] <= sy, r
        assert np.all(np.isfinite(r.plan_m))


@pytest.mark.parametrize("name", ["tiny", "paper_default"])
@pytest.mark.parametrize("motion", MOTION)
@pytest.mark.parametrize("search", SEARCH)
def test_every_search_and_motion_policy_runs_a_mission(name, search, motion):
    sc = _with(load_scenario(name), search, motion)
    mission = Mission(sc)
    try:
        assert (mission.planner.search_name, mission.planner.motion_name) == (search, motion)
        start = {r.id: r.position_m for r in mission.initial_record.robots}
        for _ in range(15):
            record = mission.step()
            _assert_sound(record, sc)
        moved = [math.dist(r.position_m[:2], start[r.id][:2]) for r in record.robots]
        assert max(moved) > 0.5  # the team went somewhere
    finally:
        mission.close()


@pytest.mark.parametrize("name", BUNDLED)
def test_every_search_policy_runs_every_bundled_scenario(name):
    """One mission per scenario (the straight-line motion: no MPC to build), switched from
    policy to policy with SetPolicy: each gives every searcher a target inside the map."""
    sc = _with(load_scenario(name), motion="direct")
    mission = Mission(sc)
    try:
        for search in SEARCH:
            mission.apply(SetPolicy(search=search))
            for _ in range(3):
                record = mission.step()
                _assert_sound(record, sc)
            assert mission.planner.search_name == search
            searching = {r.id for r in record.robots if r.task == "SEARCH"}
            assert searching <= {t.robot_id for t in record.targets}
    finally:
        mission.close()


# -- (3) each baseline against an independent computation ------------------------------------
def _brute_force(values):
    """The best (matched, summed) over every one-to-one assignment, by enumeration."""
    n_r, n_t = values.shape
    best = (-1, -math.inf)
    if n_r <= n_t:
        options = (list(enumerate(cols)) for cols in itertools.permutations(range(n_t), n_r))
    else:
        options = ([(r, c) for c, r in enumerate(rows)]
                   for rows in itertools.permutations(range(n_r), n_t))
    for pairs in options:
        ok = [values[r, c] for r, c in pairs if np.isfinite(values[r, c])]
        best = max(best, (len(ok), float(sum(ok))))
    return best


def _achieved(values, chosen):
    ok = [values[r, c] for r, c in enumerate(chosen) if c >= 0]
    assert all(np.isfinite(ok))
    return len(ok), float(sum(ok))


@pytest.mark.parametrize("shape", [(1, 1), (3, 5), (4, 4), (5, 3), (2, 6), (6, 2)])
@pytest.mark.parametrize("seed", range(4))
def test_one_to_one_matches_brute_force(shape, seed):
    rng = np.random.default_rng(seed)
    values = rng.normal(size=shape) * 10.0
    values[rng.random(shape) < 0.3] = -np.inf  # forbidden pairs
    chosen = one_to_one(values)
    taken = chosen[chosen >= 0]
    assert len(set(taken.tolist())) == len(taken)  # one robot per candidate
    got, best = _achieved(values, chosen), _brute_force(values)
    assert got[0] == best[0]
    assert got[1] == pytest.approx(best[1], abs=1e-9)


def test_hungarian_is_one_to_one_optimal_and_leaves_held_targets(paper):
    policy = HungarianSearch(PolicySetup(knowable_scenario(paper)))
    due = _team(4)
    wanted = policy.choose(_context(due, GRID)).targets[0].candidate_index
    held = _searcher("h", "quadrotor", (15.0, 15.0), due=False, target_index=wanted,
                     target=tuple(GRID[wanted]))
    out = policy.choose(_context([*due, held], GRID))
    picks = [t.candidate_index for t in out.targets]
    assert [t.robot_id for t in out.targets] == [s.id for s in due]
    assert len(set(picks)) == len(picks) and wanted not in picks
    # optimal for the sum, against enumeration over the robots' own candidate sets
    values = np.stack([out.scores[s.id] for s in due])
    reach = AssignmentConfig().reach_m
    for row, s in enumerate(due):
        values[row, np.hypot(*(GRID - s.xy).T) <= reach] = -np.inf
    values[:, wanted] = -np.inf
    # an optimum gives each robot one of its R best (of those, R - 1 at most are taken)
    cols = np.unique(np.argsort(-values, axis=1)[:, :len(due)])
    assert _achieved(values, picks)[1] == pytest.approx(
        _brute_force(values[:, cols])[1], abs=1e-9)


def test_hungarian_gives_every_robot_a_target_when_robots_outnumber_candidates(paper):
    policy = HungarianSearch(PolicySetup(knowable_scenario(paper)))
    few = GRID[[0, 44, 99]]
    out = policy.choose(_context(_team(5), few))
    picks = [t.candidate_index for t in out.targets]
    assert len(picks) == 5 and set(picks) == {0, 1, 2}


def test_greedy_is_each_robots_argmax_of_the_papers_score(paper):
    """Traversability off: S = w_b UCB - w_d |t - p| / v_max (Eq. 12, 14, 15) in numpy."""
    cfg = replace(AssignmentConfig(), traversability=False)
    retired = np.zeros(len(GRID), bool)
    retired[[12, 55, 77]] = True
    due = _team(6)
    ctx = _context(due, GRID, retired=retired, cfg=cfg)
    out = GreedySearch(PolicySetup(knowable_scenario(paper))).choose(ctx)
    ucb = ctx.belief.ucb(GRID, cfg.alpha_b)
    for s, t in zip(due, out.targets, strict=True):
        w = cfg.biped if s.kind == "biped" else cfg.quadrotor
        dist = np.hypot(*(GRID - s.xy).T)
        score = w.w_b * ucb - w.w_d * dist / ctx.v_max_mps[s.kind]
        score[(dist <= cfg.reach_m) | retired] = -np.inf
        assert t.robot_id == s.id and t.candidate_index == int(np.argmax(score))
        assert t.total == pytest.approx(float(np.max(score)))


def test_greedy_is_the_auction_without_its_consensus(paper):
    """With S_t on: the same targets as `auction.assign` with conflict resolution off."""
    cfg = replace(AssignmentConfig(), conflict_resolution=False,
                  biped=KindWeights(3.0, 2.0, 1.0))
    rng = np.random.default_rng(4)  # a bunched team: some want the same candidate
    due = [_searcher(f"r{i}", ("biped", "quadrotor")[i % 2], rng.uniform(12.0, 14.0, 2))
           for i in range(6)]
    ctx = _context(due, GRID, cfg=cfg, seed=11)
    out = GreedySearch(PolicySetup(knowable_scenario(paper))).choose(ctx)
    ref = auction.assign(auction.AssignmentInputs(
        robot_ids=[s.id for s in due], robot_xy=[s.xy for s in due],
        robot_kinds=[s.kind for s in due], candidates=GRID,
        belief_ucb=ctx.belief.ucb(GRID, cfg.alpha_b),
        slope_magnitude=ctx.terrain.slope_magnitude_lookup, cfg=cfg,
        v_max_by_kind=ctx.v_max_mps, map_cfg=paper.map, step_s=paper.mpc.step_s),
        np.random.default_rng(11))
    assert [t.candidate_index for t in out.targets] == ref.target_index.tolist()
    assert len({t.candidate_index for t in out.targets}) < len(due)  # it does share targets


@pytest.mark.parametrize("belief", [
    BumpBelief([(15.0, 15.0), (4.0, 16.0)], [3.0, 2.0], floor=-0.05),
    BumpBelief([(15.0, 15.0)], [3.0], floor=-2.0),  # negative everywhere: no gain, nearest
])
def test_frontier_picks_the_best_belief_per_metre_by_brute_force(belief):
    retired = np.zeros(len(GRID), bool)
    retired[[5, 6, 7, 60]] = True
    team = _team(5)
    team[1] = replace(team[1], due=False, target_index=66, target_m=tuple(GRID[66]))
    ctx = _context(team, GRID, retired=retired, belief=belief)
    out = FrontierSearch(PolicySetup(knowable_scenario(load_scenario("tiny")))).choose(ctx)
    ucb = belief.ucb(GRID, 3.0)
    taken = {66}
    expected = []
    for s in team:
        if not s.due:
            continue
        best = None
        for k, c in enumerate(GRID):
            d = math.dist(c, s.xy)
            if retired[k] or k in taken or d <= ctx.assignment.reach_m:
                continue
            key = (max(ucb[k], 0.0) / (d + DISTANCE_EPS_M), -d, -k)
            best = max(best, (key, k)) if best else (key, k)
        expected.append(best[1])
        taken.add(best[1])
    assert [t.candidate_index for t in out.targets] == expected
    assert [t.robot_id for t in out.targets] == [s.id for s in team if s.due]


def test_random_is_reproducible_by_seed_and_draws_only_fresh_candidates(paper):
    policy = RandomSearch(PolicySetup(knowable_scenario(paper)))
    retired = np.ones(len(GRID), bool)
    fresh = [3, 17, 42, 58, 91]
    retired[fresh] = False
    team = _team(4)

    def draws(seed, n=60):
        ctx = _context(team, GRID, retired=retired, seed=seed)
        return [t.candidate_index for _ in range(n) for t in policy.choose(ctx).targets]

    first = draws(5)
    assert first == draws(5) and first != draws(6)
    assert set(first) == set(fresh)  # all of them, none retired
    counts = np.bincount(first, minlength=len(GRID))[fresh]
    assert counts.min() > 0.5 * len(first) / len(fresh)  # roughly uniform (48 expected each)


# -- lawnmower ---------------------------------------------------------------------------------
def _segment_distance(points, a, b):
    ab = b - a
    t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.hypot(*(points - (a + t[:, None] * ab)).T)


def _lawnmower_team(sc, size):
    rng = np.random.default_rng(7)
    return [(r.id, r.kind, rng.uniform(0.0, 1.0, 2) * np.asarray(size)) for r in sc.robots]


@pytest.mark.parametrize("name, size", [("paper_default", (20.0, 20.0)),
                                        ("large_area", (100.0, 100.0)),
                                        ("tiny", (30.0, 12.0)), ("tiny", (7.0, 25.0))])
def test_lawnmower_strips_are_disjoint_and_their_lanes_cover_the_map(name, size):
    sc = load_scenario(name)
    strips = split_strips(size, _lawnmower_team(sc, size), sc)
    axis = cut_axis(size)
    spans = sorted((s.lo_m, s.hi_m) for s in strips.values())
    assert spans[0][0] == 0.0 and spans[-1][1] == size[axis]
    assert all(a[1] == b[0] and a[0] < a[1] for a, b in itertools.pairwise(spans))
    step = 0.1 if max(size) <= 30 else 0.25
    xs, ys = np.meshgrid(np.arange(0.0, size[0] + 1e-9, step), np.arange(0.0, size[1] + 1e-9,
                                                                          step))
    grid = np.column_stack([xs.ravel(), ys.ravel()])
    for rid, strip in strips.items():
        kind = next(r.kind for r in sc.robots if r.id == rid)
        radius = profile(kind).sensing(sc).footprint_radius_m()
        inside = grid[(grid[:, axis] >= strip.lo_m) & (grid[:, axis] <= strip.hi_m)]
        for path in strip.paths:  # whichever corner the robot starts from
            assert np.all((path >= 0.0) & (path <= np.asarray(size)))
            near = np.min([_segment_distance(inside, a, b)
                           for a, b in itertools.pairwise(path)], axis=0)
            assert near.max() <= radius + 1e-9, (rid, near.max(), radius)


def test_lawnmower_walks_its_lanes_in_order_and_resplits_when_a_searcher_leaves(paper):
    policy = LawnmowerSearch(PolicySetup(knowable_scenario(paper)))
    policy.reset(0)
    team = [_searcher(r.id, r.kind, r.start[:2]) for r in paper.robots]
    first = {t.robot_id: t.target_m for t in policy.choose(_context(team, GRID)).targets}
    assert set(first) == {r.id for r in paper.robots}
    rid = team[0].id
    # not there yet (due after retarget_every_steps): the same waypoint
    again = policy.choose(_context([team[0]] + [replace(s, due=False) for s in team[1:]],
                                   GRID)).targets
    assert [t.target_m for t in again] == [first[rid]]
    # at each waypoint in turn: the next one, along the strip's path and back
    strip = policy.sweeps[rid].strip
    path = next(p for p in strip.paths if tuple(p[0]) == first[rid])
    seen = [first[rid]]
    robot = team[0]
    for _ in range(2 * len(path) - 1):
        robot = _searcher(rid, robot.kind, seen[-1])
        ctx = _context([robot] + [replace(s, due=False) for s in team[1:]], GRID)
        seen.append(policy.choose(ctx).targets[0].target_m)
    tour = [tuple(p) for p in path] + [tuple(p) for p in path[-2:0:-1]]
    assert seen == tour + tour[:len(seen) - len(tour)]
    assert all(t.candidate_index == -1 for t in again)
    # one robot leaves to rescue: the others share the map again
    policy.choose(_context(team[1:], GRID))
    assert set(policy.sweeps) == {s.id for s in team[1:]}
    spans = sorted((s.strip.lo_m, s.strip.hi_m) for s in policy.sweeps.values())
    assert spans[0][0] == 0.0 and spans[-1][1] == paper.map.size_m[0]


# -- direct motion -----------------------------------------------------------------------------
def _tilted_gradient(xy):
    return np.tile([0.04, -0.03], (len(xy), 1))


@pytest.mark.parametrize("kind, heading", [("biped", 0.3), ("biped", math.pi),
                                           ("quadrotor", 0.0)])
@pytest.mark.parametrize("bearing", [0.0, 2.2])
def test_direct_motion_reaches_a_target_through_the_plant_within_v_max(paper, kind, heading,
                                                                       bearing):
    motion = DirectMotion(PolicySetup(knowable_scenario(paper)))
    prof = profile(kind)
    x = prof.initial_state(paper, (5.0, 5.0, heading), 0.0)
    target = (5.0 + 5.0 * math.cos(bearing), 5.0 + 5.0 * math.sin(bearing))
    v_max, step_s = prof.v_max_mps(paper), paper.mpc.step_s
    arrived = None
    for k in range(100):
        plan = motion.solve(MotionRequest(
            states={"r": x}, kinds={"r": kind}, targets={"r": target}, windows={},
            ground_m={"r": 0.0} if kind == "quadrotor" else {}, carrying_pairs=frozenset(),
            slope_cost=True, terrain=HillTerrain()))
        nxt = prof.plant_step(paper, x, plan.first_input("r"), _tilted_gradient)
        speed = nxt[3] if kind == "biped" else math.hypot(nxt[3], nxt[4])
        assert speed <= v_max + 1e-9
        assert math.dist(nxt[:2], x[:2]) <= v_max * step_s + 1e-9
        x = nxt
        if math.dist(x[:2], target) < 0.1 and abs(speed) < 0.05:
            arrived = k + 1
            break
    # straight-line time at v_max, plus turning on the spot (pi / 15 deg = 12 steps) and
    # slowing down
    assert arrived is not None and arrived <= 5.0 / (v_max * step_s) * 1.25 + 15
    if kind == "quadrotor":
        assert x[2] == pytest.approx(paper.quadrotor.cruise_altitude_m, abs=0.05)


def test_direct_motion_predicts_what_the_plants_do(paper):
    """The plan's states are its inputs rolled through the same models: the biped's LIP step on
    level ground exactly; the quadrotor's linear twin against its continuous nonlinear dynamics
    (`quad_dynamics`, integrated by solve_ivp) loosely."""
    motion = DirectMotion(PolicySetup(knowable_scenario(paper)))
    biped = profile("biped").initial_state(paper, (2.0, 3.0, 0.4), 0.0)
    quad = profile("quadrotor").initial_state(paper, (4.0, 1.0, 0.0), 0.2)
    quad[3:5] = (0.8, -0.3)
    plan = motion.solve(MotionRequest(
        states={"b": biped, "q": quad}, kinds={"b": "biped", "q": "quadrotor"},
        targets={"b": (12.0, 9.0), "q": (15.0, 14.0)}, windows={}, ground_m={"q": 0.2},
        carrying_pairs=frozenset(), slope_cost=True, terrain=HillTerrain()))
    flat = lambda xy: np.zeros((len(xy), 2))  # noqa: E731
    x = biped
    for k, u in enumerate(plan.inputs["b"]):
        x = profile("biped").plant_step(paper, x, u, flat)
        np.testing.assert_allclose(plan.states["b"][k + 1], x, atol=1e-12)
    u0 = plan.inputs["q"][0]
    sol = solve_ivp(lambda t, s: quad_dynamics(s, u0, paper.quadrotor), (0.0, paper.mpc.step_s),
                    quad, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(plan.states["q"][1][:3], sol.y[:3, -1], atol=0.02)
    np.testing.assert_allclose(plan.states["q"][1][3:6], sol.y[3:6, -1], atol=0.05)
    assert set(plan.costs) == {"b", "q"} and all(set(c) == {"target"}
                                                for c in plan.costs.values())
    assert plan.states["q"].shape == (paper.mpc.horizon + 1, 10)
    assert plan.inputs["b"].shape == (paper.mpc.horizon, 2)


# -- (4) a policy that fails -------------------------------------------------------------------
class RaisingSearch:
    def __init__(self, setup):
        pass

    def reset(self, seed):
        pass

    def choose(self, context):
        raise RuntimeError("the plugin broke")


class OutsideSearch(RaisingSearch):
    def choose(self, context):
        return SearchOutcome(tuple(SearchTarget(s.id, (-5.0, 3.0)) for s in context.due))


class SilentSearch(RaisingSearch):
    def choose(self, context):
        return SearchOutcome(())


class DoubleSearch(RaisingSearch):
    """Answers for a due robot twice: as its target and as a re-assignment."""

    def choose(self, context):
        due = [s for s in context.searchers if s.due]
        targets = tuple(SearchTarget(s.id, (1.0, 1.0)) for s in due)
        return SearchOutcome(targets, reassigned=targets[:1])


class RaisingMotion:
    uses_terrain_windows = False

    def __init__(self, setup):
        pass

    def reset(self):
        pass

    def close(self):
        pass

    def solve(self, request):
        raise ValueError("no plan today")


@pytest.fixture
def fake_policies(monkeypatch):
    """The fakes registered as built-ins (`_loaded` holds a loaded factory by name)."""
    fakes = {("search", "raising"): RaisingSearch, ("search", "outside"): OutsideSearch,
             ("search", "silent"): SilentSearch, ("search", "double"): DoubleSearch,
             ("motion", "raising"): RaisingMotion}
    for (role, name), factory in fakes.items():
        table = registry._BUILTIN_SEARCH if role == "search" else registry._BUILTIN_MOTION
        monkeypatch.setitem(table, name, f"tests.fake:{factory.__name__}")
        monkeypatch.setitem(registry._loaded, (role, name), factory)


@pytest.mark.parametrize("name, says", [("raising", "raised RuntimeError: the plugin broke"),
                                        ("outside", "outside the map"),
                                        ("silent", "returned no target for"),
                                        ("double", "which is due or not searching")])
def test_a_failing_search_policy_is_reported_and_the_robots_keep_their_targets(
        fake_policies, name, says):
    sc = _with(load_scenario("tiny"), motion="direct")
    mission = Mission(sc)
    try:
        for _ in range(3):
            before = mission.step()
        mission.apply(SetPolicy(search=name))
        for _ in range(2):
            record = mission.step()
            errors = [e.message for e in record.events if e.kind == "policy_error"]
            assert errors and f"search policy {name!r}" in errors[0] and says in errors[0]
            assert {r.id: r.target_m for r in record.robots} == {
                r.id: r.target_m for r in before.robots}
            assert record.step == before.step + 1
            before = record
    finally:
        mission.close()


def test_a_failing_motion_policy_is_reported_and_the_team_stops(fake_policies):
    sc = _with(load_scenario("tiny"), motion="direct")
    mission = Mission(sc)
    try:
        for _ in range(3):
            mission.step()
        mission.apply(SetPolicy(motion="raising"))
        record = mission.step()
        errors = [e.message for e in record.events if e.kind == "policy_error"]
        assert errors and "motion policy 'raising' raised ValueError: no plan today" in errors[0]
        assert record.mpc_status == "fallback_stop"
    finally:
        mission.close()
