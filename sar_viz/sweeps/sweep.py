"""Parameter sweeps: a sweep file -> cells x seeds -> one row per run in DIR/runs.csv.

A sweep file (TOML) names a scenario, the seeds, a step limit and the axes::

    scenario = "paper_default"        # a bundled name or a path (relative to this file)
    seeds = [0, 1, 2, 3]              # or: seeds = { count = 20, start = 0 }
    steps = 1000                      # per run (default: the scenario's mission.max_steps)
    [axes]                            # the grid is the product of all axes, in file order
    "assignment.alpha_b" = [1.0, 3.0]           # any scenario key path
    "assignment.biped.w_t" = [0.0, 1.0, 5.0]
    "options.conflict_resolution" = [true, false] # mission options (MissionOptions' fields)

A `random = { n = 200, seed = 0 }` table replaces the grid by n draws: each axis draws one of
its listed values, or uniformly from `{ range = [min, max] }` (integers if both ends are).

Every key and every cell is checked before anything runs: a cell's scenario is built by the
scenario loader itself (`scenario_from_dict` on the resolved scenario with the axis values set),
so a value the loader refuses is refused here with the loader's message, naming the sweep file
and the axis. Errors are `SweepError`s (a `ScenarioError`): one line, file, key, value.

The engine (`execute`) runs tasks on a `Backend` (in this process, or on Dask: `sweep_dask`)
and hands each outcome to the client, which alone writes the table: rows are appended and
flushed as runs finish, a run that raised becomes a row with its `error`, and a key reported
twice (a retried run) is written once. A run's figures come from `summary.MissionMetrics`
and depend only on (scenario, cell, seed).
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import difflib
import itertools
import math
import os
import re
import socket
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from sar_viz.config import Scenario
from sar_viz.loop import StopRule, drive
from sar_viz.mission import Mission, MissionOptions
from sar_viz.runs.report import RunDirError, RunDirLock, write_sweep_plots
from sar_viz.runs.runner import stop_signals
from sar_viz.scenario import ScenarioError, load_scenario, scenario_from_dict, scenario_to_toml
from sar_viz.summary import COMPARISON_STEPS, MissionMetrics

__all__ = ["METRIC_COLUMNS", "Axis", "Backend", "Cell", "ExperimentError", "InProcessBackend",
           "Outcome", "ProgressLine", "RunMetrics", "Sweep", "SweepError", "SweepReport",
           "SweepTable", "Task", "execute", "guarded", "load_sweep", "measure", "preflight",
           "run_cell", "run_sweep", "stop_signals", "sweep_from_dict", "sweep_summary"]

OPTION_NAMES = tuple(f.name for f in dataclasses.fields(MissionOptions))
"""Axis keys `options.<name>`: the mission's switches."""
TOP_KEYS = ("scenario", "description", "seeds", "steps", "axes", "random")
METRIC_COLUMNS = ("steps_run", "mission_complete", "complete_step", "mean_belief_200",
                  "std_reduction_200", "mean_lateral_slope", "s1_rescued_by", "tick_p50_ms")
"""A run's figures in the table, in order (RunMetrics' fields)."""
TRAILING_COLUMNS = ("run_s", "worker", "error")
TIMING_COLUMNS = ("tick_p50_ms", "run_s")
"""Columns that vary from one execution of the same run to the next (with `worker`)."""
TABLE_NAME = "runs.csv"


class SweepError(ScenarioError):
    """A sweep file, cell or table that cannot be used: `<file>: <key>: <what is wrong>`."""


class ExperimentError(RuntimeError):
    """An experiment or sweep that ran but has nothing to report; the message is one line."""


