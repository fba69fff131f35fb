"""The paper's comparisons (Sec. VII) over many seeds, with 95 % confidence intervals.

Each seed runs eight variants of the same mission (same terrain, belief and subjects), each but
the last one switch away from `full`, so each effect is measured on its own:
  full                everything on, wind from the scenario
  no_conflict         consensus phase off                        -> average belief (Fig. 5a)
  no_traversability   traversability score S_t off               -> bipeds' lateral slopes
  no_slope_cost       the MPC's lateral-slope cost off           -> bipeds' lateral slopes
  no_terrain          both off (the paper's comparison, Fig. 5b) -> bipeds' lateral slopes
  paper_slope_weight  the MPC slope term at the paper's unit weight (ours: 10)
  wind_mid            wind rises at S1 right after it is found    -> the hand-over (Fig. 5e)
  paper_literal       every departure with a literal reading set to it (VARIANTS)
Effects are paired differences over seeds (mean, Student-t 95 % CI); a yes/no outcome over
seeds (mission complete, S1 rescued by the quadrotor, handed to the bipeds) is a count with its
95 % Wilson score interval (`sar_viz.sweeps.stats.wilson_interval`).

It is a preset sweep: one cell per variant, run by the sweep engine (`sar_viz.sweeps.engine`) in
this process (`jobs = 1`) or on a Dask LocalCluster of `jobs` workers; the intervals are
`sar_viz.sweeps.stats.mean_ci`'s.
"""

from __future__ import annotations

import csv
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sar_viz.config import Scenario
from sar_viz.mission import MissionOptions
from sar_viz.runs.figures import PlotOptions
from sar_viz.runs.progress import ProgressSetting
from sar_viz.sweeps.cells import Cell, CellBuilder
from sar_viz.sweeps.engine import Backend, InProcessBackend, Outcome, Task, execute, run_progress
from sar_viz.sweeps.errors import ExperimentError
from sar_viz.sweeps.measure import measure
from sar_viz.sweeps.plots import write_experiment_panels
from sar_viz.sweeps.stats import mean_ci, wilson_interval

__all__ = ["VARIANTS", "RunResult", "literal_slope_values", "mean_ci", "run_experiment",
           "run_one", "run_variant", "summarize", "variant", "variant_cells", "write_experiment"]

VARIANTS: dict[str, dict[str, Any]] = {
    "full": {},
    "no_conflict": {"options.conflict_resolution": False},
    "no_traversability": {"options.traversability": False},
    "no_slope_cost": {"options.slope_cost": False},
    "no_terrain": {"options.traversability": False, "options.slope_cost": False},
    "paper_slope_weight": {"mpc.slope_weight": 1.0},
    "wind_mid": {"options.wind_mid": True},
    "paper_literal": {
        "assignment.consensus": "paper",        # Sec. V-A2: both robots of a pair re-optimized
        "assignment.retire_reached": False,     # the paper never retires a candidate
        "mpc.heading_weight": 0.0,              # the paper's cost has no heading term
        "mpc.solver": "ipopt",                  # the paper's solver
    },
}
"""Each variant as sweep axis values (`options.<name>` or a scenario key path), applied to the
experiment's scenario by the sweep's own cell builder (and so checked like a sweep file).
`paper_literal` also takes the two values of `literal_slope_values` (they depend on the
scenario's sigma_f)."""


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
    s1_found_step: int | None = None
    s1_picked_up_step: int | None = None
    s1_rescued_step: int | None = None
    mean_lateral_slope_search: float | None = None
    """The bipeds' mean |lateral slope| on the steps they searched (where S_t acts)."""
    conflicts_same_target: int = 0
    conflicts_crossing: int = 0
    conflicts_resolved: int = 0
    """The run's conflict counts (`ConflictCounts`)."""


