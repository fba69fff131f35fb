"""Which solver the team MPC's blocks use: IPOPT against the structure-exploiting solvers CasADi
ships (FATROP; `sqpmethod` with `qrqp` / `osqp`, to convergence and as real-time iteration,
`rti_*`: one warm-started SQP iteration per tick), on the same block problems, in closed loop.

Two closed loops: the `paper_default` mission itself (seed 0: its targets, carrying, GP terrain
windows; the mission's MPC is swapped for a recording stand-in), and a 6 + 6 team on a
synthetic terrain (two carrying pairs, a third pair of bipeds close together, six quadrotors).

Paired: in one loop, driven by the default configuration, every variant solves every tick's
instance with its own `TeamMPC` (its own warm starts), in an order that rotates each tick, so
machine load hits all alike; so does a converged reference (IPOPT, tol 1e-10, warm-started
from its own previous solution). The cost gap is `(plan - reference) / |reference|` of the
team's objective on the same instance. Own loop: each variant drives the robots itself (does
it destabilize the loop? steps to complete `paper_default`, distance to the targets at the end
of the 6 + 6 run, fallbacks).

`run()` returns figures and prints nothing; `python -m sar_viz.benchmarks.mpc_solvers` prints
the table (minutes on two cores).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping
from typing import cast

import numpy as np

from sar_viz.benchmarks.mpc import (
    REFERENCE_OPTIONS,
    closed_loop,
    rolling_gradient,
    team_scenario,
)
from sar_viz.benchmarks.stats import p50_p99
from sar_viz.config import Scenario
from sar_viz.messages import Plan
from sar_viz.mission import Mission
from sar_viz.planner.mpc.team import SlopeWindow, TeamMPC
from sar_viz.scenario import load_scenario

VARIANTS: dict[str, tuple[str, dict[str, object]]] = {
    "ipopt": ("ipopt", {}),
    # IPOPT's stop: the default takes the first "acceptable" iterate (1e-2); a tighter one
    "ipopt_acc1e-4": ("ipopt", {"ipopt.acceptable_tol": 1e-4}),
    # a monotone barrier from a small start, the usual choice for warm-started MPC
    "ipopt_monotone": ("ipopt", {"ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-3}),
    "fatrop": ("fatrop", {}),
    # FATROP with a looser optimality tolerance (it has no acceptable level)
    "fatrop_tol1e-3": ("fatrop", {"fatrop": {"tol": 1e-3}}),
    "sqp_qrqp": ("sqp_qrqp", {}),
    "sqp_osqp": ("sqp_osqp", {}),
    "rti_qrqp": ("rti_qrqp", {}),
    "rti_osqp": ("rti_osqp", {}),
}
"""Measured configurations: name -> (solver, solver_options)."""


class _Record:
    def __init__(self) -> None:
        self.team_ms: list[float] = []
        self.block_ms: list[float] = []
        self.gap_pct: list[float] = []
        self.fallbacks = 0
        self.errors: set[str] = set()

    def add(self, plan: Plan, ref: Plan | None) -> None:
        self.team_ms.append(plan.solve_ms)
        self.block_ms.extend(b.solve_ms for b in plan.blocks)
        if ref is not None and ref.ok and np.isfinite(ref.total_cost) and ref.total_cost:
            self.gap_pct.append(100.0 * (plan.total_cost - ref.total_cost) / abs(ref.total_cost))
        for b in plan.blocks:
            if b.fallback is not None:
                self.fallbacks += 1
                self.errors.add(b.status[:160])

    def figures(self) -> dict[str, object]:
        team = p50_p99(self.team_ms[1:])
        block = p50_p99(self.block_ms)
        gap = np.array(self.gap_pct) if self.gap_pct else np.array([np.nan])
        return {
            "block_p50_ms": block[0], "block_p99_ms": block[1],
            "team_p50_ms": team[0], "team_p99_ms": team[1],
            "gap_median_pct": float(np.median(gap)), "gap_max_pct": float(np.max(gap)),
            "block_fallbacks": self.fallbacks, "ticks": len(self.team_ms),
            "fallback_statuses": sorted(self.errors),
        }


class ComparingMPC:
    """Stands in for a `TeamMPC`: every tick each candidate and the reference solve the same
    instance (candidates in rotating order); the driver's plan is returned."""

    def __init__(self, scenario: Scenario, driver: str, names: tuple[str, ...],
                 reference: bool = True):
        self.mpc = _make(scenario, driver)  # what `closed_loop` reads the team from
        self.driver = driver
        self.candidates = {n: (self.mpc if n == driver else _make(scenario, n)) for n in names}
        self.reference = (TeamMPC.for_scenario(scenario, REFERENCE_OPTIONS, solver="ipopt")
                          if reference else None)
        self.records = {n: _Record() for n in self.candidates}
        self._tick = 0

    def reset(self) -> None:
        for m in self.candidates.values():
            m.reset()
        if self.reference is not None:
            self.reference.reset()

    def solve(self, states: Mapping[str, np.ndarray], targets: Mapping[str, tuple[float, float]],
              windows: Mapping[str, SlopeWindow], **kwargs: object) -> Plan:
        ref = (self.reference.solve(states, targets, windows, **kwargs)  # type: ignore[arg-type]
               if self.reference is not None else None)
        names = list(self.candidates)
        k = self._tick % len(names)
        self._tick += 1
        plans = {}
        for name in names[k:] + names[:k]:
            plans[name] = self.candidates[name].solve(
                states, targets, windows, **kwargs)  # type: ignore[arg-type]
            self.records[name].add(plans[name], ref)
        return plans[self.driver]


