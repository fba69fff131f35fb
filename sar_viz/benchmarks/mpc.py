"""Team MPC timing: closed loops on a synthetic terrain, the cost gap to a fully converged
reference solve of every instance, how the team solve grows with the team (block split against
the monolithic NLP), and independence from the number of terrain data n.

`run()` returns figures and prints nothing (`sar-viz bench` prints them). Solve times are wall
times of `TeamMPC.solve` (partition, every block's guess, solve, checks, plan assembly) after
the first solve of a run.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

import numpy as np

from sar_viz.benchmarks.stats import p50_p99
from sar_viz.config import RobotConfig, Scenario, SubjectConfig
from sar_viz.kinds.dynamics import lip_step, local_slopes, quad_step_plant
from sar_viz.planner.mpc.team import SlopeWindow, TeamMPC, window_points

Gradient = Callable[[np.ndarray], np.ndarray]
REFERENCE_OPTIONS = {"ipopt.max_iter": 3000, "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-10}
PAIR_SPACING_M = 1.5
"""Distance between the two bipeds of a pair in the benchmark teams (inside the band)."""


def team_scenario(n_bipeds: int, n_quads: int, group_spacing_m: float = 6.0) -> Scenario:
    """Bipeds in pairs side by side (1.5 m apart), pairs `group_spacing_m` apart along y;
    quadrotors in a row below them, 2 m apart."""
    robots = [
        RobotConfig(
            f"biped_{i}", "biped",
            (2.0, 2.0 + (i // 2) * group_spacing_m + (i % 2) * PAIR_SPACING_M, 0.0),
        )
        for i in range(n_bipeds)
    ]
    robots += [
        RobotConfig(f"quad_{i}", "quadrotor", (4.0 + 2.0 * i, 1.0, 0.0)) for i in range(n_quads)
    ]
    return Scenario("bench_mpc", "MPC benchmark team", tuple(robots), (SubjectConfig("S1", "S1"),))


def free_scenario(n_bipeds: int, n_quads: int, spacing_m: float = 6.0) -> Scenario:
    """Bipeds `spacing_m` apart along y (farther than the coupling distance), quadrotors below."""
    robots = [
        RobotConfig(f"biped_{i}", "biped", (2.0, 2.0 + spacing_m * i, 0.0))
        for i in range(n_bipeds)
    ]
    robots += [
        RobotConfig(f"quad_{i}", "quadrotor", (4.0 + 2.0 * i, 1.0, 0.0)) for i in range(n_quads)
    ]
    return Scenario("bench_mpc_free", "MPC benchmark team, bipeds apart", tuple(robots),
                    (SubjectConfig("S1", "S1"),))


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
        out: np.ndarray = (-np.einsum("mn,mnd->md", k, diff) / ell2).reshape(np.shape(xy))
        return out

    return grad


def _targets(
    starts: Mapping[str, np.ndarray], phase: int
) -> dict[str, tuple[float, float]]:
    """Bipeds 6 m ahead, then 4 m to the side; quadrotors 10 m ahead, then up the map."""
    out = {}
    for rid, x in starts.items():
        if rid.startswith("biped"):
            off = (6.0, 0.0) if phase == 0 else (6.0, 4.0)
        else:
            off = (10.0, 3.0) if phase == 0 else (2.0, 8.0)
        out[rid] = (float(x[0] + off[0]), float(x[1] + off[1]))
    return out


def closed_loop(
    scenario: Scenario,
    mpc: TeamMPC,
    ticks: int,
    grad: Gradient,
    reference: TeamMPC | None = None,
    carrying: set[frozenset[str]] | None = None,
) -> dict[str, list[float]]:
    """Run the scenario's team, planned by `mpc`, for `ticks` steps from its starts (exact LIP on
    the true terrain, nonlinear quadrotor); new targets halfway. `carrying=None`: every biped
    pair (0, 1), (2, 3), ... carries."""
    base = getattr(mpc, "mpc", mpc)  # a recording stand-in wraps the TeamMPC
    cfg = base.cfg
    states: dict[str, np.ndarray] = {}
    for r in scenario.robots:
        start_x, start_y, heading = r.start
        if r.kind == "biped":
            states[r.id] = np.array([start_x, start_y, 0.0, 0.0, heading])
        else:
            states[r.id] = np.array([start_x, start_y, 3.0] + [0.0] * 7)
    if carrying is None:
        ids = base.biped_ids
        carrying = {frozenset(ids[i : i + 2]) for i in range(0, len(ids) - 1, 2)}
    starts = dict(states)
    out: dict[str, list[float]] = {"solve_ms": [], "iterations": [], "gap_pct": [], "ok": [],
                                   "blocks": [], "final_target_dist_m": []}
    for tick in range(ticks):
        targets = _targets(starts, 0 if tick < ticks // 2 else 1)
        windows = {
            b: SlopeWindow.from_gradients(
                states[b][:2], cfg, grad(window_points(states[b][:2], cfg))
            )
            for b in base.biped_ids
        }
        plan = mpc.solve(states, targets, windows, carrying_pairs=carrying)
        out["solve_ms"].append(plan.solve_ms)
        out["iterations"].append(plan.iterations)
        out["ok"].append(float(plan.ok))
        out["blocks"].append(float(len(plan.blocks)))
        if reference is not None:
            ref = reference.solve(states, targets, windows, carrying_pairs=carrying)
            out["gap_pct"].append(100.0 * (plan.total_cost - ref.total_cost) / abs(ref.total_cost))
        nxt: dict[str, np.ndarray] = {}
        for rid, x in states.items():
            u = plan.first_input(rid)
            if rid.startswith("biped"):
                gx, gy = grad(x[:2])
                sag = local_slopes(gx, gy, x[4])[0]
                nxt[rid] = np.asarray(lip_step(x, u, sag, base.biped, base.step_s))
            else:
                nxt[rid] = np.asarray(quad_step_plant(x, u, base.quad, base.step_s))
        states = nxt
    final_targets = _targets(starts, 1)
    out["final_target_dist_m"].append(float(np.mean(
        [np.hypot(*(states[r][:2] - np.array(final_targets[r]))) for r in states]
    )))
    return out


def _loop_figures(prefix: str, loop: Mapping[str, list[float]]) -> dict[str, float]:
    solve = loop["solve_ms"]
    p50, p99 = p50_p99(solve[1:])
    figs = {
        f"first_solve{prefix}_ms": float(solve[0]),
        f"solve{prefix}_p50_ms": p50,
        f"solve{prefix}_p99_ms": p99,
        f"blocks{prefix}_p50": float(np.median(loop["blocks"])),
    }
    if loop["gap_pct"]:
        gap = np.array(loop["gap_pct"])
        figs[f"cost_gap{prefix}_median_pct"] = float(np.median(gap))
        figs[f"cost_gap{prefix}_max_pct"] = float(np.max(gap))
    return figs


def run(quick: bool = False) -> dict[str, float]:
    ticks = 16 if quick else 60
    rng = np.random.default_rng(0)
    figures: dict[str, float] = {}

    team = team_scenario(2, 2)
    mpc = TeamMPC.for_scenario(team)
    reference = TeamMPC.for_scenario(team, solver_options=REFERENCE_OPTIONS)
    figures["build_ms"] = mpc.build_ms
    for shape, ms in mpc.block_build_ms.items():
        figures[f"build_block_{shape[0]}b{shape[1]}q_ms"] = ms
    loop = closed_loop(team, mpc, ticks, rolling_gradient, reference)
    figures.update(_loop_figures("", loop))
    figures["iterations_p50"] = float(np.median(loop["iterations"][1:]))
    figures["solver_ok_fraction"] = float(np.mean(loop["ok"]))

    # growth with the team: bipeds apart (every robot its own block), bipeds in carrying pairs,
    # and (not quick) the monolithic NLP of the same team for comparison
    for nb, nq in ((2, 2), (3, 3), (6, 6)):
        tag = f"_{nb}b{nq}q"
        for layout, make, carry in (("free", free_scenario, set()),
                                    ("carry", team_scenario, None)):
            if quick and (nb, nq) == (3, 3):
                continue
            sc = make(nb, nq)
            m = TeamMPC.for_scenario(sc)
            figures[f"build{tag}_{layout}_ms"] = m.build_ms
            ref = None if quick else TeamMPC.for_scenario(sc, solver_options=REFERENCE_OPTIONS)
            loop = closed_loop(sc, m, ticks // 2, rolling_gradient, ref, carrying=carry)
            figures.update(_loop_figures(f"{tag}_{layout}", loop))
            if not quick:
                mono = TeamMPC.for_scenario(sc, split=False)
                figures[f"build{tag}_{layout}_monolithic_ms"] = mono.build_ms
                loop = closed_loop(sc, mono, ticks // 2, rolling_gradient, carrying=carry)
                p50, p99 = p50_p99(loop["solve_ms"][1:])
                figures[f"solve{tag}_{layout}_monolithic_p50_ms"] = p50
                figures[f"solve{tag}_{layout}_monolithic_p99_ms"] = p99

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
        loop = closed_loop(team, mpc, ticks // 2, grad)
        figures[f"solve_n{n}_p50_ms"] = float(np.percentile(loop["solve_ms"][1:], 50))
    return figures