def literal_slope_values(scenario: Scenario) -> dict[str, float]:
    """The paper's slope terms read literally. Its Eq. 10 prints the terrain gradient with an
    extra factor sigma_f^2 (we use the true derivative, docs/choices.md); S_t is linear in the
    gradient and the MPC's slope cost quadratic, so that factor is exactly a biped w_t times
    sigma_f^2 and an MPC slope weight of 1 (the paper's) times sigma_f^4. The observation O_E2
    keeps the true derivative: it is a sensing threshold, not part of the method."""
    s2 = scenario.terrain_gp.signal_std_m ** 2
    return {"assignment.biped.w_t": scenario.assignment.biped.w_t * s2,
            "mpc.slope_weight": 1.0 * s2 * s2}


def variant(scenario: Scenario, name: str) -> tuple[Scenario, MissionOptions]:
    """The scenario and mission options of one variant of `scenario`."""
    builder = CellBuilder(f"experiment variant {name!r}", scenario)
    values = dict(VARIANTS[name])
    if name == "paper_literal":
        values |= literal_slope_values(scenario)
    return builder.scenario_and_options(tuple(values.items()), f"variant {name}")


def run_one(scenario: Scenario, variant_name: str, seed: int, steps: int) -> RunResult:
    """One variant of `scenario` with one seed (`scenario` is the experiment's base)."""
    sc, options = variant(scenario, variant_name)
    return _result(sc, options, variant_name, seed, steps)


def _result(scenario: Scenario, options: MissionOptions, variant_name: str, seed: int,
            steps: int) -> RunResult:
    # Steps on past completion (everyone searches) until the 200-step comparisons are
    # measured, so a variant that finishes early is not frozen at its last values.
    metrics = measure(scenario, options, seed, steps)
    s1 = metrics.subjects[scenario.subjects[0].id]
    return RunResult(
        variant=variant_name, seed=seed, steps_run=metrics.steps_run,
        complete=metrics.complete_step is not None, complete_step=metrics.complete_step,
        mean_belief_200=metrics.mean_belief_comparison(),
        belief_curve=tuple(metrics.curve(metrics.belief)),
        terrain_std_curve=tuple(metrics.curve(metrics.terrain_std)),
        std_reduction_200=metrics.std_reduction_comparison(),
        mean_lateral_slope=metrics.pooled_lateral_slope(),
        s1_rescued_by=metrics.rescued_by(scenario.subjects[0].id),
        tick_ms_p50=metrics.tick_p50_p99()[0],
        s1_found_step=s1.found_step, s1_picked_up_step=s1.picked_up_step,
        s1_rescued_step=s1.rescued_step,
        mean_lateral_slope_search=metrics.search_lateral_slope(),
        conflicts_same_target=metrics.conflicts.same_target,
        conflicts_crossing=metrics.conflicts.crossing,
        conflicts_resolved=metrics.conflicts.resolved,
    )


def variant_cells(scenario: Scenario) -> list[Cell]:
    """The preset sweep's cells: one per variant (axis `variant`)."""
    cells = []
    for i, name in enumerate(VARIANTS):
        sc, options = variant(scenario, name)
        cells.append(Cell(index=i, values=(("variant", name),), scenario=sc, options=options))
    return cells


def run_variant(task: Task) -> RunResult:
    """The preset's run function (on a worker): the task's variant, already built."""
    return _result(task.cell.scenario, task.cell.options, str(task.cell.values[0][1]),
                   task.seed, task.steps)


