"""`run_benchmark`: a checked suite's missing runs on the sweep engine, then the leaderboard.

The runs go through the sweep's parts unchanged: `engine.execute` on a `Backend` (this
process, or Dask: `dask_backend`), a run that raised as a row with its error, a run reported
twice written once, `table.SweepTable` for runs.csv (appended and flushed as runs finish,
`--resume` keeping the done rows), the run directory's lock. Then, from runs.csv's rows of
the suite's runs: leaderboard.csv, leaderboard.md and the figures (also when stopped).
"""

from __future__ import annotations

import csv
import math
import threading
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from sar_viz.runs.figures import PlotOptions
from sar_viz.runs.files import replaced_atomically
from sar_viz.runs.progress import ProgressSetting
from sar_viz.runs.rundir import RunDirLock
from sar_viz.sweeps.benchmark.leaderboard import LEADERBOARD_COLUMNS, csv_row, leaderboard
from sar_viz.sweeps.benchmark.measure import AXIS_COLUMNS, RUN_COLUMNS, TABLE_COLUMNS, run_method
from sar_viz.sweeps.benchmark.plots import write_benchmark_plots
from sar_viz.sweeps.benchmark.report import leaderboard_markdown
from sar_viz.sweeps.benchmark.suite import Suite
from sar_viz.sweeps.cells import cell_text
from sar_viz.sweeps.engine import Backend, ExecuteStats, Outcome, Task
from sar_viz.sweeps.table import SweepTable, run_missing

__all__ = ["BenchmarkReport", "benchmark_row", "preflight", "run_benchmark"]


@dataclass
class BenchmarkReport:
    """What `run_benchmark` did."""

    out: Path
    total: int
    """Runs in the suite."""
    already: int
    """Runs that were in the table already (`--resume`)."""
    stats: ExecuteStats
    """This session's runs."""
    written: list[Path]
    """Files written besides runs.csv."""

    @property
    def interrupted(self) -> bool:
        return self.stats.interrupted


def _table(out: Path) -> SweepTable:
    return SweepTable(Path(out), list(TABLE_COLUMNS), len(AXIS_COLUMNS))


def preflight(out: Path, resume: bool) -> None:
    """What `run_benchmark` would refuse, checked before a cluster is started for it: a table
    of runs without --resume, another sweep's table, a directory another process writes."""
    _table(out).check(resume)
    if Path(out).is_dir():
        lock = RunDirLock(Path(out))
        lock.acquire()
        lock.release()


def benchmark_row(task: Task, outcome: Outcome) -> dict[str, str]:
    """A run's row of runs.csv."""
    row = {key: cell_text(value) for key, value in task.cell.values}
    row["seed"] = str(task.seed)
    figures = asdict(outcome.result) if outcome.result is not None else {}
    for name in RUN_COLUMNS:
        value = figures.get(name)
        missing = value is None or (isinstance(value, float) and math.isnan(value))
        row[name] = "" if missing else cell_text(value)
    row["run_s"] = f"{outcome.run_s:.3f}"
    row["worker"] = outcome.worker
    row["error"] = outcome.error or ""
    return row


def run_benchmark(suite: Suite, out: Path, backend: Backend, resume: bool = False,
                  progress: ProgressSetting = True, stop: threading.Event | None = None,
                  plots: PlotOptions | None = None, command: str = "sar-viz benchmark",
                  fn: Callable[[Task], Any] = run_method) -> BenchmarkReport:
    """Run the suite's missing (cell, seed) pairs on `backend` into `out` (locked meanwhile):
    runs.csv as runs finish, then runs.parquet (with pyarrow), leaderboard.csv,
    leaderboard.md (which quotes `command`) and plots/. `fn` is the run function (tests)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = RunDirLock(out)
    lock.acquire()
    try:
        table = _table(out)
        table.open(resume)
        run = run_missing(out, table, suite.tasks(), benchmark_row, backend, fn, stop, progress,
                          f"{suite.source}: {len(suite.scenarios)} scenarios x "
                          f"{len(suite.methods)} methods x {len(suite.seeds)} seeds")
        stats, rows, written = run.stats, run.rows, list(run.written)
        entries = leaderboard(suite, rows)
        with replaced_atomically(out / "leaderboard.csv", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(LEADERBOARD_COLUMNS),
                                    lineterminator="\n")
            writer.writeheader()
            writer.writerows(csv_row(e) for e in entries)
        failures = [f"{r['scenario']} / {r['search']} + {r['motion']} / seed {r['seed']}: "
                    f"{r['error']}" for r in rows if r["error"]]
        with replaced_atomically(out / "leaderboard.md") as f:
            f.write(leaderboard_markdown(suite, entries, failures, command,
                                         interrupted=stats.interrupted))
        written += [out / "leaderboard.csv", out / "leaderboard.md"]
        if any(e.runs for e in entries):
            written += write_benchmark_plots(out / "plots", entries, plots)
        return BenchmarkReport(out=out, total=run.total, already=run.already, stats=stats,
                               written=written)
    finally:
        lock.release()
