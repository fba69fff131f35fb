"""Run directories: the lock that claims one, the next free one, and the writer that fills it
(metrics.csv, events.jsonl, summary.json, scenario.toml and, on request, plots/).

Rows are written as the run goes, each step's row and events whole or not at all
(`append_file`), so an interrupted run keeps what it did, and a run whose disk filled up ends
at its last whole step; `close()` writes the summary and says whether the run was interrupted
and why.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import os
import re
import secrets
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from sar_viz.config import Scenario
from sar_viz.loop import Observer
from sar_viz.record import MissionView, StepRecord
from sar_viz.runs.append_file import AppendFile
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
"""Held while a run writes its directory: `<pid> <start> <token>`, the writer's pid, its start
time (/proc/<pid>/stat, `-` where there is no /proc) and a random token."""
MAX_PID = 2**31 - 1
"""Largest pid a lock may name (pid_t); a larger number is no process's."""
LOCK_READ_BYTES = 256
"""A lock is read up to this many bytes (`<pid> <start> <token>` takes ~50)."""
LOCK_WRITE_GRACE_S = 10.0
"""An empty lock this young is being written (created, not yet filled) and is respected."""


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
    """An exclusive claim on a run directory: a lock file created with O_EXCL holding the
    writer's pid, its start time and a random token.

    A lock whose writer is gone is taken over: its pid names no process, or a process that
    started at another time than the writer did (the pid was reused), or (a lock holding only a
    pid, as older versions wrote) a process that is no sar-viz; so is a lock that holds no pid
    at all. Where there is no /proc, a live pid is taken for the writer."""

    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / LOCK_NAME
        self._held = False
        self._token = secrets.token_hex(8)

    def acquire(self) -> None:
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                seen = self._read()
                if seen is None:
                    continue  # gone meanwhile
                holder = _holder(seen, self.path)
                if holder is not None:
                    raise RunDirError(
                        f"{self.path.parent}: another run ({holder}) is writing this "
                        "directory; choose another --out") from None
                if self._read() == seen:  # stale, and still the same lock: take it over
                    self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                f.write(f"{os.getpid()} {_start_time(os.getpid()) or '-'} {self._token}\n")
            self._held = True
            return
        raise RunDirError(f"{self.path.parent}: could not lock the directory")

    def _read(self) -> str | None:
        """The lock's text, or None if there is no lock; RunDirError if it cannot be read (a
        lock that cannot be read is never taken over)."""
        try:
            with open(self.path, "rb") as f:
                return f.read(LOCK_READ_BYTES).decode("ascii", "replace")
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise RunDirError(f"{self.path.parent}: cannot read its lock {LOCK_NAME} "
                              f"({exc.strerror or exc}); choose another --out") from None

    def release(self) -> None:
        if self._held:
            self._held = False
            try:
                seen = self._read()
            except RunDirError:
                return
            if seen is not None and self._token in seen:  # never another run's lock
                self.path.unlink(missing_ok=True)


