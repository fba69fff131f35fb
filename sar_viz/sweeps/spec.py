"""Sweep files: read, checked key by key, and turned into cells x seeds.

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

Every key and every cell is checked before anything runs (each cell by `cells.CellBuilder`),
and the sweep's size before any cell is built or any seed listed: the file's text against the
scenario loader's `TEXT_LIMITS`, then seeds in [0, MAX_SEED], steps <= MAX_STEPS, at most
`MAX_SWEEP_CELLS` cells (a grid's size is the product of its axes' lengths, computed from the
lengths) or draws, and at most `MAX_SWEEP_RUNS` runs (cells x seeds).
Errors are `SweepError`s (a `ScenarioError`): one line, file, key, value.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from sar_viz.config import MAX_SEED, MAX_STEPS, Scenario
from sar_viz.keys import key_path, show_value, unknown_key_detail
from sar_viz.scenario import MAX_FILE_BYTES, TEXT_LIMITS, ScenarioError, load_scenario
from sar_viz.sweeps.cells import Cell, CellBuilder, axis_path, cell_text
from sar_viz.sweeps.engine import Task
from sar_viz.sweeps.errors import SweepError
from sar_viz.sweeps.table import table_columns
from sar_viz.toml_text import TomlTextError, parse_toml

__all__ = ["MAX_SWEEP_CELLS", "MAX_SWEEP_RUNS", "TOP_KEYS", "Axis", "Sweep", "load_named_scenario",
           "load_sweep", "parse_seeds", "read_toml_file", "sweep_from_dict"]

TOP_KEYS = ("scenario", "description", "seeds", "steps", "axes", "random")

MAX_SWEEP_CELLS = 10_000
"""Cells of a grid, and draws of a random sweep. Every cell's scenario is built and checked
when the file is read, before anything runs: a paper_default cell takes ~4 ms and 12 KiB, one
with 1000 hills ~0.2 s and 170 KiB (10 000 of those: half an hour and 1.7 GB), and every cell
is at least one mission per seed."""
MAX_SWEEP_RUNS = 1_000_000
"""Runs (cells x seeds): one task each in memory when the sweep starts and one row each in
runs.csv; a million missions is months on two cores, and weeks on a hundred."""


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
        return table_columns([a.key for a in self.axes])


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file; every cell's scenario is built (and checked) here."""
    return sweep_from_dict(read_toml_file(path, "sweep file"), source=str(path),
                           base_dir=Path(path).parent)


def read_toml_file(path: str | Path, what: str = "sweep file") -> dict[str, Any]:
    """A sweep file's (or a benchmark suite's) TOML, parsed within the scenario loader's bounds
    (`MAX_FILE_BYTES` checked before reading, `TEXT_LIMITS` before parsing); SweepError naming
    the file otherwise."""
    source = str(path)
    p = Path(path)
    if not p.is_file():
        raise SweepError(source, "", f"no such {what}")
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise SweepError(source, "", f"expected a file of at most {MAX_FILE_BYTES} bytes, "
                                         f"got {size}")
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(source, "", f"cannot read the file: {exc}") from None
    try:
        return parse_toml(text, TEXT_LIMITS)  # bounded as a scenario file is; a BOM dropped
    except TomlTextError as exc:
        raise SweepError(source, "", str(exc)) from None


def sweep_from_dict(data: dict[str, Any], source: str = "<dict>",
                    base_dir: Path | None = None) -> Sweep:
    """A checked Sweep from parsed TOML; `base_dir` resolves a relative scenario path."""
    for key in data:
        if key not in TOP_KEYS:
            _unknown(source, key, list(TOP_KEYS), "")
    if "scenario" not in data:
        raise SweepError(source, "scenario", "missing required key (expected a bundled "
                                             "scenario name or a path to a .toml file)")
    scenario = load_named_scenario(source, data["scenario"], base_dir)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError(source, "description", f"expected a string, got {show_value(description)}")
    seeds = parse_seeds(source, data.get("seeds"))
    steps = data.get("steps", scenario.mission.max_steps)
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= MAX_STEPS:
        raise SweepError(source, "steps", f"expected an integer in [1, {MAX_STEPS}] (the "
                                          f"scenario loader's bound on mission.max_steps), got "
                                          f"{show_value(steps)}")
    random_n, random_seed = _random(source, data.get("random"))
    axes = _axes(source, data.get("axes", {}), random_n is not None)
    if random_n is not None and not axes:
        raise SweepError(source, "random", "expected at least one axis to draw ([axes]), "
                                           "got none")
    _check_size(source, axes, random_n, len(seeds))
    builder = CellBuilder(source, scenario)
    for axis in axes:  # each value on its own first: the message can point at it
        for i, value in enumerate(axis.values):
            builder.check_value(axis.key, value, f"{axis_path(axis.key)}[{i}]")
        if axis.range is not None:
            for i, end in enumerate(axis.range):
                builder.check_value(axis.key, end, f"{axis_path(axis.key)}.range[{i}]")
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


def _unknown(source: str, key: str, valid: list[str], prefix: str) -> NoReturn:
    raise SweepError(source, key_path(prefix, key), unknown_key_detail(key, valid))


def load_named_scenario(source: str, name: Any, base_dir: Path | None,
                        key: str = "scenario") -> Scenario:
    """The scenario a sweep file's (or suite's) `key` names: a bundled name, or a path
    (relative to `base_dir`, the file's folder, when it is there); SweepError at `key`."""
    if not isinstance(name, str) or not name:
        raise SweepError(source, key, "expected a bundled scenario name or a path to a "
                                      f".toml file, got {show_value(name)}")
    target: str | Path = name
    if base_dir is not None and ("/" in name or name.endswith(".toml")) and \
            not Path(name).is_absolute() and (base_dir / name).is_file():
        target = base_dir / name  # a path relative to the sweep file
    try:
        return load_scenario(target)
    except ScenarioError as exc:
        raise SweepError(source, key, str(exc)) from None