def run_experiment(scenario: Scenario, seeds: int, steps: int, jobs: int, out: Path,
                   progress: ProgressSetting = True, backend: Backend | None = None,
                   plots: PlotOptions | None = None) -> str:
    """Every variant x seeds 0..seeds-1 on the sweep engine: in this process (`jobs` 1) or on
    a Dask LocalCluster of `jobs` workers (or on `backend`); writes table.md, runs.csv and the
    panels (in the formats of `plots`; default PNG at 300 dpi and PDF) into `out` and returns
    the table."""
    tasks = [Task(cell, seed, steps) for seed in range(seeds) for cell in variant_cells(scenario)]
    results: list[RunResult] = []
    failures: list[str] = []

    def done(outcome: Outcome) -> None:
        if outcome.error is not None:
            failures.append(f"{outcome.key[0][0]} seed {outcome.key[1]}: {outcome.error}")
            if progress:
                print(f"run failed: {failures[-1]}", file=sys.stderr, flush=True)
        else:
            results.append(outcome.result)

    def run_on(engine: Backend) -> None:
        if progress:
            print(f"experiment: {len(tasks)} runs ({engine.describe()})", file=sys.stderr,
                  flush=True)
        execute(engine, run_variant, tasks, done,
                progress=run_progress(len(tasks), progress))

    if backend is not None:
        run_on(backend)
    elif jobs > 1:
        from sar_viz.sweeps.dask_backend import DaskBackend

        with DaskBackend("local", workers=jobs) as dask:
            run_on(dask)
    else:
        run_on(InProcessBackend())
    # a seed with a failed variant has no paired differences: the table uses whole seeds
    whole = {s for s in range(seeds)
             if sum(r.seed == s for r in results) == len(VARIANTS)}
    results = [r for r in results if r.seed in whole]
    if not results:
        raise ExperimentError("every seed had a failed run: " + "; ".join(failures[:3]))
    results.sort(key=lambda r: (r.seed, list(VARIANTS).index(r.variant)))
    table = summarize(results)
    if failures:
        table += (f"\n\n{len(failures)} run(s) failed; their seeds are left out of the table:\n"
                  + "\n".join(f"- {f}" for f in failures))
    write_experiment(out, scenario.name, results, table, step_s=scenario.mpc.step_s,
                     plots=plots)
    return table


