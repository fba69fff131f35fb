"""What each built-in search policy costs a tick against the paper's auction (docs: Search and
motion policies). Two figures:

- `missions`: one mission per search policy on the same scenario and seed, stepped in turn
  (step k of every mission before step k + 1 of any, so load on the machine falls on all
  alike): the mission's `assign` stage per step (the task targets and the search policy's
  `choose`, with the planner's checks). The missions diverge as their policies send the robots
  to different places, and so do how many robots are due a step.
- `same_contexts`: one auction mission; every context its planner hands the auction is also
  handed to each baseline (with a copy of the generator, so the mission is unchanged), in an
  order that rotates: `choose` alone, on identical inputs.

The motion policy is the same for all (`direct` by default: the team MPC would dominate the
wall time without changing what the search stage does).

    python -m sar_viz.benchmarks.search_policies [--scenario large_area] [--steps 100]
        [--motion direct] [--json]
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from dataclasses import replace
from typing import Any

import numpy as np

from sar_viz.config import MAX_SEED, MAX_STEPS
from sar_viz.mission import Mission
from sar_viz.planner.policies import registry
from sar_viz.planner.policies.protocol import (
    PolicySetup,
    SearchContext,
    SearchOutcome,
    SearchPolicy,
    knowable_scenario,
)
from sar_viz.scenario import ScenarioError, load_scenario


def run(scenario: str = "large_area", steps: int = 100, motion: str = "direct",
        seed: int = 0) -> dict[str, list[dict[str, Any]]]:
    """Both figures (`missions`, `same_contexts`), per built-in search policy: median, mean and
    p90 [ms], and the median's and mean's ratio to the auction's."""
    names = [p.name for p in registry.policies("search") if p.builtin]
    return {"missions": _rows(names, _missions(names, scenario, steps, motion, seed)),
            "same_contexts": _rows(names, _same_contexts(names, scenario, steps, motion,
                                                         seed))}


def _missions(names: list[str], scenario: str, steps: int, motion: str,
              seed: int) -> dict[str, list[float]]:
    base = load_scenario(scenario)
    missions = {name: Mission(replace(base, planner=replace(base.planner, search=name,
                                                            motion=motion)), seed=seed)
                for name in names}
    ms: dict[str, list[float]] = {name: [] for name in names}
    try:
        for _ in range(steps):
            for name, mission in missions.items():
                ms[name].append(mission.step().stage_ms["assign"])
    finally:
        for mission in missions.values():
            mission.close()
    return ms


class _Shadowed:
    """The auction mission's search policy, timed, with every other policy timed on each
    context it is handed (a copy of the generator each: the mission's draws are untouched)."""

    def __init__(self, inner: SearchPolicy, others: dict[str, SearchPolicy],
                 ms: dict[str, list[float]]) -> None:
        self.inner, self.others, self.ms = inner, others, ms
        self.calls = 0

    def reset(self, seed: int) -> None:
        self.inner.reset(seed)
        for policy in self.others.values():
            policy.reset(seed)

    def choose(self, context: SearchContext) -> SearchOutcome:
        order = list(self.others.items())
        self.calls += 1
        k = self.calls % (len(order) + 1)
        order = order[k:] + order[:k]
        for name, policy in order:
            shadow = replace(context, rng=copy.deepcopy(context.rng))
            t0 = time.perf_counter()
            policy.choose(shadow)
            self.ms[name].append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        outcome = self.inner.choose(context)
        self.ms[registry.DEFAULT_SEARCH].append((time.perf_counter() - t0) * 1e3)
        return outcome


def _same_contexts(names: list[str], scenario: str, steps: int, motion: str,
                   seed: int) -> dict[str, list[float]]:
    base = load_scenario(scenario)
    sc = replace(base, planner=replace(base.planner, search=registry.DEFAULT_SEARCH,
                                       motion=motion))
    mission = Mission(sc, seed=seed)
    setup = PolicySetup(knowable_scenario(sc))
    others = {n: registry.make_search(n, setup) for n in names if n != registry.DEFAULT_SEARCH}
    ms: dict[str, list[float]] = {name: [] for name in names}
    shadow = _Shadowed(mission.planner.search, others, ms)
    shadow.reset(seed)
    mission.planner.search = shadow
    try:
        for _ in range(steps):
            mission.step()
    finally:
        mission.close()
    return ms


def _rows(names: list[str], ms: dict[str, list[float]]) -> list[dict[str, Any]]:
    ref = np.asarray(ms[registry.DEFAULT_SEARCH])
    rows = []
    for name in names:
        a = np.asarray(ms[name])
        rows.append({"policy": name, "p50_ms": float(np.median(a)), "mean_ms": float(a.mean()),
                     "p90_ms": float(np.percentile(a, 90)),
                     "p50_ratio": float(np.median(a) / np.median(ref)),
                     "mean_ratio": float(a.mean() / ref.mean())})
    return rows


def format_table(figures: dict[str, list[dict[str, Any]]]) -> str:
    lines = []
    for figure, what in (("missions", "assign stage per step"),
                         ("same_contexts", "choose() per call")):
        lines += [f"{figure} ({what}):", "",
                  "| policy | p50 [ms] | mean [ms] | p90 [ms] | p50 / auction | "
                  "mean / auction |", "|---|---|---|---|---|---|"]
        for r in figures[figure]:
            lines.append(f"| {r['policy']} | {r['p50_ms']:.2f} | {r['mean_ms']:.2f} | "
                         f"{r['p90_ms']:.2f} | {r['p50_ratio']:.2f} | {r['mean_ratio']:.2f} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--scenario", default="large_area")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--motion", default="direct")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if not 1 <= args.steps <= MAX_STEPS:
        p.error(f"--steps: expected 1 to {MAX_STEPS}, got {args.steps}")
    if not 0 <= args.seed <= MAX_SEED:
        p.error(f"--seed: expected 0 to {MAX_SEED}, got {args.seed}")
    if args.motion not in registry.names("motion"):
        p.error(f"--motion: expected one of {', '.join(registry.names('motion'))}, got "
                f"{args.motion!r}")
    try:
        load_scenario(args.scenario)
    except ScenarioError as exc:
        p.error(f"--scenario: {exc}")
    rows = run(args.scenario, args.steps, args.motion, args.seed)
    print(json.dumps(rows) if args.json else format_table(rows))


if __name__ == "__main__":
    main()