def parse_seeds(source: str, value: Any) -> tuple[int, ...]:
    """`seeds = [..]` or `{ count = N, start = S }`, checked (distinct, in [0, MAX_SEED], at
    most MAX_SWEEP_RUNS) before a seed is listed."""
    if value is None:
        raise SweepError(source, "seeds", "missing required key (expected an array of seeds "
                                          "or { count = N, start = 0 })")
    if isinstance(value, dict):
        for key in value:
            if key not in ("count", "start"):
                _unknown(source, key, ["count", "start"], "seeds")
        count, start = value.get("count"), value.get("start", 0)
        if isinstance(count, bool) or not isinstance(count, int) or \
                not 1 <= count <= MAX_SWEEP_RUNS:
            raise SweepError(source, "seeds.count", f"expected an integer in [1, "
                                                    f"{MAX_SWEEP_RUNS}] (the most runs a sweep "
                                                    f"has), got {show_value(count)}")
        if not _is_seed(start):
            raise SweepError(source, "seeds.start", f"expected a seed (an integer in [0, "
                                                    f"{MAX_SEED}]), got {show_value(start)}")
        if start + count - 1 > MAX_SEED:
            raise SweepError(source, "seeds", f"expected seeds of at most {MAX_SEED}, got "
                                              f"start + count - 1 = {start + count - 1}")
        return tuple(range(start, start + count))
    if not isinstance(value, list) or not value:
        raise SweepError(source, "seeds", "expected a non-empty array of seeds or "
                                          f"{{ count = N, start = 0 }}, got {show_value(value)}")
    seen: set[int] = set()
    for i, s in enumerate(value):
        if not _is_seed(s):
            raise SweepError(source, f"seeds[{i}]", f"expected a seed (an integer in [0, "
                                                    f"{MAX_SEED}]), got {show_value(s)}")
        if s in seen:
            raise SweepError(source, f"seeds[{i}]", f"expected distinct seeds, got {s} twice")
        seen.add(s)
    return tuple(value)


def _is_seed(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_SEED


def _check_size(source: str, axes: list[Axis], random_n: int | None, n_seeds: int) -> None:
    """At most MAX_SWEEP_CELLS cells and MAX_SWEEP_RUNS runs, from the axes' lengths (the grid
    is never built to be counted)."""
    if random_n is None:
        cells = 1
        for axis in axes:
            cells *= len(axis.values)
            if cells > MAX_SWEEP_CELLS:  # stop multiplying: the bound is passed already
                lengths = " x ".join(str(len(a.values)) for a in axes)
                raise SweepError(source, "axes", f"expected a grid of at most "
                                                 f"{MAX_SWEEP_CELLS} cells (the product of the "
                                                 f"axes' lengths), got "
                                                 f"{_cut(lengths)} = {_grid_size(axes)}")
    else:
        cells = random_n  # the most cells its draws can make
    if cells * n_seeds > MAX_SWEEP_RUNS:
        raise SweepError(source, "seeds", f"expected at most {MAX_SWEEP_RUNS} runs (cells x "
                                          f"seeds), got {cells} x {n_seeds} = "
                                          f"{cells * n_seeds}")


def _grid_size(axes: list[Axis]) -> str:
    """The grid's size for a message: exact while short, else its order of magnitude."""
    log10 = sum(math.log10(len(a.values)) for a in axes)
    return str(math.prod(len(a.values) for a in axes)) if log10 < 30 else f"~10^{log10:.0f}"


def _cut(text: str, limit: int = 60) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _random(source: str, value: Any) -> tuple[int | None, int]:
    if value is None:
        return None, 0
    if not isinstance(value, dict):
        raise SweepError(source, "random", f"expected a table {{ n = N, seed = S }}, "
                                           f"got {show_value(value)}")
    for key in value:
        if key not in ("n", "seed"):
            _unknown(source, key, ["n", "seed"], "random")
    n, seed = value.get("n"), value.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_SWEEP_CELLS:
        raise SweepError(source, "random.n", f"expected an integer in [1, {MAX_SWEEP_CELLS}] "
                                             f"(draws, each a cell at most), got "
                                             f"{show_value(n)}")
    if not _is_seed(seed):
        raise SweepError(source, "random.seed", f"expected a seed (an integer in [0, "
                                                f"{MAX_SEED}]), got {show_value(seed)}")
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
                                         f"got {show_value(table)}")
    axes: list[Axis] = []
    for key, value in _flatten_axes(table):
        path = axis_path(key)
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
                                 f"expected [min, max] (two finite numbers), got {show_value(rng)}")
            if rng[0] > rng[1]:
                raise SweepError(source, f"{path}.range",
                                 f"expected min <= max, got {show_value(rng)}")
            axes.append(Axis(key, (), (rng[0], rng[1])))
            continue
        if not isinstance(value, list):
            raise SweepError(source, path, f"expected an array of values, got {show_value(value)}")
        if not value:
            raise SweepError(source, path, "expected a non-empty array of values, got []")
        texts: set[str] = set()
        for i, v in enumerate(value):
            if cell_text(v) in texts:
                raise SweepError(source, f"{path}[{i}]",
                                 f"expected distinct values, got {show_value(v)} twice")
            texts.add(cell_text(v))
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
