"""A sweep's summary.md: each axis's effect on each metric with its 95 % interval (and, for a
two-axis grid, the heatmaps' data).

A measured quantity is the mean over seeds of the metric averaged over the other axes' cells,
with its Student-t interval over seeds; a difference is paired by seed against the axis's
first value. A yes/no outcome (`SummaryMetric.proportion`) is the fraction of the runs, with
its Wilson score interval and the count; its difference has Newcombe's interval
(`sar_viz.sweeps.stats`). "steps to complete" averages the completed runs only and says how
many of the runs completed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sar_viz.sweeps.cells import cell_text
from sar_viz.sweeps.spec import Sweep
from sar_viz.sweeps.stats import mean_ci, proportion_difference, wilson_interval

__all__ = ["SUMMARY_METRICS", "Effects", "Heatmap", "Point", "SummaryMetric", "sweep_summary"]


@dataclass(frozen=True)
class SummaryMetric:
    """A column of summary.md: a runs.csv figure (or one derived from it)."""

    name: str
    label: str
    """The column's heading, with its unit."""
    proportion: bool = False
    """A yes/no outcome per run: a fraction of the runs with a Wilson interval."""


SUMMARY_METRICS: tuple[SummaryMetric, ...] = (
    SummaryMetric("mission_complete", "mission complete [fraction]", proportion=True),
    SummaryMetric("complete_step", "steps to complete, completed runs only [steps]"),
    SummaryMetric("mean_belief_200", "mean avg. belief, steps 1-200 [-]"),
    SummaryMetric("std_reduction_200", "terrain-std reduction after 200 steps [-]"),
    SummaryMetric("mean_lateral_slope", "bipeds' mean abs. lateral slope [m/m]"),
    SummaryMetric("s1_by_quadrotor", "S1 rescued by a quadrotor [fraction]", proportion=True),
)


@dataclass(frozen=True)
class Point:
    """One value's figure of a metric: the estimate and its 95 % interval [low, high]
    (NaN where there is none)."""

    label: str
    estimate: float
    low: float
    high: float


Effects = dict[str, dict[str, list[Point]]]
"""axis key -> metric name -> a Point per value of the axis."""
Heatmap = tuple[str, list[str], str, list[str], dict[str, list[list[float]]]]
"""(axis A, A's value labels, axis B, B's value labels, metric name -> estimate[a][b])."""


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


def _count(rows: list[dict[str, str]], name: str) -> tuple[int, int]:
    """(runs with the outcome, runs with a value) of a yes/no metric."""
    values = [v for r in rows if not math.isnan(v := _metric(r, name))]
    return int(sum(values)), len(values)


def _fmt(mean: float, half: float) -> str:
    if math.isnan(mean):
        return "-"
    return f"{mean:.4g} ± {half:.2g}" if not math.isnan(half) else f"{mean:.4g}"


def _fmt_interval(estimate: float, low: float, high: float) -> str:
    return "-" if math.isnan(estimate) else f"{estimate:.3g} [{low:.3g}, {high:.3g}]"


def _completed(rows: list[dict[str, str]]) -> str:
    done = sum(not math.isnan(_metric(r, "complete_step")) for r in rows)
    return f" ({done} of {len(rows)} completed)"


def _figure(metric: SummaryMetric, rows: list[dict[str, str]], seeds: list[str],
            label: str) -> tuple[str, Point]:
    """A group's cell text and Point for one metric."""
    if metric.proportion:
        k, n = _count(rows, metric.name)
        if n == 0:
            return "-", Point(label, math.nan, math.nan, math.nan)
        low, high = wilson_interval(k, n)
        return (f"{_fmt_interval(k / n, low, high)} ({k} of {n})",
                Point(label, k / n, low, high))
    mean, half = mean_ci(list(_per_seed(rows, metric.name, seeds).values()))
    text = _fmt(mean, half)
    if metric.name == "complete_step":
        text += _completed(rows)
    return text, Point(label, mean, mean - half, mean + half)


