"""A sweep's table, DIR/runs.csv, written by the client only: one row per (cell, seed),
appended and flushed as runs finish; and runs.parquet made from it."""

from __future__ import annotations

import csv
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sar_viz.runs.files import replaced_atomically
from sar_viz.runs.progress import ProgressSetting
from sar_viz.runs.rundir import RunDirError
from sar_viz.sweeps.cells import cell_text
from sar_viz.sweeps.engine import Backend, ExecuteStats, Outcome, Task, execute, run_progress
from sar_viz.sweeps.measure import METRIC_COLUMNS

__all__ = ["TABLE_NAME", "TIMING_COLUMNS", "TRAILING_COLUMNS", "SweepTable", "TableRun",
           "outcome_row", "run_missing", "table_columns", "write_parquet"]

TRAILING_COLUMNS = ("run_s", "worker", "error")
TIMING_COLUMNS = ("tick_p50_ms", "run_s")
"""Columns that vary from one execution of the same run to the next (with `worker`)."""
TABLE_NAME = "runs.csv"


def table_columns(axis_keys: list[str]) -> list[str]:
    """The table's columns: the axes (in file order), the seed, the run's figures, then
    `TRAILING_COLUMNS`."""
    return [*axis_keys, "seed", *METRIC_COLUMNS, *TRAILING_COLUMNS]


class SweepTable:
    """runs.csv: one row per (cell, seed), appended and flushed as runs finish."""

    def __init__(self, out_dir: Path, columns: list[str], n_axes: int) -> None:
        self.path = Path(out_dir) / TABLE_NAME
        self.columns, self.n_axes = columns, n_axes
        self.rows: dict[tuple[tuple[str, ...], str], dict[str, str]] = {}
        """Rows in the table by key (after `open`)."""
        self._file: Any = None

    def key_of(self, row: dict[str, str]) -> tuple[tuple[str, ...], str]:
        return tuple(row[c] for c in self.columns[: self.n_axes]), row["seed"]

    def check(self, resume: bool) -> list[dict[str, str]]:
        """The rows a sweep may continue from; RunDirError if the table holds runs and this
        is not a resume, or holds another sweep's runs."""
        if not self.path.exists():
            return []
        existing = self._read()
        if existing and not resume:
            raise RunDirError(f"{self.path}: holds {len(existing)} runs of an earlier sweep; "
                              "pass --resume to continue it, or choose another --out")
        return existing

    def open(self, resume: bool) -> None:
        """Start the table: a fresh one, or (resume) the rows already there without the
        failed ones (they run again) and without a row cut short by a kill."""
        kept = [r for r in self.check(resume) if not r["error"]]
        for row in kept:
            self.rows.setdefault(self.key_of(row), row)
        with replaced_atomically(self.path, newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.columns, lineterminator="\n")
            writer.writeheader()
            writer.writerows(self.rows.values())
        self._file = open(self.path, "a", newline="")  # noqa: SIM115 - held while the sweep runs
        self._csv = csv.DictWriter(self._file, fieldnames=self.columns, lineterminator="\n")

    def _read(self) -> list[dict[str, str]]:
        with open(self.path, newline="") as f:
            lines = f.read().splitlines(keepends=True)
        if not lines:
            return []
        if lines and not lines[-1].endswith("\n"):
            lines = lines[:-1]  # a row cut short (the writer was killed mid-line): runs again
        reader = csv.reader(lines)
        header = next(reader, None)
        if header is None:
            return []
        if header != self.columns:
            raise RunDirError(f"{self.path}: its columns ({', '.join(header[:6])}...) are not "
                              f"this sweep's ({', '.join(self.columns[:6])}...); it holds "
                              "another sweep: choose another --out")
        return [dict(zip(header, r, strict=True)) for r in reader if len(r) == len(header)]

    def append(self, row: dict[str, str]) -> bool:
        """Write a row unless its key is in the table already; returns whether it was written."""
        key = self.key_of(row)
        if key in self.rows:
            return False
        self.rows[key] = row
        self._csv.writerow(row)
        self._file.flush()
        return True

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def outcome_row(task: Task, outcome: Outcome) -> dict[str, str]:
    row = {key: cell_text(value) for key, value in task.cell.values}
    row["seed"] = str(task.seed)
    metrics = outcome.result
    for name in METRIC_COLUMNS:
        row[name] = "" if metrics is None else cell_text(getattr(metrics, name))
    row["run_s"] = f"{outcome.run_s:.3f}"
    row["worker"] = outcome.worker
    row["error"] = outcome.error or ""
    return row


def write_parquet(out_dir: Path) -> Path | None:
    """runs.parquet from runs.csv (column types inferred), if pyarrow is installed."""
    try:
        import pyarrow.csv as pa_csv
        import pyarrow.parquet as pq
    except ImportError:
        return None
    path = Path(out_dir) / "runs.parquet"
    table = pa_csv.read_csv(Path(out_dir) / TABLE_NAME,
                            convert_options=pa_csv.ConvertOptions(strings_can_be_null=True))
    pq.write_table(table, path)
    return path


@dataclass(frozen=True)
class TableRun:
    """What `run_missing` did: every task, how many were already in the table, the engine's
    counts, the rows now in the table (in task order) and the files it wrote."""

    total: int
    already: int
    stats: ExecuteStats
    rows: list[dict[str, Any]]
    written: list[Path]


def run_missing(out: Path, table: SweepTable, tasks: Sequence[Task],
                row_of: Callable[[Task, Outcome], dict[str, Any]], backend: Backend,
                fn: Callable[[Task], Any], stop: threading.Event | None,
                progress: ProgressSetting, what: str) -> TableRun:
    """The part `sweep` and `benchmark` share: run the tasks not yet in `table` on `backend`,
    appending one row (`row_of`) per outcome as it arrives, then runs.parquet. `what` begins the
    progress line (`study.toml: 3 cells x 4 seeds`)."""
    todo = [t for t in tasks if t.key not in table.rows]
    by_key = {t.key: t for t in todo}
    if progress:
        print(f"{what} = {len(tasks)} runs; {len(tasks) - len(todo)} in the table, {len(todo)} "
              f"to run ({backend.describe()})", file=sys.stderr, flush=True)

    def record(outcome: Outcome) -> None:
        task = by_key.get(outcome.key)
        if task is not None:
            table.append(row_of(task, outcome))

    try:
        stats = execute(backend, fn, todo, record, stop, run_progress(len(todo), progress))
    finally:
        table.close()
    parquet = write_parquet(out)
    return TableRun(total=len(tasks), already=len(tasks) - len(todo), stats=stats,
                    rows=[table.rows[t.key] for t in tasks if t.key in table.rows],
                    written=[] if parquet is None else [parquet])
