"""Benchmark suites: read, checked key by key, and turned into cells x seeds.

A suite file (TOML) names the scenarios, the policies and the seeds::

    description = "every search policy on the bundled maps"   # optional
    scenarios = ["tiny", "maps/valley.toml",                   # bundled names, paths (relative
                 { generate = { size = "60x40", bipeds = 3 }, seed = 2 }]  # to this file),
                                                               # generated maps
    search = ["auction", "greedy"]       # each with every motion policy below
    motion = ["mpc"]
    pairs = [{ search = "auction", motion = "direct" }]        # optional further methods
    seeds = { count = 10, start = 0 }    # or [0, 1, 2]; the mission seeds
    steps = 1000                         # per run (default: each scenario's mission.max_steps)

A method is a (search, motion) pair: the product of `search` and `motion`, then `pairs`, and
the reference `auction` + `mpc` (first; added when not listed: every method's differences are
paired with it on the same scenario and seeds). A cell is a scenario with one method, built by
the sweep's `CellBuilder` with the axes `planner.search` / `planner.motion`, so the scenario
loader checks it as it checks a sweep's cells.

Everything is checked before anything runs, with one line naming the file, the key and the
value (`SweepError`), and the suite's size before any scenario is loaded or generated: at most
`MAX_SUITE_SCENARIOS` scenarios, `MAX_SWEEP_CELLS` cells (scenarios x methods) and
`MAX_SWEEP_RUNS` runs (cells x seeds), computed from the lengths.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, NoReturn

from sar_viz.config import MAX_STEPS, Scenario
from sar_viz.keys import join_path, key_path, show_value, unknown_key_detail
from sar_viz.mission import MissionOptions
from sar_viz.planner.policies import registry
from sar_viz.planner.policies.protocol import PolicyError
from sar_viz.scenario import ScenarioError
from sar_viz.sweeps.benchmark.generated import GENERATE_KEY, generated_entry
from sar_viz.sweeps.cells import Cell, CellBuilder
from sar_viz.sweeps.engine import Task
from sar_viz.sweeps.errors import SweepError
from sar_viz.sweeps.spec import (
    MAX_SWEEP_CELLS,
    MAX_SWEEP_RUNS,
    load_named_scenario,
    parse_seeds,
    read_toml_file,
)

__all__ = ["MAX_LABEL_CHARS", "MAX_SUITE_SCENARIOS", "REFERENCE", "SUITE_DIR_NAME", "TOP_KEYS",
           "Method", "ScenarioEntry", "Suite", "bundled_suites", "load_suite", "suite_from_dict",
           "suite_path"]

TOP_KEYS = ("description", "scenarios", "search", "motion", "pairs", "seeds", "steps")
ENTRY_KEYS = ("scenario", "name", GENERATE_KEY, "seed")
SUITE_DIR_NAME = "suites"
"""The bundled suites: `sar_viz/suites/*.toml`, package data of the wheel."""
MAX_SUITE_SCENARIOS = 64
"""Scenarios of one suite: each is loaded (or generated: up to seconds for a 500 m map) and
checked when the file is read, and each is a leaderboard section and a figure."""
MAX_LABEL_CHARS = 64
"""A scenario's label (its leaderboard column and figure name)."""


@dataclass(frozen=True)
class Method:
    """A search policy with a motion policy."""

    search: str
    motion: str

    @property
    def label(self) -> str:
        return f"{self.search} + {self.motion}"


REFERENCE = Method(registry.DEFAULT_SEARCH, registry.DEFAULT_MOTION)
"""The paper's planner (auction + MPC): every method's differences are paired with it."""


@dataclass(frozen=True)
class ScenarioEntry:
    """One scenario of the suite."""

    label: str
    """Its name in the tables (`scenario` column): the bundled name, the file's scenario name,
    the generated scenario's name, or the entry's `name`."""
    scenario: Scenario
    origin: str
    """Where it came from, for the leaderboard (`bundled`, the path, `generated ...`)."""


@dataclass(frozen=True)
class Suite:
    """A checked suite: its cells (scenario x method) x its seeds are the runs."""

    source: str
    """The suite file (for messages and the leaderboard)."""
    scenarios: tuple[ScenarioEntry, ...]
    methods: tuple[Method, ...]
    """The reference first, then in file order."""
    seeds: tuple[int, ...]
    steps: int | None
    """Step limit of each run; None: each scenario's `mission.max_steps`."""
    cells: tuple[Cell, ...]
    """Scenario-major: every method of the first scenario, then of the second, ..."""
    description: str = ""

    def tasks(self) -> list[Task]:
        """Seed-major, as a sweep's: an interrupted benchmark has whole seeds of every cell."""
        return [Task(cell, seed, self.steps or cell.scenario.mission.max_steps)
                for seed in self.seeds for cell in self.cells]


def bundled_suites() -> dict[str, Path]:
    """The bundled suites by name (`default` -> sar_viz/suites/default.toml)."""
    try:
        folder = resources.files("sar_viz").joinpath(SUITE_DIR_NAME)
    except (ModuleNotFoundError, OSError):  # pragma: no cover - an unusual frozen install
        return {}
    if not isinstance(folder, Path) or not folder.is_dir():
        return {}
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}


