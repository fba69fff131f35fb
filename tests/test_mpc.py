"""Team MPC: plans re-simulated through the models, bounds, band, slope ablation, recovery, and a
closed-loop regression against saved results.

Regenerate the saved regression data (after an intended change of the MPC) with
    SAR_VIZ_REGEN_MPC=1 .venv/bin/pytest tests/test_mpc.py -k regression
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sar_viz.config import MAX_ROBOTS, RobotConfig, Scenario, SubjectConfig
from sar_viz.kinds.dynamics import lip_step, local_slopes, quad_hover_input, quad_step_plant
from sar_viz.messages import Plan
from sar_viz.planner.mpc.block import block_solver
from sar_viz.planner.mpc.partition import horizon_reach_m
from sar_viz.planner.mpc.team import BAND_PENALTY, SlopeWindow, TeamMPC, window_points

REGRESSION = Path(__file__).parent / "data" / "mpc_regression.json"
TOL = 1e-5  # the solver's constraint tolerance (acceptable_constr_viol_tol)
BAND = frozenset({"biped_0", "biped_1"})


def make_scenario(n_bipeds: int = 2, n_quads: int = 2) -> Scenario:
    robots = [
        RobotConfig(f"biped_{i}", "biped", (1.0, 1.0 + 2.0 * i, 0.0)) for i in range(n_bipeds)
    ]
    robots += [RobotConfig(f"quad_{i}", "quadrotor", (2.0 + i, 2.0, 0.0)) for i in range(n_quads)]
    return Scenario(
        name="mpc_test",
        description="MPC test team",
        robots=tuple(robots),
        subjects=(SubjectConfig("S1", "S1"),),
    )


@pytest.fixture(scope="module")
def mpc() -> TeamMPC:
    return TeamMPC.for_scenario(make_scenario())


@pytest.fixture()
def fresh(mpc: TeamMPC) -> TeamMPC:
    mpc.reset()
    return mpc


def hover_at(x: float, y: float, z: float = 3.0) -> np.ndarray:
    return np.array([x, y, z] + [0.0] * 7)


def wavy_gradient(xy: np.ndarray) -> np.ndarray:
    """Gradient of e = 0.6 sin(0.5 x) - 0.4 cos(0.4 y): a smooth rolling terrain."""
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([0.3 * np.cos(0.5 * x), 0.16 * np.sin(0.4 * y)], axis=-1)


def side_slope_gradient(xy: np.ndarray) -> np.ndarray:
    """Gradient of e = 0.5 exp(-(x - 2.75)^2 / 2) tanh(y / 0.7): a hillside whose steep flank
    lies across y = 0 around x = 2.75, level beyond |y| ~ 1.4 and far from x = 2.75."""
    x, y = xy[..., 0], xy[..., 1]
    bump = 0.5 * np.exp(-((x - 2.75) ** 2) / 2.0)
    return np.stack([-(x - 2.75) * bump * np.tanh(y / 0.7), bump / 0.7 / np.cosh(y / 0.7) ** 2], -1)


def windows_for(
    mpc: TeamMPC, states: dict[str, np.ndarray], grad: Callable[[np.ndarray], np.ndarray]
) -> dict[str, SlopeWindow]:
    cfg = mpc.cfg
    return {
        b: SlopeWindow.from_gradients(states[b][:2], cfg, grad(window_points(states[b][:2], cfg)))
        for b in mpc.biped_ids
    }


def default_states() -> dict[str, np.ndarray]:
    return {
        "biped_0": np.array([1.0, 1.0, 0.0, 0.0, 0.0]),
        "biped_1": np.array([1.0, 2.5, 0.0, 0.0, 0.0]),
        "quad_0": hover_at(2.0, 2.0),
        "quad_1": hover_at(3.0, 2.0),
    }


def closed_loop(
    mpc: TeamMPC,
    states: dict[str, np.ndarray],
    targets: dict[str, tuple[float, float]],
    grad: Callable[[np.ndarray], np.ndarray],
    ticks: int,
    **solve_kwargs: object,
) -> tuple[list[dict[str, np.ndarray]], list[Plan]]:
    """Plan, apply the first inputs to the plants (exact LIP on the true terrain, nonlinear
    quadrotor), repeat."""
    history, plans = [dict(states)], []
    for _ in range(ticks):
        plan = mpc.solve(states, targets, windows_for(mpc, states, grad), **solve_kwargs)
        nxt = {}
        for rid, x in states.items():
            u = plan.first_input(rid)
            if rid.startswith("biped"):
                gx, gy = grad(x[:2])
                sag, _ = local_slopes(gx, gy, x[4])
                nxt[rid] = lip_step(x, u, sag, mpc.biped, mpc.step_s)
            else:
                nxt[rid] = quad_step_plant(x, u, mpc.quad, mpc.step_s)
        states = nxt
        history.append(states)
        plans.append(plan)
    return history, plans


# ---------------------------------------------------------------------------------------------


def test_window_polynomial_reproduces_terrain_gradient(mpc: TeamMPC) -> None:
    center = np.array([4.0, -3.0])
    win = windows_for(mpc, {"biped_0": center, "biped_1": center}, wavy_gradient)["biped_0"]
    rng = np.random.default_rng(0)
    inside = center + rng.uniform(-2.5, 2.5, size=(200, 2))
    np.testing.assert_allclose(win.gradient(inside), wavy_gradient(inside), atol=2e-4)
    # outside the window the field clamps to its edge
    np.testing.assert_allclose(
        win.gradient(center + np.array([10.0, 0.0])), win.gradient(center + np.array([2.5, 0.0]))
    )


def test_plan_follows_models_and_bounds(fresh: TeamMPC) -> None:
    mpc, states = fresh, default_states()
    targets = {
        "biped_0": (6.0, -1.0),
        "biped_1": (5.0, 6.0),
        "quad_0": (9.0, 2.0),
        "quad_1": (3.0, -6.0),
    }
    windows = windows_for(mpc, states, wavy_gradient)
    plan = mpc.solve(states, targets, windows, quad_ground_m={"quad_0": 0.5})
    assert plan.ok and plan.fallback is None and plan.feasible, plan.status
    b, q = mpc.biped, mpc.quad
    for rid in mpc.biped_ids:
        xs, us = plan.states[rid], plan.inputs[rid]
        np.testing.assert_array_equal(xs[0], states[rid])
        for k in range(mpc.horizon):  # re-simulate through the numpy model
            gx, gy = windows[rid].gradient(xs[k, :2])
            sag, _ = local_slopes(gx, gy, xs[k, 4])
            np.testing.assert_allclose(
                lip_step(xs[k], us[k], sag, b, mpc.step_s), xs[k + 1], atol=TOL
            )
        assert np.all(us[:, 0] >= b.foot_min_m - TOL) and np.all(us[:, 0] <= b.foot_max_m + TOL)
        assert np.all(np.abs(us[:, 1]) <= math.radians(b.dtheta_max_deg) + TOL)
        assert np.all(xs[1:, 3] >= b.v_min_mps - TOL) and np.all(xs[1:, 3] <= b.v_max_mps + TOL)
        # the reported lateral slope (CasADi) is the numpy window's, rotated by the heading
        grad = windows[rid].gradient(xs[1:, :2])
        lat = local_slopes(grad[:, 0], grad[:, 1], xs[1:, 4])[1]
        np.testing.assert_allclose(plan.lateral_slope[rid], lat, atol=1e-9)
        assert plan.costs[rid]["slope"] == pytest.approx(10.0 * np.sum(lat**2), rel=1e-9)
    for rid in mpc.quad_ids:
        xs, us = plan.states[rid], plan.inputs[rid]
        for k in range(mpc.horizon):
            x_next = mpc.a_d @ xs[k] + mpc.b_d @ us[k] + mpc.c_d
            np.testing.assert_allclose(x_next, xs[k + 1], atol=TOL)
        assert np.all(np.abs(us[:, :2]) <= q.tilt_max_rad + TOL)
        assert np.all(np.linalg.norm(xs[1:, 3:5], axis=1) <= q.v_max_mps + 1e-4)
    # quad_0 climbs toward 3 m above its 0.5 m ground; both head for their targets
    assert plan.states["quad_0"][-1, 2] > 3.1
    assert plan.states["quad_0"][-1, 0] > states["quad_0"][0] + 2.0
    # the costs the plan reports add up to the NLP objective (no slack used, up to IPOPT's
    # bound relaxation of 1e-8 per slack times the penalty)
    total = sum(v for c in plan.costs.values() for v in c.values())
    assert total == pytest.approx(plan.total_cost, abs=0.05)


def test_distance_band_upper_bound_holds_only_while_carrying(fresh: TeamMPC) -> None:
    mpc = fresh
    states = default_states()
    targets = {"biped_0": (8.0, -6.0), "biped_1": (8.0, 9.0)}  # diverging targets
    d_hi = mpc.cfg.d_upper_m + mpc.cfg.eps_m
    d_lo = mpc.cfg.d_lower_m - mpc.cfg.eps_m

    def distances(history):
        return [np.linalg.norm(s["biped_0"][:2] - s["biped_1"][:2]) for s in history]

    history, plans = closed_loop(mpc, states, targets, wavy_gradient, 20, carrying_pairs={BAND})
    assert all(p.ok and p.feasible for p in plans)
    assert max(distances(history)) <= d_hi + 1e-3
    for p in plans:
        planned = np.linalg.norm(p.states["biped_0"][:, :2] - p.states["biped_1"][:, :2], axis=1)
        assert np.all(planned[1:] <= d_hi + 1e-4) and np.all(planned[1:] >= d_lo - 1e-4)
    mpc.reset()
    history, _ = closed_loop(mpc, states, targets, wavy_gradient, 20)
    assert max(distances(history)) > d_hi + 0.5  # without the carry the band has no top


@pytest.mark.parametrize("apart_m", [0.3, 3.0])
def test_one_band_slack_is_the_violated_bounds_violation(fresh: TeamMPC, apart_m: float) -> None:
    """The band has one slack per pair and step for both bounds (d^2 + s >= lower^2,
    d^2 - s <= upper^2, `BlockLayout._build_band`). At a solution it must be the violation of
    the bound that is violated and 0 where none is: then the penalty is the one a slack per
    bound gives (at most one bound is violated), and so are the plans."""
    mpc = fresh
    states = default_states()
    states["biped_1"] = np.array([1.0, 1.0 + apart_m, 0.0, 0.0, 0.0])
    targets = {"biped_0": (6.0, 1.0), "biped_1": (6.0, 1.0 + apart_m)}
    plan = mpc.solve(states, targets, windows_for(mpc, states, wavy_gradient),
                     carrying_pairs={BAND})
    assert plan.ok
    lower2 = (mpc.cfg.d_lower_m - mpc.cfg.eps_m) ** 2
    upper2 = (mpc.cfg.d_upper_m + mpc.cfg.eps_m) ** 2
    d2 = np.sum((plan.states["biped_0"][1:, :2] - plan.states["biped_1"][1:, :2]) ** 2, axis=1)
    slack = mpc._warm.pairs[BAND]["w"]["slack"][:, 0]
    least = np.maximum(np.maximum(lower2 - d2, d2 - upper2), 0.0)
    assert least[0] > 0.1  # the first planned step still violates the band
    np.testing.assert_allclose(slack, least, atol=1e-4)
    assert np.any(least == 0.0)  # ... and the plan reaches the band within the horizon


def _mean_lateral_slope(history: list[dict[str, np.ndarray]], rid: str) -> float:
    xs = np.array([s[rid] for s in history])
    grad = side_slope_gradient(xs[:, :2])
    return float(np.mean(np.abs(local_slopes(grad[:, 0], grad[:, 1], xs[:, 4])[1])))


def test_slope_term_finds_a_flatter_path_and_still_arrives(fresh: TeamMPC) -> None:
    mpc = fresh
    states = default_states()
    states["biped_1"] = np.array([1.0, 8.0, 0.0, 0.0, 0.0])  # out of the way
    targets = {"biped_0": (5.5, 0.0), "biped_1": (1.0, 8.0)}
    states["biped_0"] = np.array([0.0, 0.0, 0.0, 0.0, 0.0])  # the hillside lies ahead
    runs = {}
    for slope_cost in (True, False):
        mpc.reset()
        history, plans = closed_loop(
            mpc, states, targets, side_slope_gradient, 50, slope_cost=slope_cost
        )
        assert all(p.ok for p in plans)
        runs[slope_cost] = history
        final = history[-1]["biped_0"][:2]
        assert np.linalg.norm(final - np.array(targets["biped_0"])) < 0.6
    with_slope = _mean_lateral_slope(runs[True], "biped_0")
    without = _mean_lateral_slope(runs[False], "biped_0")
    assert without > 0.2  # the straight line crosses the flank
    assert with_slope < 0.6 * without
    assert max(abs(s["biped_0"][1]) for s in runs[True]) > 0.5  # ... by a detour


def test_quadrotor_reaches_target_at_max_speed(fresh: TeamMPC) -> None:
    mpc = fresh
    states = default_states()
    states["quad_0"] = hover_at(0.0, 10.0)
    targets = {"quad_0": (10.0, 10.0)}
    history, plans = closed_loop(mpc, states, targets, wavy_gradient, 26)
    assert all(p.ok for p in plans)
    dist = [np.linalg.norm(s["quad_0"][:2] - np.array(targets["quad_0"])) for s in history]
    arrived = next(i for i, d in enumerate(dist) if d < mpc.quad.capture_radius_m)
    # 9.5 m at 1.5 m/s is 16 steps of 0.4 s; allow a few for speeding up and braking
    assert 16 <= arrived <= 22
    speeds = [np.linalg.norm(s["quad_0"][3:5]) for s in history]
    assert max(speeds) <= mpc.quad.v_max_mps * 1.05  # nonlinear plant vs linear bound
    assert max(speeds) > 0.9 * mpc.quad.v_max_mps
    assert abs(history[-1]["quad_0"][2] - 3.0) < 0.05
    assert dist[-1] < 0.2  # and it stays


def test_bipeds_too_close_are_reported_and_recovered(fresh: TeamMPC) -> None:
    mpc = fresh
    states = default_states()
    states["biped_1"] = np.array([1.0, 1.3, 0.0, 0.0, 0.0])  # 0.3 m from biped_0
    targets = {"biped_0": (6.0, 1.0), "biped_1": (6.0, 1.3)}
    history, plans = closed_loop(mpc, states, targets, wavy_gradient, 14, carrying_pairs={BAND})
    first = plans[0]
    assert not first.feasible and "band_lower:biped_0|biped_1" in first.violations
    assert first.band_violation_m > 0.3
    assert all(p.ok or p.fallback is not None for p in plans)
    assert plans[-1].feasible and plans[-1].ok
    d = np.linalg.norm(history[-1]["biped_0"][:2] - history[-1]["biped_1"][:2])
    assert mpc.cfg.d_lower_m - mpc.cfg.eps_m - 1e-3 <= d <= mpc.cfg.d_upper_m + mpc.cfg.eps_m


def test_solver_failures_fall_back_without_raising(fresh: TeamMPC) -> None:
    """A failure falls back in its own block only (SPEC section 7): the other blocks' plans
    are still the solver's."""
    mpc = fresh
    states = default_states()
    targets = {"biped_0": (6.0, 1.0), "biped_1": (6.0, 3.0), "quad_0": (8.0, 8.0)}
    windows = windows_for(mpc, states, wavy_gradient)
    plan = mpc.solve(states, targets, windows)
    assert plan.ok
    # next tick the robots are where the plan said, but an input is corrupt: shifted plan
    moved = {rid: xs[1] for rid, xs in plan.states.items()}
    bad = mpc.solve(moved, {**targets, "quad_0": (math.nan, 0.0)}, windows)
    assert not bad.ok and bad.fallback == "shifted" and bad.status == "non-finite input"
    assert bad.robot_fallback == {"biped_0": None, "biped_1": None, "quad_0": "shifted",
                                  "quad_1": None}
    np.testing.assert_allclose(bad.inputs["quad_0"][:-1], plan.inputs["quad_0"][1:])
    # with no consistent previous plan left: a safe stop (the biped of unknown state is a
    # block of its own: nothing can be planned around it)
    nan_state = {**moved, "biped_0": np.full(5, math.nan)}
    stop = mpc.solve(nan_state, targets, windows)
    assert not stop.ok and stop.fallback == "stop"
    assert stop.robot_fallback["biped_0"] == "stop"
    assert [r for r, f in stop.robot_fallback.items() if f is not None] == ["biped_0"]
    assert abs(stop.states["biped_0"][1, 3]) < 1e-9  # one decelerating step, then standing
    # a quadrotor's safe stop holds a hover
    nan_quad = {**moved, "quad_1": np.full(10, math.nan)}
    hover = mpc.solve(nan_quad, targets, windows)
    assert hover.robot_fallback["quad_1"] == "stop"
    assert np.allclose(hover.inputs["quad_1"][-1], quad_hover_input(mpc.quad), atol=0.05)
    # and the next good tick solves again
    again = mpc.solve(moved, targets, windows)
    assert again.ok and again.fallback is None and set(again.robot_fallback.values()) == {None}


