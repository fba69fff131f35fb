"""A run directory's metrics.csv: its columns, a step's row, and the columns read back.

One row per step, written and flushed as the run goes (`sar_viz.runs.rundir.RunWriter`); the
plots (`sar_viz.runs.plots`) read the columns back.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from sar_viz.config import Scenario
from sar_viz.kinds import profile
from sar_viz.record import StepRecord

__all__ = ["metrics_columns", "metrics_row", "read_metrics"]


def metrics_columns(scenario: Scenario) -> list[str]:
    """CSV columns: the fixed ones, one lateral-slope column per walking robot (the bipeds),
    then timings, tasks, automaton states and what each automaton waits for (the plots'
    timeline labels each state with it)."""
    walkers = [r.id for r in scenario.robots if profile(r.kind).walks_on_terrain]
    return (
        ["step", "t_s", "avg_belief", "avg_terrain_std", "n_terrain_points", "n_belief_points"]
        + [f"lateral_slope_{b}" for b in walkers]
        + ["mpc_status", "mpc_ms", "tick_ms"]
        + [f"task_{r.id}" for r in scenario.robots]
        + [f"automaton_{s.id}" for s in scenario.subjects]
        + [f"waiting_for_{s.id}" for s in scenario.subjects]
    )


def metrics_row(record: StepRecord) -> dict[str, Any]:
    row: dict[str, Any] = {
        "step": record.step,
        "t_s": round(record.t_s, 6),
        "avg_belief": record.metrics.avg_belief,
        "avg_terrain_std": record.metrics.avg_terrain_std,
        "n_terrain_points": record.metrics.n_terrain_points,
        "n_belief_points": record.metrics.n_belief_points,
        "mpc_status": record.mpc_status,
        "mpc_ms": round(record.stage_ms.get("mpc", 0.0), 3),
        "tick_ms": round(record.stage_ms.get("tick", 0.0), 3),
    }
    for robot in record.robots:
        if profile(robot.kind).walks_on_terrain:
            row[f"lateral_slope_{robot.id}"] = robot.lateral_slope
        row[f"task_{robot.id}"] = robot.task
    for subject in record.subjects:
        row[f"automaton_{subject.id}"] = subject.automaton_state
        row[f"waiting_for_{subject.id}"] = subject.automaton_waiting_for
    return row


def read_metrics(path: Path) -> dict[str, list[Any]]:
    """Columns of a metrics.csv, numbers parsed where they parse."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    columns: dict[str, list[Any]] = {}
    for row in rows:
        for key, value in row.items():
            columns.setdefault(key, []).append(_parse(value))
    return columns


def _parse(value: str) -> Any:
    try:
        return int(value)
    except ValueError:
        pass
    try:
        return float(value)
    except ValueError:
        return value