def suite_path(name: str | Path) -> Path:
    """A suite argument as a file: a path, or a bundled suite's bare name."""
    text = str(name)
    bundled = bundled_suites()
    if not Path(text).exists() and "/" not in text and not text.endswith(".toml") \
            and text in bundled:
        return bundled[text]
    return Path(name)


def load_suite(path: str | Path) -> Suite:
    """Read and check a suite file (or a bundled suite's name); every scenario is loaded (or
    generated) and every cell built here."""
    p = suite_path(path)
    if not p.is_file() and "/" not in str(path) and not str(path).endswith(".toml"):
        raise SweepError(str(path), "", f"no such suite file (bundled suites: "
                                        f"{', '.join(bundled_suites()) or 'none'})")
    return suite_from_dict(read_toml_file(p, "suite file"), source=str(path), base_dir=p.parent)


def suite_from_dict(data: dict[str, Any], source: str = "<dict>",
                    base_dir: Path | None = None) -> Suite:
    """A checked Suite from parsed TOML; `base_dir` resolves relative scenario paths."""
    for key in data:
        if key not in TOP_KEYS:
            _unknown(source, key, list(TOP_KEYS), "")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError(source, "description", f"expected a string, got {show_value(description)}")
    searches = _names(source, data, "search")
    motions = _names(source, data, "motion")
    methods = _methods(source, searches, motions, data.get("pairs", []))
    seeds = parse_seeds(source, data.get("seeds"))
    steps = data.get("steps")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int)
                              or not 1 <= steps <= MAX_STEPS):
        raise SweepError(source, "steps", f"expected an integer in [1, {MAX_STEPS}] (the "
                                          f"scenario loader's bound on mission.max_steps), got "
                                          f"{show_value(steps)}")
    entries = data.get("scenarios")
    if entries is None:
        raise SweepError(source, "scenarios", "missing required key (expected an array of "
                                              "bundled names, paths or { generate = {...} })")
    if not isinstance(entries, list) or not entries:
        raise SweepError(source, "scenarios", f"expected a non-empty array, got "
                                              f"{show_value(entries)}")
    _check_size(source, len(entries), len(methods), len(seeds))
    scenarios = _scenarios(source, entries, base_dir)
    cells: list[Cell] = []
    for i, entry in enumerate(scenarios):
        builder = CellBuilder(source, entry.scenario)
        for method in methods:
            scenario, _ = builder.scenario_and_options(
                (("planner.search", method.search), ("planner.motion", method.motion)),
                f"scenarios[{i}] ({entry.label}) with {method.label}")
            cells.append(Cell(index=len(cells),
                              values=(("scenario", entry.label), ("search", method.search),
                                      ("motion", method.motion)),
                              scenario=scenario, options=MissionOptions()))
    return Suite(source=source, scenarios=tuple(scenarios), methods=tuple(methods),
                 seeds=seeds, steps=steps, cells=tuple(cells), description=description)


def _unknown(source: str, key: str, valid: list[str], prefix: str) -> NoReturn:
    raise SweepError(source, key_path(prefix, key), unknown_key_detail(key, valid))


def _policy(source: str, where: str, role: registry.Role, name: Any) -> str:
    """A registered policy's name whose module is there; SweepError at `where` otherwise (the
    registered names listed)."""
    if not isinstance(name, str):
        raise SweepError(source, where, f"expected a {role} policy's name (one of "
                                        f"{', '.join(registry.names(role))}), got "
                                        f"{show_value(name)}")
    try:
        info = registry.info(role, name)
    except PolicyError as exc:
        raise SweepError(source, where, str(exc)) from None
    module = info.target.partition(":")[0]
    try:  # found without importing it: a missing module is refused now, not in every run
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise SweepError(source, where, f"{role} policy {name!r} ({info.origin}) is registered "
                                        f"but its module {module} is not installed")
    return name


def _names(source: str, data: dict[str, Any], role: registry.Role) -> list[str]:
    value = data.get(role)
    if value is None:
        raise SweepError(source, role, f"missing required key (expected an array of {role} "
                                       f"policies: {', '.join(registry.names(role))})")
    if not isinstance(value, list) or not value:
        raise SweepError(source, role, f"expected a non-empty array of {role} policies, got "
                                       f"{show_value(value)}")
    names: list[str] = []
    for i, name in enumerate(value):
        names.append(_policy(source, f"{role}[{i}]", role, name))
        if name in names[:-1]:
            raise SweepError(source, f"{role}[{i}]", f"expected distinct names, got {name!r} "
                                                     "twice")
    return names


