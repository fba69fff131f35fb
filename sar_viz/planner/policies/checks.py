"""What the planner accepts from a policy, and the plan it uses when a motion policy fails.

A policy is code the project did not write (a plugin) or a user's experiment: whatever it
returns is checked before any of the planner's state changes, so a failing policy leaves the
mission as it was (robots keep their targets; the team stops for a step) and the failure is
one line naming the policy.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from sar_viz.config import Scenario
from sar_viz.kinds import profile
from sar_viz.kinds.dynamics import lip_stop_foot_m, quad_hover_input
from sar_viz.messages import Plan
from sar_viz.planner.policies.protocol import (
    FloatArray,
    PolicyError,
    SearchOutcome,
    SearchTarget,
)


def checked_targets(name: str, outcome: object, due: Sequence[str], n_candidates: int,
                    size_m: tuple[float, float]) -> dict[str, SearchTarget]:
    """The outcome's target for each due robot; PolicyError naming the policy and the robot
    when one is missing, outside the map, not finite, or not a SearchTarget."""
    where = f"search policy {name!r}"
    if not isinstance(outcome, SearchOutcome):
        raise PolicyError(f"{where} returned {type(outcome).__name__}, expected a SearchOutcome")
    got = _by_robot(where, outcome.targets, due, "targets")
    for rid in due:
        if rid not in got:
            raise PolicyError(f"{where} returned no target for {rid}, which is due")
        _check_target(where, got[rid], n_candidates, size_m)
    return got


def checked_reassigned(name: str, outcome: SearchOutcome, not_due: Sequence[str],
                       n_candidates: int, size_m: tuple[float, float]) -> dict[str, SearchTarget]:
    """The outcome's new targets for robots that were not due (`SearchOutcome.reassigned`),
    checked like `checked_targets`; one for a robot that is due or not searching is a
    PolicyError (it would say two things about one robot)."""
    where = f"search policy {name!r}"
    got = _by_robot(where, outcome.reassigned, None, "reassigned")
    for rid, t in got.items():
        if rid not in not_due:
            raise PolicyError(f"{where} re-assigned {rid!r}, which is due or not "
                              "searching (re-assign only robots that are not due)")
        _check_target(where, t, n_candidates, size_m)
    return got


def _by_robot(where: str, targets: object, robots: Sequence[str] | None,
              field_name: str) -> dict[str, SearchTarget]:
    """The SearchTargets of `targets` by robot id, of `robots` only (None: all of them)."""
    if not isinstance(targets, Iterable):
        raise PolicyError(f"{where} returned {field_name} as a {type(targets).__name__}, "
                          "expected a tuple of SearchTarget")
    items: tuple[object, ...] = tuple(targets)
    got: dict[str, SearchTarget] = {}
    for t in items:
        if not isinstance(t, SearchTarget):
            raise PolicyError(f"{where} returned a {type(t).__name__} among its {field_name}, "
                              "expected SearchTarget")
        if robots is None or t.robot_id in robots:
            got[t.robot_id] = t
    return got


def _check_target(where: str, t: SearchTarget, n_candidates: int,
                  size_m: tuple[float, float]) -> None:
    rid, (sx, sy) = t.robot_id, size_m
    try:
        x, y = (float(v) for v in t.target_m)
    except (TypeError, ValueError):
        raise PolicyError(f"{where} gave {rid} the target {t.target_m!r}, expected (x, y) "
                          "in metres") from None
    if not (math.isfinite(x) and math.isfinite(y) and 0.0 <= x <= sx and 0.0 <= y <= sy):
        raise PolicyError(f"{where} gave {rid} the target ({x:.6g}, {y:.6g}), outside the "
                          f"map [0, {sx:g}] x [0, {sy:g}]")
    index = t.candidate_index
    if isinstance(index, bool) or not isinstance(index, int | np.integer) or not (
            -1 <= int(index) < n_candidates):
        raise PolicyError(f"{where} gave {rid} the candidate index {index!r}, expected -1 "
                          f"or 0 to {n_candidates - 1}")


def checked_scores(outcome: SearchOutcome, searchers: Sequence[str],
                   n_candidates: int) -> dict[str, FloatArray]:
    """The display scores of the outcome that fit ((T,) per searching robot); others are
    dropped (they only colour the GUI)."""
    out: dict[str, FloatArray] = {}
    for rid, values in dict(outcome.scores).items():
        if rid in searchers:
            arr = np.asarray(values, dtype=float).reshape(-1)
            if arr.shape == (n_candidates,):
                out[rid] = arr
    return out


def check_plan(name: str, plan: object, states: Mapping[str, FloatArray],
               input_dims: Mapping[str, int]) -> Plan:
    """The plan, if it gives every robot a finite first input of its kind's size and a state
    prediction; PolicyError naming the policy and robot otherwise."""
    where = f"motion policy {name!r}"
    if not isinstance(plan, Plan):
        raise PolicyError(f"{where} returned {type(plan).__name__}, expected a Plan")
    for rid, x0 in states.items():
        u = plan.inputs.get(rid) if isinstance(plan.inputs, dict) else None
        xs = plan.states.get(rid) if isinstance(plan.states, dict) else None
        if u is None or xs is None:
            raise PolicyError(f"{where} planned nothing for {rid}")
        u, xs = np.asarray(u, dtype=float), np.asarray(xs, dtype=float)
        if u.ndim != 2 or u.shape[0] < 1 or u.shape[1] != input_dims[rid]:
            raise PolicyError(f"{where} gave {rid} inputs of shape {u.shape}, expected "
                              f"(N, {input_dims[rid]})")
        if xs.ndim != 2 or xs.shape[0] < 1 or xs.shape[1] != x0.shape[0]:
            raise PolicyError(f"{where} gave {rid} states of shape {xs.shape}, expected "
                              f"(N + 1, {x0.shape[0]})")
        if not (np.all(np.isfinite(u[0])) and np.all(np.isfinite(xs))):
            raise PolicyError(f"{where} gave {rid} a plan that is not finite")
    return plan


def stop_plan(scenario: Scenario, states: Mapping[str, FloatArray],
              kinds: Mapping[str, str], status: str) -> Plan:
    """Every robot stops for a step: a biped's decelerating foot placement, a quadrotor's hover
    input. Its predicted states hold still (this plan is only ever applied for one step)."""
    horizon = scenario.mpc.horizon
    inputs: dict[str, np.ndarray] = {}
    for rid, x in states.items():
        prof = profile(kinds[rid])
        u = np.zeros((horizon, prof.input_dim))
        if kinds[rid] == "biped":
            u[0, 0] = lip_stop_foot_m(float(x[3]), scenario.biped, scenario.mpc.step_s)
        else:
            u[:] = quad_hover_input(scenario.quadrotor)
        inputs[rid] = u
    return Plan(
        states={rid: np.repeat(np.asarray(x, dtype=float)[None, :], horizon + 1, axis=0)
                for rid, x in states.items()},
        inputs=inputs, costs={}, lateral_slope={}, status=status, ok=False, fallback="stop",
        feasible=True, band_violation_m=0.0, iterations=0, solve_ms=0.0,
        robot_fallback={rid: "stop" for rid in states})