def _regression_run(mpc: TeamMPC) -> dict[str, list]:
    mpc.reset()
    states = default_states()
    targets = {
        "biped_0": (6.0, -1.0),
        "biped_1": (5.0, 5.0),
        "quad_0": (9.0, 2.0),
        "quad_1": (3.0, -5.0),
    }
    history, plans = closed_loop(mpc, states, targets, wavy_gradient, 15, carrying_pairs={BAND})
    return {
        "states": {rid: [s[rid].tolist() for s in history] for rid in states},
        "total_cost": [p.total_cost for p in plans],
    }


def test_closed_loop_regression(fresh: TeamMPC) -> None:
    result = _regression_run(fresh)
    if os.environ.get("SAR_VIZ_REGEN_MPC"):
        REGRESSION.parent.mkdir(parents=True, exist_ok=True)
        REGRESSION.write_text(json.dumps(result, indent=1) + "\n")
    saved = json.loads(REGRESSION.read_text())
    for rid, traj in saved["states"].items():
        np.testing.assert_allclose(result["states"][rid], traj, atol=2e-3, err_msg=rid)
    np.testing.assert_allclose(result["total_cost"], saved["total_cost"], rtol=1e-3)


def test_scales_to_other_team_sizes() -> None:
    mpc = TeamMPC.for_scenario(make_scenario(n_bipeds=3, n_quads=1))
    assert len(mpc.pairs) == 3
    states = {
        "biped_0": np.array([0.0, 0.0, 0.0, 0.0, 0.0]),
        "biped_1": np.array([0.0, 1.5, 0.0, 0.0, 0.0]),
        "biped_2": np.array([1.5, 0.0, 0.0, 0.0, 0.0]),
        "quad_0": hover_at(0.0, 0.0),
    }
    targets = {
        "biped_0": (5.0, 0.0),
        "biped_1": (5.0, 1.5),
        "biped_2": (6.5, 0.0),
        "quad_0": (5, 5),
    }
    plan = mpc.solve(states, targets, windows_for(mpc, states, wavy_gradient))
    assert plan.ok and plan.feasible
    assert set(plan.states) == set(states) and plan.states["biped_2"].shape == (11, 5)