# --------------------------------------------------------------------------------------------
# Runs: one (cell, seed) -> RunMetrics, on whatever process runs it
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cell:
    """One point of the sweep: its axis values and the scenario / options they make."""

    index: int
    """Position in the sweep's cell list (file order; for messages and ordering)."""
    values: tuple[tuple[str, Any], ...]
    """(axis key as written in the sweep file, value) for every axis."""
    scenario: Scenario
    """The scenario with this cell's scenario-key values set, checked by the loader."""
    options: MissionOptions
    """The mission options with this cell's `options.<name>` values set."""

    def texts(self) -> tuple[str, ...]:
        """The axis values as the table spells them (the cell's identity in the table)."""
        return tuple(cell_text(v) for _, v in self.values)

    def label(self) -> str:
        return ", ".join(f"{k} = {cell_text(v)}" for k, v in self.values) or "(no axes)"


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
class RunMetrics:
    """A run's row figures, read from `MissionMetrics` (their one definition)."""

    steps_run: int
    """Steps the run took (it stops when complete, but not before step 200)."""
    mission_complete: bool
    """The mission was complete at some step (`complete_step` is not None)."""
    complete_step: int | None
    """First step at which the mission was complete."""
    mean_belief_200: float
    """Mean average belief over steps 1..200 (Fig. 5a)."""
    std_reduction_200: float
    """Reduction of the average terrain std after 200 steps (Fig. 5d)."""
    mean_lateral_slope: float
    """Mean |lateral slope| over every biped's steps (Fig. 5b)."""
    s1_rescued_by: str | None
    """Who rescued the scenario's first subject: quadrotor, biped or nobody (None)."""
    tick_p50_ms: float
    """Median whole-tick wall time [ms] (a timing: not reproducible)."""

    @classmethod
    def of(cls, metrics: MissionMetrics, scenario: Scenario) -> RunMetrics:
        return cls(
            steps_run=metrics.steps_run,
            mission_complete=metrics.complete_step is not None,
            complete_step=metrics.complete_step,
            mean_belief_200=metrics.mean_belief_comparison(),
            std_reduction_200=metrics.std_reduction_comparison(),
            mean_lateral_slope=metrics.pooled_lateral_slope(),
            s1_rescued_by=metrics.rescued_by(scenario.subjects[0].id),
            tick_p50_ms=metrics.tick_p50_p99()[0],
        )


def measure(scenario: Scenario, options: MissionOptions, seed: int, steps: int) -> MissionMetrics:
    """One mission with the loop every run uses: stop when complete or at `steps`, but step
    on past completion until step 200 so the paper's 200-step comparisons are measured, not
    padded (everyone searches once the subjects are home)."""
    mission = Mission(scenario, seed=seed, options=options)
    metrics = MissionMetrics(scenario)
    drive(mission, StopRule(steps, min_steps=COMPARISON_STEPS), [metrics])
    return metrics


def run_cell(task: Task) -> RunMetrics:
    """A sweep run: the task's mission measured into its row figures."""
    scenario = task.cell.scenario
    return RunMetrics.of(measure(scenario, task.cell.options, task.seed, task.steps), scenario)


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


# --------------------------------------------------------------------------------------------
# Backends and the engine
# --------------------------------------------------------------------------------------------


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


class ProgressLine:
    """`[####    ] 12/48 runs, 1 failed, 3.1 runs/min, ETA 11 min` on stderr: redrawn in place
    on a terminal, else a line every `every_s` seconds and at the end."""

    def __init__(self, total: int, enabled: bool = True, every_s: float = 10.0) -> None:
        self.total, self.enabled, self.every_s = total, enabled, every_s
        self.tty = sys.stderr.isatty()
        self._t0 = time.perf_counter()
        self._last = -math.inf

    def update(self, done: int, failed: int, final: bool = False) -> None:
        now = time.perf_counter()
        if not self.enabled or (not final and now - self._last < (0.2 if self.tty
                                                                   else self.every_s)):
            return
        self._last = now
        elapsed = now - self._t0
        rate = done / elapsed * 60 if elapsed > 0 else 0.0
        left = self.total - done
        eta = f"ETA {_duration(left / rate * 60)}" if rate > 0 and left else \
            f"{_duration(elapsed)}"
        frac = done / self.total if self.total else 1.0
        line = (f"[{'#' * int(24 * frac):<24}] {done}/{self.total} runs, {failed} failed, "
                f"{rate:.1f} runs/min, {eta}")
        sys.stderr.write(f"\r{line:<78}" if self.tty else line + "\n")
        if self.tty and final:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def execute(backend: Backend, fn: Callable[[Task], Any], tasks: Sequence[Task],
            on_outcome: Callable[[Outcome], None], stop: threading.Event | None = None,
            progress: ProgressLine | None = None) -> ExecuteStats:
    """Run `tasks` on `backend`, calling `on_outcome` once per key in the order they finish.

    A key reported a second time (a run retried after its worker died, whose first attempt
    still got through) is dropped, so nothing is counted twice."""
    stop = stop or threading.Event()
    stats = ExecuteStats(submitted=len(tasks))
    seen: set[tuple[tuple[str, ...], str]] = set()
    t0 = time.perf_counter()
    for outcome in backend.run(fn, tasks, stop):
        if outcome.key in seen:
            stats.duplicates += 1
            continue
        seen.add(outcome.key)
        on_outcome(outcome)
        stats.done += 1
        stats.failed += outcome.error is not None
        if progress is not None:
            progress.update(stats.done, stats.failed)
    stats.interrupted = stop.is_set() and stats.done < len(tasks)
    stats.wall_s = time.perf_counter() - t0
    if progress is not None:
        progress.update(stats.done, stats.failed, final=True)
    return stats