def sweep_summary(sweep: Sweep, rows: list[dict[str, str]],
                  interrupted: bool = False) -> tuple[str, Effects, Heatmap | None]:
    """summary.md's text, the per-axis effects (each value's figure and 95 % interval) and,
    for a two-axis grid, the heatmap data."""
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
              "paired by seed against the axis's first value. A [fraction] is the share of the "
              "runs with that outcome, with its 95 % Wilson score interval [low, high] and the "
              "count; its difference from the first value has Newcombe's hybrid score interval "
              "(the runs taken as independent). Steps to complete averages the completed runs "
              "only.", ""]
    lines += ["## All runs", "", "| runs | " + " | ".join(m.label for m in SUMMARY_METRICS)
              + " |", "|---" * (len(SUMMARY_METRICS) + 1) + "|",
              f"| {len(ok)} | " + " | ".join(_figure(m, ok, seeds, "all")[0]
                                              for m in SUMMARY_METRICS) + " |", ""]
    effects: Effects = {}
    for i, axis in enumerate(sweep.axes):
        section, effects[axis.key] = _axis_section(sweep, i, ok, seeds)
        lines += section
    heatmap = _heatmap(sweep, ok, seeds)
    if heatmap is not None:
        lines += ["Heatmaps of the two axes (mean over seeds; a [fraction]: the share of the "
                  "cell's runs): `plots/heatmap_<metric>.png` and `.pdf`.", ""]
    if failed:
        lines += _failed_section(sweep, failed)
    return "\n".join(lines), effects, heatmap


def _axis_section(sweep: Sweep, axis_index: int, ok: list[dict[str, str]], seeds: list[str]
                  ) -> tuple[list[str], dict[str, list[Point]]]:
    """One axis's table (each value's figures, then each value's difference from the first)
    and its effects: metric name -> a Point per value."""
    axis = sweep.axes[axis_index]
    effects: dict[str, list[Point]] = {m.name: [] for m in SUMMARY_METRICS}
    lines = [f"## {axis.key}", "",
             "| value | runs | " + " | ".join(m.label for m in SUMMARY_METRICS) + " |",
             "|---" * (len(SUMMARY_METRICS) + 2) + "|"]
    groups = []
    for label, pred in _groups(sweep, axis_index, ok):
        members = [r for r in ok if pred(r[axis.key])]
        groups.append((label, members))
        cells = []
        for metric in SUMMARY_METRICS:
            text, point = _figure(metric, members, seeds, label)
            effects[metric.name].append(point)
            cells.append(text)
        lines.append(f"| {label} | {len(members)} | " + " | ".join(cells) + " |")
    first_label, first = groups[0] if groups else ("", [])
    for label, members in groups[1:]:
        cells = [_difference(metric, members, first, seeds) for metric in SUMMARY_METRICS]
        lines.append(f"| {label} - {first_label} | | " + " | ".join(cells) + " |")
    lines.append("")
    return lines, effects


def _difference(metric: SummaryMetric, rows: list[dict[str, str]],
                first: list[dict[str, str]], seeds: list[str]) -> str:
    """A value's difference from the axis's first value: of the fractions (Newcombe), or the
    mean and t-interval of the per-seed differences."""
    if metric.proportion:
        (ka, na), (kb, nb) = _count(rows, metric.name), _count(first, metric.name)
        return _fmt_interval(*proportion_difference(ka, na, kb, nb))
    mine, theirs = _per_seed(rows, metric.name, seeds), _per_seed(first, metric.name, seeds)
    diffs = [mine[s] - theirs[s] for s in seeds if s in mine and s in theirs]
    text = _fmt(*mean_ci(diffs))
    if metric.name == "complete_step" and text != "-":
        text += f" ({len(diffs)} seeds completed in both)"
    return text


def _heatmap(sweep: Sweep, ok: list[dict[str, str]], seeds: list[str]) -> Heatmap | None:
    """A two-axis grid's figure of every metric in each cell (None for any other sweep): the
    mean over seeds, or a yes/no outcome's share of the cell's runs."""
    if sweep.random_n is not None or len(sweep.axes) != 2 or not ok:
        return None
    a, b = sweep.axes
    la, lb = [cell_text(v) for v in a.values], [cell_text(v) for v in b.values]
    grids: dict[str, list[list[float]]] = {}
    for metric in SUMMARY_METRICS:
        grids[metric.name] = [[_figure(metric, [r for r in ok if r[a.key] == x
                                                and r[b.key] == y], seeds, "")[1].estimate
                               for y in lb] for x in la]
    return a.key, la, b.key, lb, grids


def _failed_section(sweep: Sweep, failed: list[dict[str, str]]) -> list[str]:
    lines = ["## Failed runs", "", "| " + " | ".join(a.key for a in sweep.axes)
             + " | seed | error |", "|---" * (len(sweep.axes) + 2) + "|"]
    for r in failed:
        lines.append("| " + " | ".join(r[a.key] for a in sweep.axes)
                     + f" | {r['seed']} | {r['error'].replace('|', '/')} |")
    lines.append("")
    return lines
