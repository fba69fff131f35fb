"""Run directories: the lock that claims one, the next free one, and the writer that fills it
(metrics.csv, events.jsonl, summary.json, scenario.toml and, on request, plots/).

Rows are written and flushed as the run goes, so an interrupted run keeps what it did; `close()`
writes the summary and says whether the run was interrupted.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from sar_viz.config import Scenario
from sar_viz.loop import Observer
from sar_viz.record import MissionView, StepRecord
from sar_viz.runs.figures import PlotOptions
from sar_viz.runs.metrics_csv import metrics_columns, metrics_row
from sar_viz.runs.plots import write_plots
from sar_viz.summary import COMPARISON_STEPS, MissionMetrics

__all__ = ["LOCK_NAME", "RUN_FILES", "RunDirError", "RunDirLock", "RunSummary", "RunWriter",
           "event_dict", "fresh_run_dir", "holds_run"]


class RunDirError(OSError):
    """A run directory that cannot be used now; the message is one line naming it and why."""


RUN_FILES = ("metrics.csv", "events.jsonl", "summary.json", "scenario.toml", "plots",
             "statelog.bin", "commands.jsonl")
"""What a run writes into its directory (and what `--overwrite` replaces; nothing else is
touched)."""
LOCK_NAME = ".sar_viz-run.lock"
"""Held (with the writer's pid) while a run writes its directory."""


def holds_run(out_dir: Path) -> bool:
    """The directory holds (part of) an earlier run."""
    return any((Path(out_dir) / name).exists() for name in RUN_FILES[:3])


def fresh_run_dir(base: Path) -> Path:
    """`base`, or `base-2`, `base-3`, ... : the first that holds no run and is not locked, so
    rerunning a command with a default output folder just works."""
    candidate, k = Path(base), 1
    while holds_run(candidate) or (candidate / LOCK_NAME).exists():
        k += 1
        candidate = Path(f"{base}-{k}")
    return candidate


class RunDirLock:
    """An exclusive claim on a run directory: a lock file created with O_EXCL holding the pid.

    A lock left by a process that no longer exists (killed with SIGKILL) is taken over."""

    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / LOCK_NAME
        self._held = False

    def acquire(self) -> None:
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pid = self._owner()
                if pid is not None and _alive(pid):
                    raise RunDirError(
                        f"{self.path.parent}: another run (pid {pid}) is writing this "
                        "directory; choose another --out") from None
                self.path.unlink(missing_ok=True)  # stale: its writer is gone
                continue
            with os.fdopen(fd, "w") as f:
                f.write(f"{os.getpid()}\n")
            self._held = True
            return
        raise RunDirError(f"{self.path.parent}: could not lock the directory")

    def _owner(self) -> int | None:
        try:
            return int(self.path.read_text().strip() or "0") or None
        except (OSError, ValueError):
            return None

    def release(self) -> None:
        if self._held:
            self.path.unlink(missing_ok=True)
            self._held = False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def event_dict(event: Any) -> dict[str, Any]:
    return {k: v for k, v in asdict(event).items() if v is not None}


@dataclass
class RunSummary:
    """What summary.json holds; filled in by `RunWriter` as records arrive."""

    scenario: str
    seed: int
    options: dict[str, Any]
    steps_run: int = 0
    subjects: dict[str, dict[str, Any]] = field(default_factory=dict)
    mission_complete: bool = False
    interrupted: bool = False
    stop_signal: str | None = None
    """The signal that ended an interrupted run (SIGINT, SIGTERM, SIGHUP)."""
    terrain_std_initial: float | None = None
    terrain_std_final: float | None = None
    terrain_std_reduction: float | None = None
    """(initial - final) / initial of the average terrain std."""
    terrain_std_reduction_at_200: float | None = None
    mean_abs_lateral_slope: dict[str, float | None] = field(default_factory=dict)
    avg_belief_initial: float | None = None
    avg_belief_final: float | None = None
    tick_ms_p50: float | None = None
    tick_ms_p99: float | None = None


class RunWriter(Observer):
    """Writes one run directory incrementally; a loop observer (`sar_viz.loop`), or a context
    manager fed with `write(record)`."""

    def __init__(self, out_dir: Path, scenario: Scenario, scenario_toml: str, seed: int,
                 options: dict[str, Any], overwrite: bool = False,
                 plots: PlotOptions | None = None) -> None:
        """Claims `out_dir` for this run: RunDirError if another run is writing it, or if it
        holds an earlier run and `overwrite` is False (with it, the earlier run's files are
        replaced; nothing else in the directory is touched). `plots`: `close()` draws the
        plots/ panels of a run that was not interrupted, in these formats (None: no plots)."""
        self.plots = plots
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._lock = RunDirLock(self.out_dir)
        self._lock.acquire()
        try:
            if holds_run(self.out_dir):
                if not overwrite:
                    raise RunDirError(f"{self.out_dir}: holds an earlier run; pass --overwrite "
                                      "to replace it, or choose another --out")
                for name in RUN_FILES:
                    old = self.out_dir / name
                    if old.is_dir():
                        shutil.rmtree(old)
                    else:
                        old.unlink(missing_ok=True)
        except BaseException:
            self._lock.release()
            raise
        (self.out_dir / "scenario.toml").write_text(scenario_toml)
        self._columns = metrics_columns(scenario)
        self._csv_file = open(self.out_dir / "metrics.csv", "w", newline="")  # noqa: SIM115
        self._csv = csv.DictWriter(self._csv_file, fieldnames=self._columns)
        self._csv.writeheader()
        self._events_file = open(self.out_dir / "events.jsonl", "w")  # noqa: SIM115
        self.summary = RunSummary(scenario=scenario.name, seed=seed, options=options)
        self.metrics = MissionMetrics(scenario)
        """The run's summary figures, computed where every other summary computes them."""
        self.summary.subjects = self.metrics.subject_dicts()

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        # any exception cut the run short: the summary says it did not run to its end
        self.close(interrupted=exc_type is not None)

    # -- observer ---------------------------------------------------------------------------------
    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        self.write(record)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        self.write(record)

    def on_end(self, mission: MissionView, interrupted: bool) -> None:
        self.close(interrupted=interrupted)

    # -- writing ----------------------------------------------------------------------------------
    def write(self, record: StepRecord) -> None:
        self._csv.writerow(metrics_row(record))
        self._csv_file.flush()
        for event in record.events:
            self._events_file.write(json.dumps(event_dict(event)) + "\n")
        self._events_file.flush()
        self.metrics.add(record)

    def close(self, interrupted: bool = False, stop_signal: str | None = None) -> RunSummary:
        """Write summary.json (and the plots), then let other runs use the directory."""
        if self._csv_file.closed:
            return self.summary
        s, m = self.summary, self.metrics
        s.interrupted = interrupted
        s.stop_signal = stop_signal
        s.steps_run = m.steps_run
        s.subjects = m.subject_dicts()
        s.mission_complete = m.complete_at_end
        if m.terrain_std:
            s.terrain_std_initial, s.terrain_std_final = m.terrain_std[0], m.terrain_std[-1]
            s.avg_belief_initial, s.avg_belief_final = m.belief[0], m.belief[-1]
        s.terrain_std_reduction = m.std_reduction()
        s.terrain_std_reduction_at_200 = m.std_reduction_at(COMPARISON_STEPS)
        s.mean_abs_lateral_slope = m.mean_abs_lateral_slope()
        if m.tick_ms:
            s.tick_ms_p50, s.tick_ms_p99 = m.tick_p50_p99()
        self._csv_file.close()
        self._events_file.close()
        try:
            (self.out_dir / "summary.json").write_text(json.dumps(asdict(s), indent=2) + "\n")
            if self.plots is not None and not interrupted:
                write_plots(self.out_dir, self.plots)
        finally:
            self._lock.release()
        return s