def _carry_toward_r(mpc: TeamMPC, heading_away: float) -> tuple[float, float]:
    """Two bipeds carrying side by side, biped_1 facing away from R; they first stand still for
    5 ticks (the warm start of a pick-up), then walk to R for 45. Returns (distance of their
    midpoint to R, biped_1's final velocity)."""
    mpc.reset()
    direction = np.array([1.0, 1.0]) / math.sqrt(2.0)
    normal = np.array([-direction[1], direction[0]])
    centre, goal = np.array([6.0, 6.0]), np.array([19.0, 19.0])
    xs = {"biped_0": np.array([*(centre + 0.725 * normal), 1.0, 0.0, math.pi / 4]),
          "biped_1": np.array([*(centre - 0.725 * normal), 1.0, 0.0, heading_away])}
    to_r = {"biped_0": tuple(goal + 0.725 * normal), "biped_1": tuple(goal - 0.725 * normal)}
    for tick in range(50):
        targets = {b: tuple(xs[b][:2]) for b in xs} if tick < 5 else to_r
        plan = mpc.solve(xs, targets, {b: SlopeWindow.flat(xs[b][:2], mpc.cfg) for b in xs},
                         carrying_pairs={BAND})
        xs = {b: np.asarray(lip_step(xs[b], plan.first_input(b), 0.0, mpc.biped, mpc.step_s))
              for b in xs}
    midpoint = 0.5 * (xs["biped_0"][:2] + xs["biped_1"][:2])
    return float(np.linalg.norm(midpoint - goal)), float(xs["biped_1"][3])


