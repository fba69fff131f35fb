"""The leaderboard: per scenario and method, each figure over the seeds with its 95 % interval,
and its difference to the reference method (auction + mpc) paired by seed.

From runs.csv's rows alone (the failed ones left out), so it can be recomputed from the table:
  a rate (mission complete)    the share of runs, Wilson score interval; the difference over
                               the seeds both methods ran, Newcombe's hybrid score interval
  a median (steps to first     over the runs where it happened (`_n` says how many), the
    find / to all rescued,     order-statistic interval (none below 6 values); the difference:
    tick p50)                  the median of the per-seed differences over the seeds where it
                               happened under both, with the same interval
  a mean (lateral slope,       over the runs with a value, Student-t interval; the difference:
    distances)                 the mean of the per-seed differences, Student-t interval
(`sar_viz.sweeps.stats`). The reference's own row has no differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from sar_viz.sweeps.benchmark.suite import REFERENCE, Method, Suite
from sar_viz.sweeps.stats import mean_ci, median_ci, proportion_difference, wilson_interval

__all__ = ["FIGURES", "LEADERBOARD_COLUMNS", "Entry", "Estimate", "Figure", "csv_row",
           "leaderboard", "number"]

Kind = Literal["rate", "median", "mean"]


@dataclass(frozen=True)
class Figure:
    """A leaderboard figure: a runs.csv column summarised over the runs."""

    name: str
    """Its column in leaderboard.csv."""
    column: str
    """The runs.csv column it summarises."""
    kind: Kind
    label: str
    """Heading in leaderboard.md and on the plots, with the unit."""
    digits: int
    """Decimals in leaderboard.md."""


FIGURES: tuple[Figure, ...] = (
    Figure("complete_rate", "mission_complete", "rate", "mission complete [fraction]", 2),
    Figure("steps_first_find_median", "first_found_step", "median",
           "steps to first find, median [steps]", 1),
    Figure("steps_all_rescued_median", "complete_step", "median",
           "steps to all rescued, median [steps]", 1),
    Figure("lateral_slope_search_mean", "lateral_slope_search", "mean",
           "bipeds' abs. lateral slope while searching, mean [m/m]", 4),
    Figure("distance_walked_per_biped_m", "distance_walked_per_biped_m", "mean",
           "distance walked per biped, mean [m]", 1),
    Figure("distance_flown_per_quad_m", "distance_flown_per_quad_m", "mean",
           "distance flown per quadrotor, mean [m]", 1),
    Figure("tick_p50_ms", "tick_p50_ms", "median", "tick p50, median over runs [ms]", 1),
)
_SUFFIXES = ("", "_lo", "_hi", "_n", "_diff", "_diff_lo", "_diff_hi", "_diff_n")
LEADERBOARD_COLUMNS = ("scenario", "search", "motion", "runs",
                       *(f.name + s for f in FIGURES for s in _SUFFIXES))
"""leaderboard.csv's columns: per figure its estimate, interval, count, and difference to the
reference with its interval and the number of paired seeds."""


@dataclass(frozen=True)
class Estimate:
    """A figure (or a difference) with its 95 % interval [low, high] (NaN where none) and the
    number of runs (or paired seeds) it is over."""

    value: float
    low: float
    high: float
    n: int


@dataclass(frozen=True)
class Entry:
    """One leaderboard row: a method on a scenario."""

    scenario: str
    method: Method
    runs: int
    """Runs without an error."""
    figures: dict[str, Estimate]
    diffs: dict[str, Estimate] | None
    """Differences to the reference (this method - reference); None for the reference."""


def number(text: str) -> float:
    """A runs.csv cell as a number: true / false as 1 / 0, an empty cell as NaN."""
    if text in ("true", "false"):
        return 1.0 if text == "true" else 0.0
    try:
        return float(text)
    except ValueError:
        return math.nan


def _estimate(kind: Kind, values: list[float]) -> Estimate:
    present = [v for v in values if not math.isnan(v)]
    if kind == "rate":
        k, n = int(sum(present)), len(present)
        low, high = wilson_interval(k, n)
        return Estimate(k / n if n else math.nan, low, high, n)
    if kind == "median":
        value, low, high = median_ci(present)
        return Estimate(value, low, high, len(present))
    mean, half = mean_ci(present)
    return Estimate(mean, mean - half, mean + half, len(present))


def _difference(kind: Kind, pairs: list[tuple[float, float]]) -> Estimate:
    """`pairs`: (this method's, the reference's) value per seed both ran."""
    if kind == "rate":
        n = len(pairs)
        if n == 0:
            return Estimate(math.nan, math.nan, math.nan, 0)
        d, low, high = proportion_difference(int(sum(a for a, _ in pairs)), n,
                                             int(sum(b for _, b in pairs)), n)
        return Estimate(d, low, high, n)
    return _estimate(kind, [a - b for a, b in pairs if not (math.isnan(a) or math.isnan(b))])


def leaderboard(suite: Suite, rows: list[dict[str, str]]) -> list[Entry]:
    """Every (scenario, method) of the suite, in its order, from runs.csv's rows of the
    suite's runs (failed rows and runs of other seeds are left out)."""
    seeds = {str(s) for s in suite.seeds}
    ok: dict[tuple[str, str, str], dict[str, dict[str, str]]] = {}
    for row in rows:
        if not row["error"] and row["seed"] in seeds:
            ok.setdefault((row["scenario"], row["search"], row["motion"]), {})[row["seed"]] = row
    entries = []
    for scenario in suite.scenarios:
        reference = ok.get((scenario.label, REFERENCE.search, REFERENCE.motion), {})
        for method in suite.methods:
            runs = ok.get((scenario.label, method.search, method.motion), {})
            figures = {f.name: _estimate(f.kind, [number(r[f.column]) for r in runs.values()])
                       for f in FIGURES}
            diffs = None
            if method != REFERENCE:
                common = [s for s in runs if s in reference]
                diffs = {f.name: _difference(f.kind, [(number(runs[s][f.column]),
                                                       number(reference[s][f.column]))
                                                      for s in common])
                         for f in FIGURES}
            entries.append(Entry(scenario.label, method, len(runs), figures, diffs))
    return entries


def _text(value: float) -> str:
    return "" if math.isnan(value) else repr(float(value))


def csv_row(entry: Entry) -> dict[str, str]:
    """An entry as leaderboard.csv spells it (full precision; an empty cell: none)."""
    row = {"scenario": entry.scenario, "search": entry.method.search,
           "motion": entry.method.motion, "runs": str(entry.runs)}
    for f in FIGURES:
        e = entry.figures[f.name]
        row.update({f.name: _text(e.value), f"{f.name}_lo": _text(e.low),
                    f"{f.name}_hi": _text(e.high), f"{f.name}_n": str(e.n)})
        d = entry.diffs[f.name] if entry.diffs is not None else None
        row.update({f"{f.name}_diff": _text(d.value) if d else "",
                    f"{f.name}_diff_lo": _text(d.low) if d else "",
                    f"{f.name}_diff_hi": _text(d.high) if d else "",
                    f"{f.name}_diff_n": str(d.n) if d else ""})
    return row