# --------------------------------------------------------------------------------------------
# Sweep files
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Axis:
    """One axis of a sweep file's [axes] table."""

    key: str
    """The key as written in the sweep file (the table's column name)."""
    values: tuple[Any, ...]
    """Listed values (grid points, or the choices of a random draw)."""
    range: tuple[float, float] | None = None
    """Random sweeps only: draw uniformly from [min, max] instead of from `values`."""


@dataclass(frozen=True)
class Sweep:
    """A checked sweep file: its cells x its seeds are the runs."""

    source: str
    """The sweep file (for messages and the summary)."""
    scenario: Scenario
    """The base scenario, as loaded."""
    seeds: tuple[int, ...]
    """Every cell runs with each of these mission seeds."""
    steps: int
    """Step limit of each run."""
    axes: tuple[Axis, ...]
    """In file order (the table's first columns)."""
    cells: tuple[Cell, ...]
    """Every cell, checked; a random sweep's distinct draws."""
    description: str = ""
    """Shown in summary.md."""
    random_n: int | None = None
    """Random sweeps: the number of draws (cells may be fewer: equal draws are one cell)."""
    random_seed: int = 0
    """Seed of the random draws."""

    def tasks(self) -> list[Task]:
        """Seed-major (every cell of seed 0, then of seed 1, ...), so an interrupted sweep has
        whole seeds of every cell rather than every seed of a few cells."""
        return [Task(cell, seed, self.steps) for seed in self.seeds for cell in self.cells]

    def columns(self) -> list[str]:
        return [a.key for a in self.axes] + ["seed", *METRIC_COLUMNS, *TRAILING_COLUMNS]


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file; every cell's scenario is built (and checked) here."""
    source = str(path)
    p = Path(path)
    if not p.is_file():
        raise SweepError(source, "", "no such sweep file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(source, "", f"cannot read the file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(source, "", f"TOML syntax error: {exc}") from None
    return sweep_from_dict(data, source=source, base_dir=p.parent)


def sweep_from_dict(data: dict[str, Any], source: str = "<dict>",
                    base_dir: Path | None = None) -> Sweep:
    """A checked Sweep from parsed TOML; `base_dir` resolves a relative scenario path."""
    for key in data:
        if key not in TOP_KEYS:
            _unknown(source, key, list(TOP_KEYS), "")
    if "scenario" not in data:
        raise SweepError(source, "scenario", "missing required key (expected a bundled "
                                             "scenario name or a path to a .toml file)")
    scenario = _load_base(source, data["scenario"], base_dir)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError(source, "description", f"expected a string, got {_show(description)}")
    seeds = _seeds(source, data.get("seeds"))
    steps = data.get("steps", scenario.mission.max_steps)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
        raise SweepError(source, "steps", f"expected a positive integer, got {_show(steps)}")
    random_n, random_seed = _random(source, data.get("random"))
    axes = _axes(source, data.get("axes", {}), random_n is not None)
    if random_n is not None and not axes:
        raise SweepError(source, "random", "expected at least one axis to draw ([axes]), "
                                           "got none")
    builder = CellBuilder(source, scenario)
    for axis in axes:  # each value on its own first: the message can point at it
        for i, value in enumerate(axis.values):
            builder.check_value(axis, value, f"{_axis_path(axis.key)}[{i}]")
        if axis.range is not None:
            for i, end in enumerate(axis.range):
                builder.check_value(axis, end, f"{_axis_path(axis.key)}.range[{i}]")
    if random_n is None:
        combos = list(itertools.product(*(a.values for a in axes)))
    else:
        combos = _draw(axes, random_n, random_seed)
    cells: list[Cell] = []
    seen: set[tuple[str, ...]] = set()
    for combo in combos:
        values = tuple((a.key, v) for a, v in zip(axes, combo, strict=True))
        texts = tuple(cell_text(v) for v in combo)
        if texts in seen:  # a random sweep drew this cell already: its runs are the same runs
            continue
        seen.add(texts)
        cells.append(builder.build(len(cells), values))
    return Sweep(source=source, scenario=scenario, seeds=seeds, steps=steps, axes=tuple(axes),
                 cells=tuple(cells), description=description, random_n=random_n,
                 random_seed=random_seed)


def _show(value: Any) -> str:
    if isinstance(value, dict):
        return "a table" if value else "an empty table"
    if isinstance(value, list):
        return "[]" if not value else "[" + ", ".join(_show(v) for v in value) + "]"
    return cell_text(value) if not isinstance(value, str) else repr(value)


def _unknown(source: str, key: str, valid: list[str], prefix: str) -> None:
    path = f"{prefix}.{_quote(key)}" if prefix else _quote(key)
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
    detail = f"unknown key; did you mean '{close[0]}'?" if close else \
        f"unknown key (valid keys: {', '.join(valid)})"
    raise SweepError(source, path, detail)


def _quote(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else '"' + key + '"'


def _axis_path(key: str) -> str:
    return f"axes.{_quote(key)}"


def _load_base(source: str, name: Any, base_dir: Path | None) -> Scenario:
    if not isinstance(name, str) or not name:
        raise SweepError(source, "scenario", "expected a bundled scenario name or a path to a "
                                             f".toml file, got {_show(name)}")
    target: str | Path = name
    if base_dir is not None and ("/" in name or name.endswith(".toml")) and \
            not Path(name).is_absolute() and (base_dir / name).is_file():
        target = base_dir / name  # a path relative to the sweep file
    try:
        return load_scenario(target)
    except ScenarioError as exc:
        raise SweepError(source, "scenario", str(exc)) from None


def _seeds(source: str, value: Any) -> tuple[int, ...]:
    if value is None:
        raise SweepError(source, "seeds", "missing required key (expected an array of seeds "
                                          "or { count = N, start = 0 })")
    if isinstance(value, dict):
        for key in value:
            if key not in ("count", "start"):
                _unknown(source, key, ["count", "start"], "seeds")
        count, start = value.get("count"), value.get("start", 0)
        if isinstance(count, bool) or not isinstance(count, int) or count <= 0:
            raise SweepError(source, "seeds.count",
                             f"expected a positive integer, got {_show(count)}")
        if isinstance(start, bool) or not isinstance(start, int) or start < 0:
            raise SweepError(source, "seeds.start",
                             f"expected a non-negative integer, got {_show(start)}")
        return tuple(range(start, start + count))
    if not isinstance(value, list) or not value:
        raise SweepError(source, "seeds", "expected a non-empty array of seeds or "
                                          f"{{ count = N, start = 0 }}, got {_show(value)}")
    for i, s in enumerate(value):
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise SweepError(source, f"seeds[{i}]",
                             f"expected a non-negative integer, got {_show(s)}")
        if s in value[:i]:
            raise SweepError(source, f"seeds[{i}]", f"expected distinct seeds, got {s} twice")
    return tuple(value)


def _random(source: str, value: Any) -> tuple[int | None, int]:
    if value is None:
        return None, 0
    if not isinstance(value, dict):
        raise SweepError(source, "random", f"expected a table {{ n = N, seed = S }}, "
                                           f"got {_show(value)}")
    for key in value:
        if key not in ("n", "seed"):
            _unknown(source, key, ["n", "seed"], "random")
    n, seed = value.get("n"), value.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
        raise SweepError(source, "random.n", f"expected a positive integer, got {_show(n)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepError(source, "random.seed",
                         f"expected a non-negative integer, got {_show(seed)}")
    return n, seed


def _flatten_axes(table: dict[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    """`"a.b" = [...]` and the dotted key `a.b = [...]` (a nested table in TOML) alike."""
    for key, value in table.items():
        full = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and value and "range" not in value:
            yield from _flatten_axes(value, full)
        else:
            yield full, value


def _axes(source: str, table: Any, random: bool) -> list[Axis]:
    if not isinstance(table, dict):
        raise SweepError(source, "axes", f"expected a table of key = [values], "
                                         f"got {_show(table)}")
    axes: list[Axis] = []
    for key, value in _flatten_axes(table):
        path = _axis_path(key)
        if key in [a.key for a in axes]:  # "a.b" quoted and a.b dotted: one column, twice
            raise SweepError(source, path, "given twice (as a quoted and as a dotted key)")
        if isinstance(value, dict):
            if not random:
                raise SweepError(source, path, "expected an array of values, got a table "
                                               "(ranges are for random sweeps: random = "
                                               "{ n = N, seed = S })")
            for k in value:
                if k != "range":
                    _unknown(source, k, ["range"], path)
            rng = value["range"]
            if not (isinstance(rng, list) and len(rng) == 2 and all(_is_number(v) for v in rng)
                    and all(math.isfinite(v) for v in rng)):
                raise SweepError(source, f"{path}.range",
                                 f"expected [min, max] (two finite numbers), got {_show(rng)}")
            if rng[0] > rng[1]:
                raise SweepError(source, f"{path}.range",
                                 f"expected min <= max, got {_show(rng)}")
            axes.append(Axis(key, (), (rng[0], rng[1])))
            continue
        if not isinstance(value, list):
            raise SweepError(source, path, f"expected an array of values, got {_show(value)}")
        if not value:
            raise SweepError(source, path, "expected a non-empty array of values, got []")
        for i, v in enumerate(value):
            if cell_text(v) in [cell_text(w) for w in value[:i]]:
                raise SweepError(source, f"{path}[{i}]",
                                 f"expected distinct values, got {_show(v)} twice")
        axes.append(Axis(key, tuple(value)))
    return axes


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _draw(axes: list[Axis], n: int, seed: int) -> list[tuple[Any, ...]]:
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(n):
        combo: list[Any] = []
        for axis in axes:
            if axis.range is None:
                combo.append(axis.values[int(rng.integers(len(axis.values)))])
            elif all(isinstance(v, int) for v in axis.range):
                combo.append(int(rng.integers(int(axis.range[0]), int(axis.range[1]) + 1)))
            else:
                combo.append(float(rng.uniform(axis.range[0], axis.range[1])))
        draws.append(tuple(combo))
    return draws


_SEGMENT = re.compile(r"([A-Za-z0-9_-]+)((?:\[\d+\])*)")


class CellBuilder:
    """Builds a cell's scenario the way the loader builds one from a file: the resolved base
    scenario as a TOML dict, the axis values set at their key paths, `scenario_from_dict`."""

    def __init__(self, source: str, base: Scenario) -> None:
        self.source, self.base = source, base
        self.base_dict = tomllib.loads(scenario_to_toml(base))
        self._paths: list[str] | None = None

    def valid_paths(self) -> list[str]:
        if self._paths is None:
            self._paths = [f"options.{n}" for n in OPTION_NAMES] + list(_key_paths(self.base))
        return self._paths

    def resolve(self, key: str) -> list[str | int]:
        """The key path as dict keys / list indices; SweepError if it names no scenario key."""
        path = _axis_path(key)
        steps: list[str | int] = []
        obj: Any = self.base
        for part in key.split("."):
            m = _SEGMENT.fullmatch(part)
            if m is None:
                raise SweepError(self.source, path, f"expected a key path like "
                                                    f"'assignment.biped.w_t', got {key!r}")
            name, indices = m.group(1), [int(i) for i in re.findall(r"\d+", m.group(2))]
            if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
                names = [f.name for f in dataclasses.fields(obj) if f.name != "source"]
                if name not in names:
                    self._unknown_path(key)
                obj = getattr(obj, name)
            elif isinstance(obj, dict):  # [formulas], [observation_tasks]: any key
                obj = obj.get(name)
            else:
                self._unknown_path(key)
            steps.append(name)
            for i in indices:
                if not isinstance(obj, tuple) or i >= len(obj):
                    n = len(obj) if isinstance(obj, tuple) else 0
                    raise SweepError(self.source, path, f"index {i} out of range (the scenario "
                                                        f"has {n} entries there)")
                obj = obj[i]
                steps.append(i)
        if steps == ["seed"]:
            raise SweepError(self.source, path, "the mission seed is the sweep's `seeds`, "
                                                "not an axis")
        return steps

    def _unknown_path(self, key: str) -> None:
        close = difflib.get_close_matches(key, self.valid_paths(), n=1, cutoff=0.6)
        hint = f"; did you mean '{close[0]}'?" if close else \
            " (a scenario key path such as 'assignment.biped.w_t', or options.<name>: " \
            f"{', '.join(OPTION_NAMES)})"
        raise SweepError(self.source, _axis_path(key), f"unknown key{hint}")

    def check_value(self, axis: Axis, value: Any, where: str) -> None:
        """One axis value on its own (the others at the base): refused with the loader's
        message, pointing at the value in the sweep file."""
        self._build(((axis.key, value),), where)

    def build(self, index: int, values: tuple[tuple[str, Any], ...]) -> Cell:
        where = f"cell {index} ({', '.join(f'{k} = {cell_text(v)}' for k, v in values)})"
        scenario, options = self._build(values, where)
        return Cell(index=index, values=values, scenario=scenario, options=options)

    def scenario_and_options(self, values: tuple[tuple[str, Any], ...],
                             where: str) -> tuple[Scenario, MissionOptions]:
        """The scenario and mission options that axis values make (the experiment's variants
        use this too)."""
        return self._build(values, where)

    def _build(self, values: tuple[tuple[str, Any], ...],
               where: str) -> tuple[Scenario, MissionOptions]:
        options: dict[str, Any] = {}
        data: dict[str, Any] | None = None
        for key, value in values:
            if key.startswith("options."):
                name = key.removeprefix("options.")
                if name not in OPTION_NAMES:
                    close = difflib.get_close_matches(key, self.valid_paths(), n=1)
                    hint = f"; did you mean '{close[0]}'?" if close else \
                        f" (options: {', '.join(OPTION_NAMES)})"
                    raise SweepError(self.source, _axis_path(key), f"unknown key{hint}")
                if not isinstance(value, bool):
                    raise SweepError(self.source, where, f"{key}: expected true or false, "
                                                         f"got {_show(value)}")
                options[name] = value
                continue
            steps = self.resolve(key)
            if data is None:
                data = copy.deepcopy(self.base_dict)
            _set(data, steps, value)
        if data is None:  # no scenario key: the base scenario as loaded
            scenario = self.base
        else:
            try:
                scenario = scenario_from_dict(data, source=self.base.source,
                                              default_name=self.base.name)
            except ScenarioError as exc:
                detail = exc.detail if len(values) == 1 and exc.key == values[0][0] else \
                    f"{exc.key}: {exc.detail}" if exc.key else exc.detail
                raise SweepError(self.source, where, f"the scenario loader refuses it: "
                                                     f"{detail}") from None
        return scenario, MissionOptions(**options)


def _set(data: Any, steps: list[str | int], value: Any) -> None:
    for step in steps[:-1]:
        if isinstance(step, int):
            data = data[step]
        else:
            data = data.setdefault(step, {})
    data[steps[-1]] = value


def _key_paths(obj: Any, prefix: str = "") -> Iterator[str]:
    """Every key path below a config dataclass (the suggestions for an unknown axis key)."""
    for f in dataclasses.fields(obj):
        if f.name == "source":
            continue
        path = f"{prefix}.{f.name}" if prefix else f.name
        value = getattr(obj, f.name)
        yield path
        if dataclasses.is_dataclass(value):
            yield from _key_paths(value, path)
        elif isinstance(value, tuple):
            for i, item in enumerate(value):
                if dataclasses.is_dataclass(item):
                    yield from _key_paths(item, f"{path}[{i}]")
        elif isinstance(value, dict):
            for k in value:
                yield f"{path}.{k}"


def cell_text(value: Any) -> str:
    """A value as the table writes it: TOML spelling (true / false, full-precision floats)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(cell_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {cell_text(v)}" for k, v in value.items()) + "}"
    return str(value)


# --------------------------------------------------------------------------------------------
# The table: DIR/runs.csv, written by the client only
# --------------------------------------------------------------------------------------------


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
        tmp = self.path.with_name(TABLE_NAME + ".tmp")
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.columns, lineterminator="\n")
            writer.writeheader()
            writer.writerows(self.rows.values())
        os.replace(tmp, self.path)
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


# --------------------------------------------------------------------------------------------
# Running a sweep
# --------------------------------------------------------------------------------------------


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
              progress: bool = True, stop: threading.Event | None = None,
              fn: Callable[[Task], Any] = run_cell) -> SweepReport:
    """Run the sweep's missing (cell, seed) pairs on `backend` into `out` (locked meanwhile):
    runs.csv as runs finish, then runs.parquet, summary.md and plots/ (also when stopped)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = RunDirLock(out)
    lock.acquire()
    try:
        table = SweepTable(out, sweep.columns(), len(sweep.axes))
        table.open(resume)
        tasks = sweep.tasks()
        todo = [t for t in tasks if t.key not in table.rows]
        by_key = {t.key: t for t in todo}
        if progress:
            print(f"{sweep.source}: {len(sweep.cells)} cells x {len(sweep.seeds)} seeds = "
                  f"{len(tasks)} runs; {len(tasks) - len(todo)} in the table, {len(todo)} to "
                  f"run ({backend.describe()})", file=sys.stderr, flush=True)

        def record(outcome: Outcome) -> None:
            task = by_key.get(outcome.key)
            if task is not None:
                table.append(outcome_row(task, outcome))

        try:
            stats = execute(backend, fn, todo, record, stop,
                            ProgressLine(len(todo), enabled=progress))
        finally:
            table.close()
        written = []
        parquet = write_parquet(out)
        if parquet is not None:
            written.append(parquet)
        rows = [table.rows[t.key] for t in tasks if t.key in table.rows]
        text, effects, heatmap = sweep_summary(sweep, rows, interrupted=stats.interrupted)
        (out / "summary.md").write_text(text)
        written.append(out / "summary.md")
        if rows:
            written += write_sweep_plots(out / "plots", effects, heatmap)
        return SweepReport(out=out, total=len(tasks), already=len(tasks) - len(todo),
                           stats=stats, written=written)
    finally:
        lock.release()


# --------------------------------------------------------------------------------------------
# Summary: each axis's effect on each metric, 95 % CIs over seeds
# --------------------------------------------------------------------------------------------

SUMMARY_METRICS: tuple[tuple[str, str], ...] = (
    ("mission_complete", "mission complete [fraction]"),
    ("complete_step", "steps to complete"),
    ("mean_belief_200", "mean avg. belief, steps 1-200"),
    ("std_reduction_200", "terrain-std reduction after 200 steps"),
    ("mean_lateral_slope", "bipeds' mean abs. lateral slope"),
    ("s1_by_quadrotor", "S1 rescued by a quadrotor [fraction]"),
)
Effects = dict[str, dict[str, list[tuple[str, float, float]]]]
"""axis key -> metric label -> [(value label, mean, 95 % CI half-width)]."""
Heatmap = tuple[str, list[str], str, list[str], dict[str, list[list[float]]]]
"""(axis A, A's value labels, axis B, B's value labels, metric label -> mean[a][b])."""


def _metric(row: dict[str, str], name: str) -> float:
    if name == "s1_by_quadrotor":
        return 1.0 if row["s1_rescued_by"] == "quadrotor" else 0.0
    text = row[name]
    if text in ("true", "false"):
        return 1.0 if text == "true" else 0.0
    try:
        return float(text)
    except ValueError:
        return math.nan


def _groups(sweep: Sweep, axis_index: int, rows: list[dict[str, str]]) -> list[tuple[str, Any]]:
    """(label, predicate on a row's axis text) per group: listed values, or up to 5 equal
    bins of a range axis."""
    axis = sweep.axes[axis_index]
    if axis.range is None:
        texts = [cell_text(v) for v in axis.values]
        return [(t, (lambda x, t=t: x == t)) for t in texts]
    lo, hi = axis.range
    distinct = sorted({float(r[axis.key]) for r in rows})
    n_bins = max(1, min(5, len(distinct)))
    edges = np.linspace(lo, hi, n_bins + 1)
    groups = []
    for i in range(n_bins):
        a, b, last = float(edges[i]), float(edges[i + 1]), i == n_bins - 1
        groups.append((f"[{a:.4g}, {b:.4g}{']' if last else ')'}",
                       (lambda x, a=a, b=b, last=last: a <= float(x) < b
                        or (last and float(x) == b))))
    return groups


def _per_seed(rows: list[dict[str, str]], name: str, seeds: list[str]) -> dict[str, float]:
    """Per seed: the metric's mean over the rows (cells pooled)."""
    out: dict[str, float] = {}
    for s in seeds:
        vals = [v for r in rows if r["seed"] == s and not math.isnan(v := _metric(r, name))]
        if vals:
            out[s] = float(np.mean(vals))
    return out


def sweep_summary(sweep: Sweep, rows: list[dict[str, str]],
                  interrupted: bool = False) -> tuple[str, Effects, Heatmap | None]:
    """summary.md's text, the per-axis effects (mean and 95 % CI over seeds of the metric
    averaged over the other axes' cells) and, for a two-axis grid, the heatmap data."""
    from sar_viz.sweeps.experiment import mean_ci  # the project's one CI (Student t over seeds)

    ok = [r for r in rows if not r["error"]]
    failed = [r for r in rows if r["error"]]
    seeds = [str(s) for s in sweep.seeds]
    total = len(sweep.cells) * len(sweep.seeds)
    mode = (f"random: {sweep.random_n} draws (seed {sweep.random_seed}), "
            f"{len(sweep.cells)} distinct cells" if sweep.random_n is not None
            else f"grid of {len(sweep.cells)} cells")
    lines = [f"# Sweep {sweep.source}: scenario {sweep.scenario.name}", ""]
    if sweep.description:
        lines += [sweep.description, ""]
    lines += [f"{mode} x {len(sweep.seeds)} seeds = {total} runs, at most {sweep.steps} steps "
              f"each; {len(rows)} in the table ({len(failed)} failed)"
              + ("; **interrupted**: `--resume` runs the rest" if interrupted else "") + ".",
              "", "Each value's figure is the mean over seeds of the metric averaged over the "
              "other axes' cells, with the 95 % Student-t CI over seeds; a difference is "
              "paired by seed against the axis's first value.", ""]
    effects: Effects = {}

    def fmt(mean: float, half: float) -> str:
        if math.isnan(mean):
            return "-"
        return f"{mean:.4g} ± {half:.2g}" if not math.isnan(half) else f"{mean:.4g}"

    lines += ["## All runs", "", "| runs | " + " | ".join(lb for _, lb in SUMMARY_METRICS)
              + " |", "|---" * (len(SUMMARY_METRICS) + 1) + "|",
              f"| {len(ok)} | " + " | ".join(fmt(*mean_ci(list(_per_seed(ok, name, seeds)
                                                                  .values())))
                                              for name, _ in SUMMARY_METRICS) + " |", ""]
    for i, axis in enumerate(sweep.axes):
        groups = _groups(sweep, i, ok)
        effects[axis.key] = {label: [] for _, label in SUMMARY_METRICS}
        lines += [f"## {axis.key}", "",
                  "| value | runs | " + " | ".join(lb for _, lb in SUMMARY_METRICS) + " |",
                  "|---" * (len(SUMMARY_METRICS) + 2) + "|"]
        per_group = []
        for label, pred in groups:
            members = [r for r in ok if pred(r[axis.key])]
            seed_means = {name: _per_seed(members, name, seeds) for name, _ in SUMMARY_METRICS}
            per_group.append((label, seed_means))
            cells = []
            for name, mlabel in SUMMARY_METRICS:
                mean, half = mean_ci(list(seed_means[name].values()))
                effects[axis.key][mlabel].append((label, mean, half))
                cells.append(fmt(mean, half))
            lines.append(f"| {label} | {len(members)} | " + " | ".join(cells) + " |")
        first_label, first = per_group[0] if per_group else ("", {})
        for label, seed_means in per_group[1:]:
            cells = []
            for name, _ in SUMMARY_METRICS:
                diffs = [seed_means[name][s] - first[name][s] for s in seeds
                         if s in seed_means[name] and s in first[name]]
                cells.append(fmt(*mean_ci(diffs)))
            lines.append(f"| {label} - {first_label} | | " + " | ".join(cells) + " |")
        lines.append("")
    heatmap: Heatmap | None = None
    if sweep.random_n is None and len(sweep.axes) == 2 and ok:
        a, b = sweep.axes
        la, lb = [cell_text(v) for v in a.values], [cell_text(v) for v in b.values]
        grids: dict[str, list[list[float]]] = {}
        for name, mlabel in SUMMARY_METRICS:
            grids[mlabel] = [[mean_ci(list(_per_seed(
                [r for r in ok if r[a.key] == x and r[b.key] == y], name, seeds).values()))[0]
                for y in lb] for x in la]
        heatmap = (a.key, la, b.key, lb, grids)
        lines += ["Heatmaps of the two axes (mean over seeds): `plots/heatmap_*.png`.", ""]
    if failed:
        lines += ["## Failed runs", "", "| " + " | ".join(a.key for a in sweep.axes)
                  + " | seed | error |", "|---" * (len(sweep.axes) + 2) + "|"]
        for r in failed:
            lines.append("| " + " | ".join(r[a.key] for a in sweep.axes)
                         + f" | {r['seed']} | {r['error'].replace('|', '/')} |")
        lines.append("")
    return "\n".join(lines), effects, heatmap