@pytest.mark.parametrize("heading_away", [math.pi / 4 + math.pi, math.pi / 4 + 2.5])
def test_heading_term_turns_a_carrier_that_faces_away(heading_away: float):
    """Without the heading term the warm-started plan walks biped_1 backwards at v_min for the
    whole carry (a half turn needs 12 steps, the horizon is 10) and the band holds its partner
    to that pace; with it biped_1 turns and the pair walks at full speed."""
    base = make_scenario(n_bipeds=2, n_quads=0)
    with_term = TeamMPC.for_scenario(base)
    without = TeamMPC.for_scenario(replace(base, mpc=replace(base.mpc, heading_weight=0.0)))
    d_on, v_on = _carry_toward_r(with_term, heading_away)
    d_off, v_off = _carry_toward_r(without, heading_away)
    assert v_off < 0.0 < 0.3 < v_on
    assert d_on < d_off - 2.0


# ---------------------------------------------------------------------------------------------
# the block split (sar_viz.planner.mpc.partition): exact, collision-safe, built once per shape


def _random_feasible_walk(rng: np.random.Generator, mpc: TeamMPC, v0: float) -> np.ndarray:
    """Positions 0..N of a random input sequence inside every bound of the NLP (foot placement,
    turn rate, velocity after each step), from velocity v0."""
    b, n = mpc.biped, mpc.horizon
    ch, b_sh = math.cosh(b.beta * mpc.step_s), b.beta * math.sinh(b.beta * mpc.step_s)
    x = np.array([0.0, 0.0, 0.0, v0, rng.uniform(-math.pi, math.pi)])
    xs = [x]
    for _ in range(n):
        lo = max(b.foot_min_m, (ch * x[3] - b.v_max_mps) / b_sh)
        hi = min(b.foot_max_m, (ch * x[3] - b.v_min_mps) / b_sh)
        u_f = rng.choice([lo, hi]) if rng.random() < 0.5 else rng.uniform(lo, hi)
        turn = rng.uniform(-1.0, 1.0) * math.radians(b.dtheta_max_deg)
        x = np.asarray(lip_step(x, np.array([u_f, turn]), 0.0, b, mpc.step_s))
        xs.append(x)
    return np.array(xs)