def _make(scenario: Scenario, name: str) -> TeamMPC:
    solver, options = VARIANTS[name]
    return TeamMPC.for_scenario(scenario, options, solver=solver)


def _paper_default(stand_in: object, seed: int = 0, max_steps: int | None = None) -> float:
    """Run the paper_default mission with `stand_in` as its MPC; steps to complete (NaN if it
    did not complete within the limit)."""
    sc = load_scenario("paper_default")
    mission = Mission(sc, seed=seed)
    # measurement only: the stand-in answers the planner's calls (reset, solve) like a TeamMPC
    mission.planner.mpc = stand_in  # type: ignore[assignment]
    mission.reset(seed)
    limit = max_steps or sc.mission.max_steps
    while mission.step_index < limit and not mission.complete:
        mission.step()
    return float(mission.step_index) if mission.complete else float("nan")


def _six_six(scenario: Scenario, stand_in: object, ticks: int) -> float:
    """The 6 + 6 loop; mean distance of the robots to their final targets at the end [m]."""
    carrying = {frozenset(("biped_0", "biped_1")), frozenset(("biped_2", "biped_3"))}
    out = closed_loop(scenario, stand_in, ticks, rolling_gradient,  # type: ignore[arg-type]
                      carrying=carrying)
    return out["final_target_dist_m"][-1]


def run(quick: bool = False, names: tuple[str, ...] = tuple(VARIANTS), driver: str = "ipopt",
        paper_steps: int | None = None, team_ticks: int | None = None,
        own: bool = True) -> dict[str, dict[str, dict[str, object]]]:
    """`{variant: {"paired_paper_default": figs, "paired_team_6_6": figs, "own": outcome}}`.

    `paper_steps` / `team_ticks` cap the loops (default: the mission to completion, 60 ticks;
    quick: 60 steps, 16 ticks); `own=False` skips the variants' own closed loops."""
    steps = paper_steps or (60 if quick else None)
    ticks = team_ticks or (16 if quick else 60)
    paper = load_scenario("paper_default")
    six = team_scenario(6, 6)

    def paper_loop(m: object) -> float:
        return _paper_default(m, max_steps=steps)

    def six_loop(m: object) -> float:
        return _six_six(six, m, ticks)

    loops: tuple[tuple[str, Scenario, Callable[[object], float]], ...] = (
        ("paper_default", paper, paper_loop), ("team_6_6", six, six_loop))
    results: dict[str, dict[str, dict[str, object]]] = {n: {} for n in names}
    for loop, sc, drive in loops:
        cmp = ComparingMPC(sc, driver, (driver, *[n for n in names if n != driver]))
        t0 = time.perf_counter()
        drive(cmp)
        for n in names:
            results[n][f"paired_{loop}"] = {**cmp.records[n].figures(),
                                            "wall_s": time.perf_counter() - t0}
    for n in names if own else ():  # each variant drives its own loops
        outcome: dict[str, object] = {}
        for loop, sc, drive in loops:
            key = "paper_default_steps" if loop == "paper_default" else "team_6_6_final_dist_m"
            stand_in = ComparingMPC(sc, n, (n,), reference=False)
            try:
                outcome[key] = drive(stand_in)
            except Exception as exc:  # a solver that breaks the loop is a finding
                outcome[key] = f"{type(exc).__name__}: {exc}"[:200]
            outcome[key + "_fallbacks"] = stand_in.records[n].fallbacks
        results[n]["own"] = outcome
    return results


def table(results: Mapping[str, Mapping[str, Mapping[str, object]]]) -> str:
    """The comparison as a plain-text table (one line per variant and paired loop)."""
    head = (f"{'variant':<15} {'loop':<13} {'block p50':>9} {'p99':>7} {'team p50':>9} "
            f"{'p99':>7} {'gap med%':>9} {'max%':>8} {'fallbk':>6}   own loop")
    lines = [head]
    for name, loops in results.items():
        own = loops.get("own", {})
        for loop in ("paired_paper_default", "paired_team_6_6"):
            f = loops.get(loop)
            if f is None:
                continue
            if loop == "paired_paper_default":
                outcome = (f"steps {own.get('paper_default_steps')}, "
                           f"{own.get('paper_default_steps_fallbacks')} fallbacks")
            else:
                outcome = (f"dist {own.get('team_6_6_final_dist_m')}, "
                           f"{own.get('team_6_6_final_dist_m_fallbacks')} fallbacks")
            lines.append(
                f"{name:<15} {loop[7:]:<13} {f['block_p50_ms']:9.2f} {f['block_p99_ms']:7.2f}"
                f" {f['team_p50_ms']:9.2f} {f['team_p99_ms']:7.2f} {f['gap_median_pct']:9.3f}"
                f" {f['gap_max_pct']:8.2f} {f['block_fallbacks']:6d}   {outcome}"
            )
            for status in cast(list[str], f["fallback_statuses"]):
                lines.append(f"{'':<15} fallback status: {status}")
    return "\n".join(lines)


if __name__ == "__main__":
    # python -m sar_viz.benchmarks.mpc_solvers [variant ...] [--quick] [--steps N] [--ticks N]
    args = sys.argv[1:]
    chosen = tuple(a for a in args if a in VARIANTS) or tuple(VARIANTS)

    def _opt(flag: str) -> int | None:
        return int(args[args.index(flag) + 1]) if flag in args else None

    print(table(run(quick="--quick" in args, names=chosen, paper_steps=_opt("--steps"),
                    team_ticks=_opt("--ticks"), own="--no-own" not in args)), flush=True)
