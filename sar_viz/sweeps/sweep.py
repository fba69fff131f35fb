"""Parameter sweeps: a sweep file -> cells x seeds -> one row per run in DIR/runs.csv.

`run_sweep` runs a checked sweep file's missing (cell, seed) pairs and writes the directory;
the parts it is made of, one job each (their names are importable from here too):
  `spec`     the sweep file: read, checked key by key, its axes and seeds (`load_sweep`)
  `cells`    a cell's scenario and options, built and checked by the scenario loader
  `engine`   tasks run on a `Backend` (in this process, or on Dask: `dask_backend`), each
             outcome handed to the client once (`execute`)
  `measure`  one run: a mission measured into its row figures (`run_cell`)
  `table`    runs.csv, written by the client only, and runs.parquet
  `effects`  summary.md: each axis's effect on each metric, 95 % CIs over seeds (`stats`)
  `plots`    plots/: the effects and a two-axis grid's heatmaps

Rows are appended and flushed as runs finish, a run that raised becomes a row with its
`error`, and a key reported twice (a retried run) is written once. A run's figures come from
`summary.MissionMetrics` and depend only on (scenario, cell, seed).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sar_viz.runs.figures import PlotOptions
from sar_viz.runs.progress import ProgressSetting
from sar_viz.runs.rundir import RunDirLock
from sar_viz.runs.stop import stop_signals
from sar_viz.sweeps.cells import OPTION_NAMES, Cell, CellBuilder, cell_text
from sar_viz.sweeps.effects import SUMMARY_METRICS, Effects, Heatmap, sweep_summary
from sar_viz.sweeps.engine import (
    Backend,
    ExecuteStats,
    InProcessBackend,
    Outcome,
    Task,
    execute,
    guarded,
    one_line,
    run_progress,
)
from sar_viz.sweeps.errors import ExperimentError, SweepError
from sar_viz.sweeps.measure import METRIC_COLUMNS, RunMetrics, measure, run_cell
from sar_viz.sweeps.plots import write_sweep_plots
from sar_viz.sweeps.spec import TOP_KEYS, Axis, Sweep, load_sweep, sweep_from_dict
from sar_viz.sweeps.table import (
    TABLE_NAME,
    TIMING_COLUMNS,
    TRAILING_COLUMNS,
    SweepTable,
    outcome_row,
    run_missing,
    write_parquet,
)

ProgressLine = run_progress
"""The former name of a sweep's progress bar (`engine.run_progress`)."""

__all__ = ["METRIC_COLUMNS", "OPTION_NAMES", "SUMMARY_METRICS", "TABLE_NAME", "TIMING_COLUMNS",
           "TOP_KEYS", "TRAILING_COLUMNS", "Axis", "Backend", "Cell", "CellBuilder", "Effects",
           "ExecuteStats", "ExperimentError", "Heatmap", "InProcessBackend", "Outcome",
           "ProgressLine", "RunMetrics", "Sweep", "SweepError", "SweepReport", "SweepTable",
           "Task", "cell_text", "execute", "guarded", "load_sweep", "measure", "one_line",
           "outcome_row", "preflight", "run_cell", "run_progress", "run_sweep", "stop_signals",
           "sweep_from_dict", "sweep_summary", "write_parquet", "write_sweep_plots"]


@dataclass
class SweepReport:
    """What `run_sweep` did."""

    out: Path
    """The output directory."""
    total: int
    """Runs in the sweep."""
    already: int
    """Runs that were in the table already (`--resume`)."""
    stats: ExecuteStats
    """This session's runs."""
    written: list[Path]
    """Files written besides runs.csv."""

    @property
    def interrupted(self) -> bool:
        return self.stats.interrupted


def preflight(sweep: Sweep, out: Path, resume: bool) -> None:
    """What `run_sweep` would refuse, checked before a cluster is started for it: a table
    that is not this sweep's to continue, a directory another process is writing."""
    SweepTable(Path(out), sweep.columns(), len(sweep.axes)).check(resume)
    if Path(out).is_dir():
        lock = RunDirLock(Path(out))
        lock.acquire()
        lock.release()


def run_sweep(sweep: Sweep, out: Path, backend: Backend, resume: bool = False,
              progress: ProgressSetting = True, stop: threading.Event | None = None,
              fn: Callable[[Task], Any] = run_cell,
              plots: PlotOptions | None = None) -> SweepReport:
    """Run the sweep's missing (cell, seed) pairs on `backend` into `out` (locked meanwhile):
    runs.csv as runs finish, then runs.parquet, summary.md and plots/ (also when stopped; in
    the formats of `plots`, default PNG at 300 dpi and PDF).
    `progress`: a line on stderr saying what runs where, and a bar if stderr is a terminal
    ("always": even if not)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = RunDirLock(out)
    lock.acquire()
    try:
        table = SweepTable(out, sweep.columns(), len(sweep.axes))
        table.open(resume)
        run = run_missing(out, table, sweep.tasks(), outcome_row, backend, fn, stop, progress,
                          f"{sweep.source}: {len(sweep.cells)} cells x {len(sweep.seeds)} seeds")
        stats, rows, written = run.stats, run.rows, list(run.written)
        text, effects, heatmap = sweep_summary(sweep, rows, interrupted=stats.interrupted)
        (out / "summary.md").write_text(text)
        written.append(out / "summary.md")
        if rows:
            written += write_sweep_plots(out / "plots", effects, heatmap, plots)
        return SweepReport(out=out, total=run.total, already=run.already, stats=stats,
                           written=written)
    finally:
        lock.release()
