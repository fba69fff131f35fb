"""Which change removed the conflict-resolution effect? (issue 27; docs: Fidelity)

Before the honest-sensing change, conflict resolution made the average belief fall faster
(-0.015 +- 0.009 over steps 1-200); after it, +0.0010 +- 0.0035. This study toggles each of
the changes made then, alone, from today's defaults, and all of them together, and measures the
effect of the consensus phase (on - off, paired by seed) under each:

    python studies/conflict_isolation.py [--seeds 40] [--steps 1000] [--jobs 2]
                                         [--scenario paper_default] [--out DIR]

Writes DIR/runs.csv (one row per run) and DIR/table.md, and prints the table. Each run is
a sweep run (`sar_viz.sweeps.measure.run_cell`: stops when the mission completes, not before
step 200), on a Dask LocalCluster of --jobs workers (1: in this process).

The first change, "no subject" reports that left out the disks around hidden subjects, used
the subjects' true positions; it is not re-created (the simulation never gives the robots what
they could not know), so the "all" row is the old combination without it.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from sar_viz.scenario import load_scenario
from sar_viz.sweeps.cells import Cell, CellBuilder
from sar_viz.sweeps.engine import InProcessBackend, Outcome, Task, execute, run_progress
from sar_viz.sweeps.measure import RunMetrics, run_cell
from sar_viz.sweeps.stats import mean_ci

CHANGES: dict[str, dict[str, Any]] = {
    "belief prior std 1 (before: 0.3)": {"belief.signal_std": 1.0},
    "quadrotors map only on MAPPING (before: always)": {"sensing.quad_terrain_tasks": ["MAPPING"]},
    "no candidate retirement": {"assignment.retire_reached": False},
    "subjects anywhere (min_start_distance_m = 0, before: 8)":
        {"belief.min_start_distance_m": 0.0},
    "consensus = paper (before: due_only)": {"assignment.consensus": "paper"},
}
"""Each change, set back to its reading before the honest-sensing change (or, for the
consensus rule, to the paper's)."""


def configs() -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {"today's defaults": {}}
    out.update(CHANGES)
    everything: dict[str, Any] = {}
    for values in CHANGES.values():
        everything.update(values)
    out["all five together"] = everything
    return out


def cells(scenario_name: str) -> list[Cell]:
    base = load_scenario(scenario_name)
    builder = CellBuilder("conflict isolation study", base)
    out = []
    for name, values in configs().items():
        for on in (True, False):
            pairs = (*values.items(), ("options.conflict_resolution", on))
            sc, options = builder.scenario_and_options(tuple(pairs), name)
            out.append(Cell(index=len(out), values=(("config", name), ("consensus_phase", on)),
                            scenario=sc, options=options))
    return out


def summarize(rows: dict[tuple[str, bool, int], RunMetrics], seeds: list[int]) -> str:
    lines = [f"| change, alone from today's defaults ({len(seeds)} seeds) | effect of the "
             "consensus phase on the mean avg. belief, steps 1-200 (on - off) | its change "
             "from today's effect | missions complete (on / off) | steps to complete (on, "
             "mean of completed) | conflicts in the bids per run (same-target / crossing) | "
             "pairs re-assigned per run |", "|---|---|---|---|---|---|---|"]

    def effect(name: str, s: int) -> float:
        return rows[(name, True, s)].mean_belief_200 - rows[(name, False, s)].mean_belief_200

    for name in configs():
        ok = [s for s in seeds if all((n, on, s) in rows for n in (name, "today's defaults")
                                      for on in (True, False))]
        eff = mean_ci([effect(name, s) for s in ok])
        delta = mean_ci([effect(name, s) - effect("today's defaults", s) for s in ok])
        on = [rows[(name, True, s)] for s in ok]
        off = [rows[(name, False, s)] for s in ok]
        done = [r.complete_step for r in on if r.complete_step is not None]
        steps = mean_ci([float(v) for v in done]) if done else (math.nan, math.nan)
        same = mean_ci([float(r.conflicts_same_target) for r in on])
        cross = mean_ci([float(r.conflicts_crossing) for r in on])
        resolved = mean_ci([float(r.conflicts_resolved) for r in on])
        change = "—" if name == "today's defaults" else f"{delta[0]:+.4f} ± {delta[1]:.4f}"
        lines.append(
            f"| {name} | {eff[0]:+.4f} ± {eff[1]:.4f} | {change} | "
            f"{sum(r.mission_complete for r in on)} / {sum(r.mission_complete for r in off)} of "
            f"{len(ok)} | {steps[0]:.1f} ± {steps[1]:.1f} | {same[0]:.1f} / {cross[0]:.1f} | "
            f"{resolved[0]:.1f} ± {resolved[1]:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="paper_default")
    parser.add_argument("--seeds", type=int, default=40)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/conflict_isolation"))
    args = parser.parse_args(argv)
    seeds = list(range(args.seeds))
    tasks = [Task(cell, seed, args.steps) for seed in seeds for cell in cells(args.scenario)]
    by_key = {t.key: t for t in tasks}
    rows: dict[tuple[str, bool, int], RunMetrics] = {}
    failed: list[str] = []

    def done(outcome: Outcome) -> None:
        task = by_key[outcome.key]
        name, on = task.cell.values[0][1], task.cell.values[1][1]
        if outcome.error is not None:
            failed.append(f"{name}, consensus phase {on}, seed {task.seed}: {outcome.error}")
        else:
            rows[(name, on, task.seed)] = outcome.result

    print(f"conflict isolation: {len(tasks)} runs", file=sys.stderr, flush=True)
    if args.jobs > 1:
        from sar_viz.sweeps.dask_backend import DaskBackend

        with DaskBackend("local", workers=args.jobs) as dask:
            execute(dask, run_cell, tasks, done, progress=run_progress(len(tasks)))
    else:
        execute(InProcessBackend(), run_cell, tasks, done, progress=run_progress(len(tasks)))
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "runs.csv", "w", newline="") as f:
        fields = ["config", "consensus_phase", "seed", *asdict(next(iter(rows.values())))]
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for (name, on, seed), metrics in sorted(rows.items(), key=lambda kv: (kv[0][2],)):
            writer.writerow({"config": name, "consensus_phase": on, "seed": seed,
                             **asdict(metrics)})
    table = summarize(rows, seeds)
    if failed:
        table += "\n\nfailed runs (their seeds are left out of their row):\n" + "\n".join(
            f"- {f}" for f in failed)
    (args.out / "table.md").write_text(table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
