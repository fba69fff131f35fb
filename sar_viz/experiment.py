"""The paper's comparisons (Sec. VII) over many seeds, with 95 % confidence intervals.

Each seed runs five variants of the same mission (same terrain, belief and subjects):
  full              everything on, wind from the scenario
  no_conflict       consensus phase off                       -> average belief
  no_terrain        traversability score and slope cost off   -> bipeds' lateral slopes
  wind_on/wind_off  O_E1 forced at every subject              -> who rescues S1
Effects are paired differences over seeds (mean, Student-t 95 % CI).
"""

from __future__ import annotations

import math
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from sar_viz.config import Scenario
from sar_viz.loop import StopRule, drive
from sar_viz.mission import Mission, MissionOptions
from sar_viz.report import write_experiment
from sar_viz.summary import COMPARISON_STEPS, MissionMetrics

VARIANTS: dict[str, MissionOptions] = {
    "full": MissionOptions(),
    "no_conflict": MissionOptions(conflict_resolution=False),
    "no_terrain": MissionOptions(traversability=False, slope_cost=False),
    "wind_on": MissionOptions(wind=True),
    "wind_off": MissionOptions(wind=False),
}


@dataclass(frozen=True)
class RunResult:
    variant: str
    seed: int
    steps_run: int
    complete: bool
    complete_step: int | None
    mean_belief_200: float
    belief_curve: tuple[float, ...]
    terrain_std_curve: tuple[float, ...]
    std_reduction_200: float
    mean_lateral_slope: float
    s1_rescued_by: str | None
    tick_ms_p50: float


def run_one(scenario: Scenario, variant: str, seed: int, steps: int) -> RunResult:
    mission = Mission(scenario, seed=seed, options=VARIANTS[variant])
    metrics = MissionMetrics(scenario)
    # Step on past completion (everyone searches) until the 200-step comparisons are measured,
    # so a variant that finishes early is not frozen at its last values.
    drive(mission, StopRule(steps, min_steps=COMPARISON_STEPS), [metrics])
    return RunResult(
        variant=variant, seed=seed, steps_run=metrics.steps_run,
        complete=metrics.complete_step is not None, complete_step=metrics.complete_step,
        mean_belief_200=metrics.mean_belief_comparison(),
        belief_curve=tuple(metrics.curve(metrics.belief)),
        terrain_std_curve=tuple(metrics.curve(metrics.terrain_std)),
        std_reduction_200=metrics.std_reduction_comparison(),
        mean_lateral_slope=metrics.pooled_lateral_slope(),
        s1_rescued_by=metrics.rescued_by(scenario.subjects[0].id),
        tick_ms_p50=metrics.tick_p50_p99()[0],
    )


def mean_ci(values: list[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of the Student-t confidence interval."""
    arr = np.asarray([v for v in values if not math.isnan(v)], float)
    if len(arr) == 0:
        return math.nan, math.nan
    if len(arr) == 1:
        return float(arr[0]), math.nan
    half = stats.t.ppf(0.5 + level / 2, len(arr) - 1) * arr.std(ddof=1) / math.sqrt(len(arr))
    return float(arr.mean()), float(half)


def run_experiment(scenario: Scenario, seeds: int, steps: int, jobs: int, out: Path,
                   progress: bool = True) -> str:
    jobs_list = [(scenario, v, seed, steps) for seed in range(seeds) for v in VARIANTS]
    results: list[RunResult] = []

    def done(r: RunResult) -> None:
        results.append(r)
        if progress:
            print(f"[{len(results)}/{len(jobs_list)}] {r.variant} seed {r.seed}: "
                  f"{r.steps_run} steps, complete={r.complete}", file=sys.stderr, flush=True)

    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for future in as_completed([pool.submit(_run_star, j) for j in jobs_list]):
                done(future.result())
    else:
        for j in jobs_list:
            done(_run_star(j))
    results.sort(key=lambda r: (r.seed, list(VARIANTS).index(r.variant)))
    table = summarize(results)
    write_experiment(out, scenario.name, results, table)
    return table


def _run_star(args: tuple) -> RunResult:
    return run_one(*args)


def summarize(results: list[RunResult]) -> str:
    by = {(r.variant, r.seed): r for r in results}
    seeds = sorted({r.seed for r in results})

    def paired(a: str, b: str, attr: str) -> tuple[float, float]:
        return mean_ci([getattr(by[(a, s)], attr) - getattr(by[(b, s)], attr) for s in seeds])

    def single(v: str, attr: str) -> tuple[float, float]:
        return mean_ci([getattr(by[(v, s)], attr) for s in seeds])

    lines = [f"| quantity ({len(seeds)} seeds) | mean | 95 % CI |", "|---|---|---|"]

    def row(label: str, mc: tuple[float, float], fmt: str = "{:.4f}") -> None:
        lines.append(f"| {label} | {fmt.format(mc[0])} | ± {fmt.format(mc[1])} |")

    row("terrain-std reduction after 200 steps [%] (full)",
        tuple(100 * x for x in single("full", "std_reduction_200")), "{:.1f}")
    row("mean avg. belief, steps 1-200, with conflict resolution",
        single("full", "mean_belief_200"))
    row("  ... without conflict resolution", single("no_conflict", "mean_belief_200"))
    row("  difference (with - without; < 0: faster belief reduction)",
        paired("full", "no_conflict", "mean_belief_200"))
    row("mean bipeds' abs. lateral slope, terrain terms on", single("full", "mean_lateral_slope"))
    row("  ... terrain terms off", single("no_terrain", "mean_lateral_slope"))
    row("  difference (on - off; < 0: gentler paths)",
        paired("full", "no_terrain", "mean_lateral_slope"))
    for v in ("wind_off", "wind_on"):
        who = [by[(v, s)].s1_rescued_by for s in seeds]
        counts = {k: who.count(k) for k in ("quadrotor", "biped", None)}
        lines.append(f"| S1 rescued by, {v} | quadrotor {counts['quadrotor']}, biped "
                     f"{counts['biped']}, not rescued {counts[None]} | |")
    full = [by[("full", s)] for s in seeds]
    done = [r.complete_step for r in full if r.complete]
    lines.append(f"| missions complete (full) | {len(done)} of {len(full)} | |")
    if done:
        lines.append(f"| steps to complete (full), median [min, max] | {int(np.median(done))} "
                     f"[{min(done)}, {max(done)}] | |")
    return "\n".join(lines)
