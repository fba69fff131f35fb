"""Team MPC timing: closed loop on a synthetic terrain, with a fully converged reference solve of
every instance, team-size scaling and independence from the number of terrain data n.

`run()` returns figures and prints nothing (`sar-viz bench` prints them). Solve times are wall
times of `TeamMPC.solve` (problem set-up, IPOPT, plan assembly) after the first solve.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from sar_viz.config import RobotConfig, Scenario, SubjectConfig
from sar_viz.models import lip_step, local_slopes, quad_step_plant
from sar_viz.mpc import SlopeWindow, TeamMPC, window_points

Gradient = Callable[[np.ndarray], np.ndarray]
REFERENCE_OPTIONS = {"ipopt.max_iter": 3000, "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-10}


def team_scenario(n_bipeds: int, n_quads: int) -> Scenario:
    """Bipeds side by side 1.5 m apart on the left, quadrotors in a row below them."""
    robots = [
        RobotConfig(f"biped_{i}", "biped", (2.0, 2.0 + 1.5 * i, 0.0)) for i in range(n_bipeds)
    ]
    robots += [
        RobotConfig(f"quad_{i}", "quadrotor", (4.0 + 2.0 * i, 1.0, 0.0)) for i in range(n_quads)
    ]
    return Scenario("bench_mpc", "MPC benchmark team", tuple(robots), (SubjectConfig("S1", "S1"),))


def rolling_gradient(xy: np.ndarray) -> np.ndarray:
    """Gradient of e = 0.6 sin(0.5 x) cos(0.3 y) + a 1 m hill at (10, 8)."""
    x, y = xy[..., 0], xy[..., 1]
    hill = np.exp(-((x - 10.0) ** 2 + (y - 8.0) ** 2) / (2 * 2.0**2))
    gx = 0.3 * np.cos(0.5 * x) * np.cos(0.3 * y) - (x - 10.0) / 4.0 * hill
    gy = -0.18 * np.sin(0.5 * x) * np.sin(0.3 * y) - (y - 8.0) / 4.0 * hill
    return np.stack([gx, gy], axis=-1)


def rbf_mean_gradient(n: int, rng: np.random.Generator) -> Gradient:
    """Gradient of an RBF-sum mean k(x)^T alpha over n data (the GP mean's form, Eq. 10)."""
    data = rng.uniform(0.0, 20.0, size=(n, 2))
    alpha = rng.normal(0.0, 0.3 / np.sqrt(n / 40.0), size=n)
    ell2 = 1.75**2

    def grad(xy: np.ndarray) -> np.ndarray:
        pts = np.atleast_2d(xy)
        diff = pts[:, None, :] - data[None, :, :]
        k = np.exp(-np.sum(diff**2, axis=-1) / (2 * ell2)) * alpha
        return (-np.einsum("mn,mnd->md", k, diff) / ell2).reshape(np.shape(xy))

    return grad


def _targets(ids: tuple[str, ...], phase: int) -> dict[str, tuple[float, float]]:
    bipeds = [i for i in ids if i.startswith("biped")]
    quads = [i for i in ids if i.startswith("quad")]
    out = {}
    for k, rid in enumerate(bipeds):
        out[rid] = (9.0, 3.0 + 1.5 * k) if phase == 0 else (6.0, 10.0 + 1.5 * k)
    for k, rid in enumerate(quads):
        out[rid] = (16.0, 4.0 + 4.0 * k) if phase == 0 else (3.0 + 3.0 * k, 17.0)
    return out


def closed_loop(
    mpc: TeamMPC, ticks: int, grad: Gradient, reference: TeamMPC | None = None
) -> dict[str, list[float]]:
    """Run the team for `ticks` steps; carry with every biped pair; new targets halfway."""
    states = {}
    for r in mpc.scenario.robots:
        x, y, heading = r.start
        if r.kind == "biped":
            states[r.id] = np.array([x, y, 0.0, 0.0, heading])
        else:
            states[r.id] = np.array([x, y, 3.0] + [0.0] * 7)
    carrying = {frozenset(p) for p in mpc.pairs}
    out: dict[str, list[float]] = {"solve_ms": [], "iterations": [], "gap_pct": [], "ok": []}
    for tick in range(ticks):
        targets = _targets(tuple(states), 0 if tick < ticks // 2 else 1)
        windows = {
            b: SlopeWindow.from_gradients(
                states[b][:2], mpc.cfg, grad(window_points(states[b][:2], mpc.cfg))
            )
            for b in mpc.biped_ids
        }
        plan = mpc.solve(states, targets, windows, carrying_pairs=carrying)
        out["solve_ms"].append(plan.solve_ms)
        out["iterations"].append(plan.iterations)
        out["ok"].append(float(plan.ok))
        if reference is not None:
            ref = reference.solve(states, targets, windows, carrying_pairs=carrying)
            out["gap_pct"].append(100.0 * (plan.total_cost - ref.total_cost) / abs(ref.total_cost))
        nxt = {}
        for rid, x in states.items():
            u = plan.first_input(rid)
            if rid.startswith("biped"):
                gx, gy = grad(x[:2])
                nxt[rid] = lip_step(x, u, local_slopes(gx, gy, x[4])[0], mpc.biped, mpc.step_s)
            else:
                nxt[rid] = quad_step_plant(x, u, mpc.quad, mpc.step_s)
        states = nxt
    return out


def run(quick: bool = False) -> dict:
    ticks = 16 if quick else 60
    rng = np.random.default_rng(0)
    figures: dict[str, float] = {}

    mpc = TeamMPC(team_scenario(2, 2))
    reference = TeamMPC(team_scenario(2, 2), solver_options=REFERENCE_OPTIONS)
    figures["build_ms"] = mpc.build_ms
    loop = closed_loop(mpc, ticks, rolling_gradient, reference)
    solve = np.array(loop["solve_ms"])
    figures["first_solve_ms"] = float(solve[0])
    figures["solve_p50_ms"] = float(np.percentile(solve[1:], 50))
    figures["solve_p99_ms"] = float(np.percentile(solve[1:], 99))
    figures["iterations_p50"] = float(np.median(loop["iterations"][1:]))
    figures["solver_ok_fraction"] = float(np.mean(loop["ok"]))
    gap = np.array(loop["gap_pct"])
    figures["cost_gap_median_pct"] = float(np.median(gap))
    figures["cost_gap_max_pct"] = float(np.max(gap))

    big = TeamMPC(team_scenario(3, 3))
    figures["build_3b3q_ms"] = big.build_ms
    loop = closed_loop(big, ticks // 2, rolling_gradient)
    solve = np.array(loop["solve_ms"])
    figures["first_solve_3b3q_ms"] = float(solve[0])
    figures["solve_3b3q_p50_ms"] = float(np.percentile(solve[1:], 50))
    figures["solve_3b3q_p99_ms"] = float(np.percentile(solve[1:], 99))
    figures["iterations_3b3q_p50"] = float(np.median(loop["iterations"][1:]))

    # the NLP sees k x k window samples whatever n is; only the mission's window evaluation
    # (O(k^2 n), once a tick) grows with n
    for n in (300, 3000):
        grad = rbf_mean_gradient(n, rng)
        pts = window_points((10.0, 10.0), mpc.cfg)
        t0 = time.perf_counter()
        for _ in range(5):
            grad(pts)
        figures[f"window_eval_n{n}_ms"] = (time.perf_counter() - t0) / 5 * 1e3
        mpc.reset()
        loop = closed_loop(mpc, ticks // 2, grad)
        figures[f"solve_n{n}_p50_ms"] = float(np.percentile(loop["solve_ms"][1:], 50))
    return figures