def test_reach_bound_holds_for_every_feasible_walk_and_is_tight(mpc: TeamMPC) -> None:
    """Brute force: no input sequence inside the bounds gets a biped farther than the reach
    the block split relies on, and walking at v_max gets within 1 % of it."""
    rng = np.random.default_rng(3)
    for v0 in (mpc.biped.v_min_mps, 0.0, 0.25, mpc.biped.v_max_mps):
        bound = horizon_reach_m(v0, mpc.biped, mpc.cfg)
        walks = [_random_feasible_walk(rng, mpc, v0) for _ in range(400)]
        farthest = max(float(np.max(np.linalg.norm(w[:, :2] - w[0, :2], axis=1))) for w in walks)
        assert farthest <= bound + 1e-9
    # steady walking at v_max (the foot placement that keeps v = v_max) attains the bound
    b, v = mpc.biped, mpc.biped.v_max_mps
    ch, b_sh = math.cosh(b.beta * mpc.step_s), b.beta * math.sinh(b.beta * mpc.step_s)
    x = np.array([0.0, 0.0, 0.0, v, 0.0])
    for _ in range(mpc.horizon):
        x = np.asarray(lip_step(x, np.array([(ch - 1.0) * v / b_sh, 0.0]), 0.0, b, mpc.step_s))
    assert x[0] >= 0.99 * horizon_reach_m(v, b, mpc.cfg)


def _split_case() -> tuple[Scenario, dict[str, np.ndarray], dict[str, tuple[float, float]]]:
    """A carrying pair, a free biped nearby but out of reach, a far one, two quadrotors."""
    sc = make_scenario(n_bipeds=4, n_quads=2)
    states = {
        "biped_0": np.array([1.0, 1.0, 0.0, 0.2, 0.3]),
        "biped_1": np.array([1.2, 2.4, 0.0, 0.1, 0.0]),
        "biped_2": np.array([5.5, 1.5, 0.0, 0.0, 2.0]),  # 4.3 m from biped_0
        "biped_3": np.array([12.0, 9.0, 0.0, 0.3, -1.0]),
        "quad_0": hover_at(2.0, 2.0),
        "quad_1": hover_at(8.0, 3.0),
    }
    targets = {"biped_0": (6.0, -2.0), "biped_1": (4.0, 9.0), "biped_2": (2.0, -3.0),
               "biped_3": (9.0, 12.0), "quad_0": (9.0, 2.0), "quad_1": (3.0, -5.0)}
    return sc, states, targets