def _holder(lock_text: str, path: Path) -> str | None:
    """The live run that holds a lock reading `lock_text` (`pid 123`), or None if it is
    stale."""
    fields = lock_text.split()
    if not fields:
        try:  # created and not yet written, or left empty by a crash
            young = time.time() - path.stat().st_mtime < LOCK_WRITE_GRACE_S
        except OSError:
            young = False
        return "starting" if young else None
    pid = int(fields[0]) if re.fullmatch(r"[0-9]{1,10}", fields[0]) else 0
    if not 1 <= pid <= MAX_PID or not _alive(pid):
        return None
    if len(fields) >= 3:  # `<pid> <start> <token>`
        start = _start_time(pid)
        same = start is None or fields[1] in ("-", start)
        return f"pid {pid}" if same else None
    # a bare pid (an older lock): the process must be a sar-viz one
    return f"pid {pid}" if _runs_sar_viz(pid) is not False else None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _start_time(pid: int) -> str | None:
    """When process `pid` started (clock ticks since boot, field 22 of /proc/<pid>/stat); None
    where /proc cannot tell."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        # the command name (field 2) is in parentheses and may hold spaces: count after it
        return stat[stat.rindex(")") + 2:].split()[19]
    except (OSError, ValueError, IndexError):
        return None


def _runs_sar_viz(pid: int) -> bool | None:
    """Whether process `pid` runs sar-viz (`sar-viz ...`, `python -m sar_viz ...`), from its
    /proc/<pid>/cmdline; None where /proc cannot tell."""
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()[:4096]
    except OSError:
        return None
    args = raw.decode("utf-8", "replace").split("\0")
    if any(os.path.basename(a) == "sar-viz" for a in args[:2]):
        return True
    return any(a == "-m" and b.split(".")[0] == "sar_viz"
               for a, b in itertools.pairwise(args))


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
    stop_reason: str | None = None
    """What else ended an interrupted run, in words (e.g. "write failed: No space left on
    device": the run directory then ends at the last step every file holds)."""
    terrain_std_initial: float | None = None
    terrain_std_final: float | None = None
    terrain_std_reduction: float | None = None
    """(initial - final) / initial of the average terrain std."""
    terrain_std_reduction_at_200: float | None = None
    mean_abs_lateral_slope: dict[str, float | None] = field(default_factory=dict)
    mean_lateral_slope_search: float | None = None
    """Mean |lateral slope| under the walking robots over the steps they searched (pooled), where
    the traversability score acts; `mean_abs_lateral_slope` pools the whole mission."""
    avg_belief_initial: float | None = None
    avg_belief_final: float | None = None
    tick_ms_p50: float | None = None
    tick_ms_p99: float | None = None
    conflicts: dict[str, int] = field(default_factory=dict)
    """The search policy's conflicts over the mission (`same_target`, `crossing`: pairs whose
    bids conflicted; `resolved`: pairs the consensus phase re-assigned; `rounds`), all zero for
    a policy that reports none."""
    planner: dict[str, str] = field(default_factory=dict)
    """The search and motion policies the run started with (`{"search": "auction", "motion":
    "mpc"}`); a `SetPolicy` command that switched them is in events.jsonl."""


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
        try:
            (self.out_dir / "scenario.toml").write_text(scenario_toml)
            self._columns = metrics_columns(scenario)
            # Rows are formatted here, then appended whole (csv's own dialect: \r\n lines).
            self._row_text = io.StringIO()
            self._csv = csv.DictWriter(self._row_text, fieldnames=self._columns)
            self._csv.writeheader()
            self._rows = AppendFile(self.out_dir / "metrics.csv")
            self._events = AppendFile(self.out_dir / "events.jsonl")
            self._rows.append(self._take_row_text())
        except BaseException:
            for part in ("_rows", "_events"):
                if hasattr(self, part):
                    getattr(self, part).close()
            self._lock.release()
            raise
        self.summary = RunSummary(scenario=scenario.name, seed=seed, options=options,
                                  planner={"search": scenario.planner.search,
                                           "motion": scenario.planner.motion})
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
        """The step's row and events; on OSError (a full disk) neither is written, and the
        summary leaves the step out."""
        self._csv.writerow(metrics_row(record))
        row = self._take_row_text()
        events = "".join(json.dumps(event_dict(e)) + "\n" for e in record.events).encode()
        rows_at = self._rows.size
        self._rows.append(row)
        if events:
            try:
                self._events.append(events)
            except OSError:
                self._rows.truncate(rows_at)  # the step's row goes with its events
                raise
        self.metrics.add(record)

    def _take_row_text(self) -> bytes:
        text = self._row_text.getvalue()
        self._row_text.seek(0)
        self._row_text.truncate()
        return text.encode()

    def close(self, interrupted: bool = False, stop_signal: str | None = None,
              stop_reason: str | None = None) -> RunSummary:
        """Write summary.json (and the plots), then let other runs use the directory. A
        summary that cannot be written (a full disk) is removed, never left half written, and
        the OSError raised."""
        if self._rows.closed:
            return self.summary
        s, m = self.summary, self.metrics
        s.interrupted = interrupted
        s.stop_signal = stop_signal
        s.stop_reason = stop_reason
        s.steps_run = m.steps_run
        s.subjects = m.subject_dicts()
        s.mission_complete = m.complete_at_end
        if m.terrain_std:
            s.terrain_std_initial, s.terrain_std_final = m.terrain_std[0], m.terrain_std[-1]
            s.avg_belief_initial, s.avg_belief_final = m.belief[0], m.belief[-1]
        s.terrain_std_reduction = m.std_reduction()
        s.terrain_std_reduction_at_200 = m.std_reduction_at(COMPARISON_STEPS)
        s.mean_abs_lateral_slope = m.mean_abs_lateral_slope()
        s.mean_lateral_slope_search = m.search_lateral_slope()
        s.conflicts = m.conflicts.as_dict()
        if m.tick_ms:
            s.tick_ms_p50, s.tick_ms_p99 = m.tick_p50_p99()
        self._rows.close()
        self._events.close()
        summary = self.out_dir / "summary.json"
        try:
            try:
                summary.write_text(json.dumps(asdict(s), indent=2) + "\n")
            except OSError:
                summary.unlink(missing_ok=True)
                raise
            if self.plots is not None and not interrupted:
                write_plots(self.out_dir, self.plots)
        finally:
            self._lock.release()
        return s