def _methods(source: str, searches: list[str], motions: list[str], pairs: Any) -> list[Method]:
    methods = [REFERENCE] + [Method(s, m) for s in searches for m in motions]
    if not isinstance(pairs, list):
        raise SweepError(source, "pairs", f"expected an array of {{ search = ..., motion = ... "
                                          f"}}, got {show_value(pairs)}")
    for i, pair in enumerate(pairs):
        where = f"pairs[{i}]"
        if not isinstance(pair, dict):
            raise SweepError(source, where, f"expected {{ search = ..., motion = ... }}, got "
                                            f"{show_value(pair)}")
        for key in pair:
            if key not in ("search", "motion"):
                _unknown(source, key, ["search", "motion"], where)
        for role in ("search", "motion"):
            if role not in pair:
                raise SweepError(source, f"{where}.{role}", "missing required key")
        methods.append(Method(_policy(source, f"{where}.search", "search", pair["search"]),
                              _policy(source, f"{where}.motion", "motion", pair["motion"])))
    return list(dict.fromkeys(methods))  # the reference once, a pair listed twice once


def _check_size(source: str, n_scenarios: int, n_methods: int, n_seeds: int) -> None:
    """The suite's size from its lengths, before any scenario is loaded or generated."""
    if n_scenarios > MAX_SUITE_SCENARIOS:
        raise SweepError(source, "scenarios", f"expected at most {MAX_SUITE_SCENARIOS} "
                                              f"scenarios, got {n_scenarios}")
    cells = n_scenarios * n_methods
    if cells > MAX_SWEEP_CELLS:
        raise SweepError(source, "scenarios", f"expected at most {MAX_SWEEP_CELLS} cells "
                                              f"(scenarios x methods), got {n_scenarios} x "
                                              f"{n_methods} = {cells}")
    if cells * n_seeds > MAX_SWEEP_RUNS:
        raise SweepError(source, "seeds", f"expected at most {MAX_SWEEP_RUNS} runs (scenarios "
                                          f"x methods x seeds), got {n_scenarios} x "
                                          f"{n_methods} x {n_seeds} = {cells * n_seeds}")


def _scenarios(source: str, entries: list[Any], base_dir: Path | None) -> list[ScenarioEntry]:
    out: list[ScenarioEntry] = []
    for i, entry in enumerate(entries):
        where = f"scenarios[{i}]"
        if isinstance(entry, str):
            out.append(_named(source, where, entry, None, base_dir))
        elif isinstance(entry, dict):
            for key in entry:
                if key not in ENTRY_KEYS:
                    _unknown(source, key, list(ENTRY_KEYS), where)
            name = entry.get("name")
            if name is not None and (not isinstance(name, str) or not name.strip()
                                     or len(name) > MAX_LABEL_CHARS or not name.isprintable()
                                     or "|" in name):
                raise SweepError(source, f"{where}.name", f"expected a non-empty line of at "
                                                          f"most {MAX_LABEL_CHARS} printable "
                                                          f"characters without '|' (a table "
                                                          f"cell), got {show_value(name)}")
            if (GENERATE_KEY in entry) == ("scenario" in entry):
                raise SweepError(source, where, "expected either scenario = \"name or path\" "
                                                "or generate = { ... }, got "
                                                + ("both" if GENERATE_KEY in entry else
                                                   "neither"))
            if "scenario" in entry:
                if "seed" in entry:
                    raise SweepError(source, f"{where}.seed", "a seed is for generate = "
                                                              "{ ... } (the mission seeds are "
                                                              "the suite's `seeds`)")
                out.append(_named(source, where, entry["scenario"], name, base_dir))
            else:
                try:
                    label, scenario = generated_entry(entry[GENERATE_KEY], entry.get("seed", 0),
                                                      name)
                except SweepError as exc:  # the adapter names the key inside the entry
                    raise SweepError(source, join_path(where, exc.key) if exc.key else where,
                                     exc.detail) from None
                except ScenarioError as exc:
                    raise SweepError(source, where, f"the generated scenario is refused: "
                                                    f"{exc}") from None
                out.append(ScenarioEntry(label, scenario, f"generated: {_generated_origin(entry)}"))
        else:
            raise SweepError(source, where, f"expected a bundled scenario name, a path or "
                                            f"{{ generate = {{...}}, seed = N }}, got "
                                            f"{show_value(entry)}")
        labels = [e.label for e in out[:-1]]
        if out[-1].label in labels:
            first = labels.index(out[-1].label)
            raise SweepError(source, where, f"the same label as scenarios[{first}] "
                                            f"({out[-1].label!r}): give one a different "
                                            "name = \"...\"")
    return out


def _named(source: str, where: str, name: Any, label: str | None,
           base_dir: Path | None) -> ScenarioEntry:
    scenario = load_named_scenario(source, name, base_dir, key=where)
    bundled = "/" not in str(name) and not str(name).endswith(".toml")
    default = str(name) if bundled else scenario.name
    return ScenarioEntry(label or default[:MAX_LABEL_CHARS], scenario,
                         "bundled" if bundled else str(name))


def _generated_origin(entry: dict[str, Any]) -> str:
    """A generated entry as the leaderboard shows its origin: its options as written."""
    table = entry.get(GENERATE_KEY, {})
    options = ", ".join(f"{k} = {show_value(v)}" for k, v in table.items()) \
        if isinstance(table, dict) else ""
    return f"{{{options}}}, seed = {entry.get('seed', 0)}"