def summarize(results: list[RunResult]) -> str:
    """The table: each figure and each effect (paired over seeds) with its 95 % CI (a count of
    seeds with an outcome: the Wilson score interval of its proportion)."""
    by = {(r.variant, r.seed): r for r in results}
    seeds = sorted({r.seed for r in results})

    def paired(a: str, b: str, attr: str) -> tuple[float, float]:
        return mean_ci([_num(getattr(by[(a, s)], attr)) - _num(getattr(by[(b, s)], attr))
                        for s in seeds])

    def single(v: str, attr: str) -> tuple[float, float]:
        return mean_ci([_num(getattr(by[(v, s)], attr)) for s in seeds])

    lines = [f"| quantity ({len(seeds)} seeds) | mean | 95 % CI |", "|---|---|---|"]

    def row(label: str, mc: tuple[float, float], fmt: str = "{:.4f}") -> None:
        lines.append(f"| {label} | {fmt.format(mc[0])} | ± {fmt.format(mc[1])} |")

    def percent(mc: tuple[float, float]) -> tuple[float, float]:
        return 100 * mc[0], 100 * mc[1]

    row("terrain-std reduction after 200 steps [%] (full)",
        percent(single("full", "std_reduction_200")), "{:.1f}")
    row("mean avg. belief, steps 1-200, with conflict resolution",
        single("full", "mean_belief_200"))
    row("  ... without conflict resolution", single("no_conflict", "mean_belief_200"))
    row("  difference (with - without; < 0: faster belief reduction)",
        paired("full", "no_conflict", "mean_belief_200"))
    row("conflicts per run in the bids (same target + crossing), full",
        mean_ci([float(by[("full", s)].conflicts_same_target
                       + by[("full", s)].conflicts_crossing) for s in seeds]), "{:.1f}")
    row("  ... of which same-target", single("full", "conflicts_same_target"), "{:.1f}")
    row("  pairs re-assigned by the consensus phase per run", single("full", "conflicts_resolved"),
        "{:.1f}")
    row("mean bipeds' abs. lateral slope, full", single("full", "mean_lateral_slope"))
    for other, what in (("no_traversability", "the traversability score S_t"),
                        ("no_slope_cost", "the MPC slope cost (weight 10)"),
                        ("no_terrain", "both terms (the paper's comparison)")):
        row(f"  effect of {what}: full - {other} (< 0: gentler paths)",
            paired("full", other, "mean_lateral_slope"))
    row("  effect of the MPC slope cost at the paper's unit weight: paper_slope_weight - "
        "no_slope_cost", paired("paper_slope_weight", "no_slope_cost", "mean_lateral_slope"))
    row("mean bipeds' abs. lateral slope while searching, full",
        single("full", "mean_lateral_slope_search"))
    for other, what in (("no_traversability", "S_t"), ("no_terrain", "both terms")):
        row(f"  effect of {what} while searching: full - {other}",
            paired("full", other, "mean_lateral_slope_search"))
    for v in ("full", "wind_mid"):
        who = [by[(v, s)].s1_rescued_by for s in seeds]
        counts = {k: who.count(k) for k in ("quadrotor", "biped", None)}
        lines.append(f"| S1 rescued by, {v} | quadrotor {counts['quadrotor']}, biped "
                     f"{counts['biped']}, not rescued {counts[None]} | quadrotor "
                     f"{_wilson(counts['quadrotor'], len(seeds))}, biped "
                     f"{_wilson(counts['biped'], len(seeds))}, not rescued "
                     f"{_wilson(counts[None], len(seeds))} |")
    # wind_mid raises the wind in the step S1 is found, so every S1 found before its pick-up
    # (always: it is picked up later) must be handed to the bipeds
    mid = [by[("wind_mid", s)] for s in seeds]
    found = [r for r in mid if r.s1_found_step is not None]
    handed = [r for r in found if r.s1_rescued_by == "biped"]
    lines.append(f"| wind_mid: S1 found, then handed to the bipeds | {len(handed)} of "
                 f"{len(found)} seeds where S1 was found | {_wilson(len(handed), len(found))} |")
    both = [s for s in seeds if by[("wind_mid", s)].s1_rescued_step is not None
            and by[("full", s)].s1_rescued_step is not None]
    cost = mean_ci([float(by[("wind_mid", s)].s1_rescued_step or 0)
                    - float(by[("full", s)].s1_rescued_step or 0) for s in both])
    row(f"  hand-over cost: S1 rescued step, wind_mid - full ({len(both)} seeds) [steps]", cost,
        "{:.0f}")
    for v in ("full", "paper_literal"):
        runs = [by[(v, s)] for s in seeds]
        done = [r.complete_step for r in runs if r.complete and r.complete_step is not None]
        lines.append(f"| missions complete ({v}) | {len(done)} of {len(runs)} | "
                     f"{_wilson(len(done), len(runs))} |")
        if done:
            lines.append(f"| steps to complete ({v}; the {len(done)} of {len(runs)} completed), "
                         f"median [min, max] | {int(np.median(done))} [{min(done)}, "
                         f"{max(done)}] | |")
    for attr, label in (("mean_belief_200", "mean avg. belief, steps 1-200"),
                        ("mean_lateral_slope_search", "bipeds' lateral slope while searching"),
                        ("std_reduction_200", "terrain-std reduction after 200 steps")):
        row(f"paper_literal - full: {label}", paired("paper_literal", "full", attr))
    return "\n".join(lines)


def _wilson(successes: int, trials: int) -> str:
    """A count's 95 % Wilson score interval of the proportion, as the table shows it."""
    if trials == 0:
        return "-"
    low, high = wilson_interval(successes, trials)
    return f"Wilson [{low:.2f}, {high:.2f}]"


def _num(value: float | None) -> float:
    return math.nan if value is None else float(value)


def write_experiment(out: Path, scenario_name: str, results: list[RunResult], table: str,
                     step_s: float | None = None, plots: PlotOptions | None = None) -> None:
    """An experiment directory: table.md, runs.csv (one row per run, its scalar fields) and the
    figure panels (`plots.write_experiment_panels`; `step_s`: D [s] for their time axis)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(f"# {scenario_name}\n\n{table}\n")
    scalar = [k for k, v in asdict(results[0]).items() if not isinstance(v, (list, tuple))]
    with open(out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=scalar)
        w.writeheader()
        for r in results:
            w.writerow({k: getattr(r, k) for k in scalar})
    write_experiment_panels(out, results, step_s, plots)