def test_block_solution_equals_the_monolithic_team_solution() -> None:
    """The split is exact: converged, the blocks' plans are the monolithic NLP's plan."""
    sc, states, targets = _split_case()
    tight = {"ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-10, "ipopt.max_iter": 500}
    split = TeamMPC.for_scenario(sc, tight, solver="ipopt")
    mono = TeamMPC.for_scenario(sc, tight, solver="ipopt", split=False)
    carrying = {BAND}
    for _ in range(3):  # a cold start and two warm-started ticks
        windows = windows_for(split, states, wavy_gradient)
        a = split.solve(states, targets, windows, carrying_pairs=carrying)
        b = mono.solve(states, targets, windows, carrying_pairs=carrying)
        assert a.ok and b.ok and a.feasible and b.feasible
        assert {blk.robots for blk in a.blocks} == {
            ("biped_0", "biped_1"), ("biped_2",), ("biped_3",), ("quad_0",), ("quad_1",)}
        assert len(b.blocks) == 1
        # the pair's band is active (they carry and their targets pull them apart)
        d = np.linalg.norm(a.states["biped_0"][1:, :2] - a.states["biped_1"][1:, :2], axis=1)
        assert np.max(d) > sc.mpc.d_upper_m + sc.mpc.eps_m - 1e-3
        for rid in states:
            np.testing.assert_allclose(a.states[rid], b.states[rid], atol=1e-5, err_msg=rid)
            np.testing.assert_allclose(a.inputs[rid], b.inputs[rid], atol=1e-5, err_msg=rid)
        for rid in states:
            for term, value in a.costs[rid].items():
                assert value == pytest.approx(b.costs[rid][term], rel=1e-6, abs=1e-8)
        # the objectives differ only by the monolithic NLP's extra (inactive) band slacks, each
        # relaxed to -1e-8 by IPOPT's bound_relax_factor: 1e4 * 1e-8 * 10 steps * 1 per pair
        extra_slacks = sc.mpc.horizon * (len(mono.pairs) - 1)
        assert a.total_cost - b.total_cost == pytest.approx(
            extra_slacks * 1e-8 * BAND_PENALTY, rel=0.05)
        states = {rid: xs[1] for rid, xs in a.states.items()}


class _NeverCoupled(TeamMPC):
    """Every biped planned alone, whatever its distance to the others (what not to do)."""

    def partition(self, states, carrying):  # type: ignore[no-untyped-def]
        return [(rid,) for rid in self.biped_ids + self.quad_ids]


def _head_on(mpc: TeamMPC) -> tuple[list[dict[str, np.ndarray]], list[Plan]]:
    states = {"biped_0": np.array([0.0, 0.0, 0.0, 0.0, 0.0]),
              "biped_1": np.array([8.0, 0.3, 0.0, 0.0, math.pi])}
    targets = {"biped_0": (8.0, 0.3), "biped_1": (0.0, 0.0)}
    return closed_loop(mpc, states, targets, wavy_gradient, 70)


def test_free_bipeds_walking_toward_each_other_never_collide() -> None:
    sc = make_scenario(n_bipeds=2, n_quads=0)
    d_min = sc.mpc.d_lower_m - sc.mpc.eps_m
    history, plans = _head_on(TeamMPC.for_scenario(sc))
    d = [float(np.linalg.norm(s["biped_0"][:2] - s["biped_1"][:2])) for s in history]
    assert min(d) >= d_min - 1e-3
    assert all(p.feasible for p in plans)
    n_blocks = [len(p.blocks) for p in plans]
    # apart at first, planned together while close, apart again once past each other
    assert n_blocks[0] == 2 and 1 in n_blocks and n_blocks[-1] == 2
    assert d[n_blocks.index(1)] > 2.0  # coupled well before the band could bind
    for rid, goal in (("biped_0", (8.0, 0.3)), ("biped_1", (0.0, 0.0))):
        assert np.linalg.norm(history[-1][rid][:2] - np.array(goal)) < 0.5
    # the test can fail: planned apart all along, they walk through each other
    history, _ = _head_on(_NeverCoupled.for_scenario(sc))
    assert min(np.linalg.norm(s["biped_0"][:2] - s["biped_1"][:2]) for s in history) < 0.3


def test_block_shapes_are_built_once_over_a_long_run() -> None:
    """200 ticks with carrying pairs that change and bipeds that meet and part: every block
    shape is built once, and the NLPs are the same objects at the end."""
    sc = make_scenario(n_bipeds=4, n_quads=1)
    mpc = TeamMPC.for_scenario(sc)
    built = dict(mpc.builds)
    # the shapes every mission needs, and the first tick's: make_scenario's bipeds start 2 m
    # apart, one group of four, which may split into three and one
    assert built == {(1, 0): 1, (2, 0): 1, (0, 1): 1, (3, 0): 1, (4, 0): 1}
    nlps = dict(mpc._solvers.built)
    states = {
        "biped_0": np.array([0.0, 0.0, 0.0, 0.0, 0.0]),
        "biped_1": np.array([0.0, 1.5, 0.0, 0.0, 0.0]),
        "biped_2": np.array([6.0, 0.0, 0.0, 0.0, math.pi]),
        "biped_3": np.array([6.0, 1.5, 0.0, 0.0, math.pi]),
        "quad_0": hover_at(3.0, -3.0),
    }
    phases = [  # (carrying pairs, targets) for 40 ticks each
        (set(), {"biped_0": (6.0, 0.0), "biped_1": (6.0, 1.5), "biped_2": (0.0, 0.0),
                 "biped_3": (0.0, 1.5), "quad_0": (3.0, 5.0)}),
        ({BAND}, {"biped_0": (0.0, -2.0), "biped_1": (0.0, -0.5), "biped_2": (6.0, 4.0),
                  "biped_3": (6.0, 5.5), "quad_0": (-3.0, -3.0)}),
        ({frozenset({"biped_2", "biped_3"})}, {"biped_0": (3.0, 1.0), "biped_1": (3.0, 2.5),
                                                "biped_2": (3.0, -1.0), "biped_3": (3.0, -2.5)}),
        ({BAND, frozenset({"biped_2", "biped_3"})}, {"biped_0": (0.0, 4.0),
                                                      "biped_1": (0.0, 5.5),
                                                      "biped_2": (6.0, -3.0),
                                                      "biped_3": (6.0, -4.5)}),
        (set(), {"biped_0": (3.0, 0.0), "biped_1": (3.0, 1.2), "biped_2": (4.2, 0.0),
                 "biped_3": (4.2, 1.2)}),
    ]
    sizes, plans = set(), []
    for carrying, targets in phases:
        history, part = closed_loop(mpc, states, targets, wavy_gradient, 40,
                                    carrying_pairs=carrying)
        states = history[-1]
        plans += part
        sizes |= {len(b.robots) for p in part for b in p.blocks}
    assert len(plans) == 200
    assert {1, 2, 4} <= sizes  # free bipeds, pairs and a group of all four occurred
    assert all(n == 1 for n in mpc.builds.values()), mpc.builds
    assert set(mpc.builds) == set(built) | {(k, 0) for k in sizes if k > 2}
    assert all(mpc._solvers.built[shape] is nlp for shape, nlp in nlps.items())
    assert sum(p.fallback is None for p in plans) >= 190


def test_twelve_robots_solve() -> None:
    robots = [RobotConfig(f"biped_{i}", "biped", (2.0 + 5.0 * (i // 2), 2.0 + 1.5 * (i % 2), 0.0))
              for i in range(6)]
    robots += [RobotConfig(f"quad_{i}", "quadrotor", (2.0 + 2.0 * i, 8.0, 0.0)) for i in range(6)]
    sc = Scenario("twelve", "6 + 6", tuple(robots), (SubjectConfig("S1", "S1"),))
    mpc = TeamMPC.for_scenario(sc)
    states = {r.id: (np.array([*r.start[:2], 0.0, 0.0, 0.0]) if r.kind == "biped"
                     else hover_at(*r.start[:2])) for r in robots}
    targets = {rid: (float(x[0]) + 4.0, float(x[1]) + 3.0) for rid, x in states.items()}
    carrying = {frozenset({"biped_0", "biped_1"}), frozenset({"biped_4", "biped_5"})}
    history, plans = closed_loop(mpc, states, targets, wavy_gradient, 5, carrying_pairs=carrying)
    for plan in plans:
        assert plan.ok and plan.feasible, plan.status
        assert set(plan.states) == set(states)
        assert sorted(len(b.robots) for b in plan.blocks) == [1] * 6 + [2] * 3
    moved = [np.linalg.norm(history[-1][rid][:2] - states[rid][:2]) for rid in states]
    assert min(moved) > 0.3


def test_prebuilt_group_shapes_are_not_built_again() -> None:
    mpc = TeamMPC.for_scenario(make_scenario(n_bipeds=3, n_quads=0))
    mpc.prebuild()
    assert dict(mpc.builds) == {(1, 0): 1, (2, 0): 1, (3, 0): 1}
    states = {f"biped_{i}": np.array([0.0, 1.2 * i, 0.0, 0.0, 0.0]) for i in range(3)}
    plan = mpc.solve(states, {b: (5.0, 1.2 * i) for i, b in enumerate(states)},
                     windows_for(mpc, states, wavy_gradient))
    assert plan.ok and [b.robots for b in plan.blocks] == [tuple(states)]
    assert dict(mpc.builds) == {(1, 0): 1, (2, 0): 1, (3, 0): 1}


def test_the_first_ticks_block_shapes_are_built_with_the_mpc() -> None:
    """Four bipeds that start together: their block's shape, and that of three of them, are
    built with the MPC instead of in the first tick, and the plans are, to the bit, those of
    an MPC that builds them in the tick they are first used (a solver built before its first
    solve is as fresh as one built for it)."""
    robots = [RobotConfig(f"biped_{i}", "biped", (1.0, 1.0 + 1.2 * i, 0.0)) for i in range(4)]
    robots.append(RobotConfig("quad_0", "quadrotor", (8.0, 8.0, 0.0)))
    sc = Scenario("group", "4 + 1", tuple(robots), (SubjectConfig("S1", "S1"),))
    ahead = TeamMPC.for_scenario(sc)
    assert dict(ahead.builds) == {(1, 0): 1, (2, 0): 1, (0, 1): 1, (3, 0): 1, (4, 0): 1}
    late = TeamMPC(sc.mpc, sc.biped, sc.quadrotor, biped_ids=ahead.biped_ids,
                   quad_ids=ahead.quad_ids)  # no start positions: nothing built ahead
    assert dict(late.builds) == {(1, 0): 1, (2, 0): 1, (0, 1): 1}
    states = {r.id: (np.array([*r.start[:2], 0.0, 0.0, 0.0]) if r.kind == "biped"
                     else hover_at(*r.start[:2])) for r in robots}
    targets = {rid: (float(x[0]) + 5.0, float(x[1])) for rid, x in states.items()}
    # one process: lane 1's solvers are this process's too, built with the MPC as well
    lane1 = {(1, 0): 1, (2, 0): 1, (0, 1): 1}
    assert dict(ahead._pool._lane1.builds) == lane1
    _, first = closed_loop(ahead, states, targets, wavy_gradient, 3)
    _, then = closed_loop(late, states, targets, wavy_gradient, 3)
    assert [len(b.robots) for b in first[0].blocks] == [4, 1]
    assert dict(late.builds) == {(1, 0): 1, (2, 0): 1, (0, 1): 1, (4, 0): 1}
    assert dict(ahead._pool._lane1.builds) == lane1  # the quadrotor's block ran in lane 1
    for a, b in zip(first, then, strict=True):
        assert a.ok and b.ok
        for rid in states:
            assert np.array_equal(a.states[rid], b.states[rid]), rid
            assert np.array_equal(a.first_input(rid), b.first_input(rid)), rid


def test_the_shapes_a_start_builds_per_lane() -> None:
    """Seven bipeds together, three together elsewhere, one apart: lane 0 builds the first
    tick's largest block and every group the seven can split into; lane 1, dealt the other
    blocks, builds the splits no larger than the group of three or half of the seven."""
    ids = [f"biped_{i}" for i in range(11)]
    sc = make_scenario()
    mpc = TeamMPC(sc.mpc, sc.biped, sc.quadrotor, biped_ids=ids, quad_ids=("quad_0",))
    xy = {b: (1.0, 1.0 + 1.2 * i) for i, b in enumerate(ids[:7])}
    xy |= {b: (30.0, 1.0 + 1.2 * i) for i, b in enumerate(ids[7:10])}
    xy[ids[10]] = (60.0, 1.0)
    lane0, lane1 = mpc._start_shapes(xy)
    assert sorted(lane0) == [(3, 0), (4, 0), (5, 0), (6, 0), (7, 0)]
    assert sorted(lane1) == [(0, 1), (1, 0), (3, 0)]
    assert mpc._start_shapes(None) == [[], []]


def test_blocks_of_one_shape_share_the_symbolic_nlp_and_get_their_own_solver():
    """`BlockLayout.cached`: the layout is built once per process, shape and models; every
    block solver is new (FATROP keeps state between the solves of one solver)."""
    from sar_viz.planner.mpc.block import BlockLayout, BlockModels, BlockNLP
    from sar_viz.scenario import load_scenario

    sc = load_scenario("tiny")
    models = BlockModels.for_team(sc.mpc, sc.biped, sc.quadrotor)
    a, b = BlockNLP(1, 0, models, "fatrop"), BlockNLP(1, 0, models, "fatrop")
    assert a.terms_fn is b.terms_fn and a.nlp is b.nlp and a.solver is not b.solver
    assert BlockLayout.cached(1, 0, models).terms_fn is a.terms_fn
    other = BlockModels.for_team(replace(sc.mpc, horizon=sc.mpc.horizon - 2), sc.biped,
                                 sc.quadrotor)
    c = BlockNLP(1, 0, other, "fatrop")
    assert c.terms_fn is not a.terms_fn and c.n_w < a.n_w
    with pytest.raises(ValueError):  # the shared bounds are read-only
        a.lbw[0] = 1.0


def _standing_together(n: int, **mpc_changes: object) -> tuple[Scenario, dict[str, np.ndarray],
                                                                  dict[str, tuple[float, float]]]:
    """n bipeds standing 1.2 m apart in two rows, facing +x (one block: a large team's start),
    each walking 6 m ahead, the rows fanning out."""
    robots = tuple(RobotConfig(f"biped_{i}", "biped", (1.2 * (i // 2), 1.2 * (i % 2), 0.0))
                   for i in range(n))
    sc = Scenario("together", f"{n} bipeds", robots, (SubjectConfig("S1", "S1"),))
    sc = replace(sc, mpc=replace(sc.mpc, **mpc_changes))
    states = {r.id: np.array([*r.start[:2], 0.0, 0.0, 0.0]) for r in robots}
    targets = {rid: (float(x[0]) + 6.0, 2.0 * float(x[1]) - 0.6) for rid, x in states.items()}
    return sc, states, targets


def test_a_block_of_seven_bipeds_solves_with_ipopt_and_agrees_with_fatrop() -> None:
    """Under `solver = "fatrop"`, a block of `ipopt_from_bipeds` (7) bipeds or more goes to
    IPOPT: its plans keep the band and walk to the targets, and its first plan's cost is the
    one FATROP finds for the same problem (two solvers, one optimum: within the 0.2 % that
    IPOPT's acceptable stop allows)."""
    sc, states, targets = _standing_together(7)
    assert sc.mpc.solver == "fatrop" and sc.mpc.ipopt_from_bipeds == 7
    mpc = TeamMPC.for_scenario(sc)
    history, plans = closed_loop(mpc, states, targets, wavy_gradient, 8)
    assert [len(b.robots) for b in plans[0].blocks] == [7]
    assert mpc.block_solvers()[(7, 0)] == "ipopt"
    d_min = sc.mpc.d_lower_m - sc.mpc.eps_m
    for plan, st in zip(plans, history[1:], strict=True):
        assert plan.ok and plan.feasible and plan.fallback is None, plan.status
        ids = sorted(st)
        assert min(np.linalg.norm(st[a][:2] - st[b][:2])
                   for i, a in enumerate(ids) for b in ids[i + 1:]) >= d_min - 1e-3
    for rid, goal in targets.items():  # every one walked towards its target
        before = np.linalg.norm(states[rid][:2] - np.array(goal))
        assert np.linalg.norm(history[-1][rid][:2] - np.array(goal)) < before - 0.5
    # the same first problem solved by FATROP (never handing blocks to IPOPT)
    sc_f, _, _ = _standing_together(7, ipopt_from_bipeds=MAX_ROBOTS + 1)
    fat = TeamMPC.for_scenario(sc_f)
    plan_f = fat.solve(states, targets, windows_for(fat, states, wavy_gradient))
    assert fat.block_solvers()[(7, 0)] == "fatrop"
    assert plan_f.ok and plans[0].ok
    assert plans[0].total_cost == pytest.approx(plan_f.total_cost, rel=2e-3)


def test_which_blocks_go_to_ipopt() -> None:
    cfg = make_scenario().mpc
    assert block_solver("fatrop", {"fatrop": {"tol": 1e-6}}, 6, cfg) == (
        "fatrop", {"fatrop": {"tol": 1e-6}})
    assert block_solver("fatrop", {"fatrop": {"tol": 1e-6}}, 7, cfg) == ("ipopt", {})
    assert block_solver("ipopt", {"ipopt.tol": 1e-8}, 2, cfg) == ("ipopt", {"ipopt.tol": 1e-8})
    never = replace(cfg, ipopt_from_bipeds=MAX_ROBOTS + 1)
    assert block_solver("fatrop", {}, MAX_ROBOTS, never) == ("fatrop", {})
