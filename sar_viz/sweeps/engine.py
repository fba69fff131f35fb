"""The sweep engine: tasks run on a `Backend` (in this process, or on Dask:
`sar_viz.sweeps.dask_backend`), each outcome handed to the client as it finishes.

A run that raised becomes an outcome with its `error` (a bad cell or a solver crash fails its
run, not the sweep), and a key reported twice (a retried run whose first attempt got through
as well) is handed on once.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from sar_viz.runs.progress import ProgressBar, ProgressSetting
from sar_viz.sweeps.cells import Cell

__all__ = ["Backend", "ExecuteStats", "InProcessBackend", "Outcome", "Task", "execute",
           "guarded", "one_line", "run_progress"]


@dataclass(frozen=True)
class Task:
    """One run: a cell with one seed."""

    cell: Cell
    seed: int
    """The mission seed."""
    steps: int
    """Step limit (runs stop earlier once complete, but not before step 200)."""

    @property
    def key(self) -> tuple[tuple[str, ...], str]:
        """(cell's axis texts, seed text): what the table is deduplicated and resumed by."""
        return self.cell.texts(), str(self.seed)


@dataclass(frozen=True)
class Outcome:
    """What a run sends back to the client."""

    key: tuple[tuple[str, ...], str]
    """The task's key."""
    result: Any
    """The run function's return value (None if it raised)."""
    error: str | None
    """One line: the exception's type and message."""
    worker: str
    """Who ran it (a Dask worker's address, else host:pid)."""
    run_s: float
    """Wall time of the run on its worker [s]."""


def one_line(exc: BaseException) -> str:
    """An exception as one line of at most 300 characters (a table cell, a console line)."""
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text if len(text) <= 300 else text[:297] + "..."


def guarded(fn: Callable[[Task], Any], task: Task) -> Outcome:
    """Run `fn(task)` on this process; an exception becomes the outcome's `error` (a bad cell
    or a solver crash fails its run, not the sweep)."""
    t0 = time.perf_counter()
    try:
        result, error = fn(task), None
    except Exception as exc:  # noqa: BLE001 - every failure of a run is data for its row
        result, error = None, one_line(exc)
    return Outcome(key=task.key, result=result, error=error,
                   worker=f"{socket.gethostname()}:{os.getpid()}",
                   run_s=time.perf_counter() - t0)


class Backend(Protocol):
    """Runs tasks somewhere and yields their outcomes as they finish (any order)."""

    def describe(self) -> str:
        """One line for the console: where the runs go."""

    def run(self, fn: Callable[[Task], Any], tasks: Sequence[Task],
            stop: threading.Event) -> Iterator[Outcome]:
        """Outcomes of `guarded(fn, task)` for each task; returns early once `stop` is set."""


class InProcessBackend:
    """Runs every task in this process, one after the other (tests, `experiment --jobs 1`)."""

    def describe(self) -> str:
        return "in this process"

    def run(self, fn: Callable[[Task], Any], tasks: Sequence[Task],
            stop: threading.Event) -> Iterator[Outcome]:
        for task in tasks:
            if stop.is_set():
                return
            yield guarded(fn, task)


@dataclass
class ExecuteStats:
    """What `execute` did."""

    submitted: int = 0
    """Tasks handed to the backend."""
    done: int = 0
    """Outcomes handed on (one per key), failed ones included."""
    failed: int = 0
    """Outcomes with an error."""
    duplicates: int = 0
    """Outcomes dropped because their key had been reported already."""
    interrupted: bool = False
    """Stopped (a stop signal) before every task was done."""
    wall_s: float = 0.0
    """From the first submission to the last outcome [s]."""


def run_progress(total: int, enabled: ProgressSetting = True) -> ProgressBar:
    """The bar of a sweep's or an experiment's runs: done of `total`, with the failed ones."""
    return ProgressBar(total, "run", enabled)


def execute(backend: Backend, fn: Callable[[Task], Any], tasks: Sequence[Task],
            on_outcome: Callable[[Outcome], None], stop: threading.Event | None = None,
            progress: ProgressBar | None = None) -> ExecuteStats:
    """Run `tasks` on `backend`, calling `on_outcome` once per key in the order they finish.

    A key reported a second time (a run retried after its worker died, whose first attempt
    still got through) is dropped, so nothing is counted twice. `progress` is moved on by each
    outcome and closed at the end."""
    stop = stop or threading.Event()
    bar = progress if progress is not None else ProgressBar(len(tasks), "run", False)
    stats = ExecuteStats(submitted=len(tasks))
    seen: set[tuple[tuple[str, ...], str]] = set()
    t0 = time.perf_counter()
    try:
        for outcome in backend.run(fn, tasks, stop):
            if outcome.key in seen:
                stats.duplicates += 1
                continue
            seen.add(outcome.key)
            on_outcome(outcome)
            stats.done += 1
            stats.failed += outcome.error is not None
            bar.update(stats.done, f"{stats.failed} failed")
        stats.interrupted = stop.is_set() and stats.done < len(tasks)
        stats.wall_s = time.perf_counter() - t0
    finally:
        bar.close()
    return stats
