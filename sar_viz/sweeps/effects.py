"""A sweep's summary.md: each axis's effect on each metric, 95 % CIs over seeds (and, for a
two-axis grid, the heatmaps' data)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sar_viz.sweeps.cells import cell_text
from sar_viz.sweeps.spec import Sweep
from sar_viz.sweeps.stats import mean_ci

__all__ = ["SUMMARY_METRICS", "Effects", "Heatmap", "sweep_summary"]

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


def _fmt(mean: float, half: float) -> str:
    if math.isnan(mean):
        return "-"
    return f"{mean:.4g} ± {half:.2g}" if not math.isnan(half) else f"{mean:.4g}"


def sweep_summary(sweep: Sweep, rows: list[dict[str, str]],
                  interrupted: bool = False) -> tuple[str, Effects, Heatmap | None]:
    """summary.md's text, the per-axis effects (mean and 95 % CI over seeds of the metric
    averaged over the other axes' cells) and, for a two-axis grid, the heatmap data."""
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
    lines += ["## All runs", "", "| runs | " + " | ".join(lb for _, lb in SUMMARY_METRICS)
              + " |", "|---" * (len(SUMMARY_METRICS) + 1) + "|",
              f"| {len(ok)} | " + " | ".join(_fmt(*mean_ci(list(_per_seed(ok, name, seeds)
                                                                   .values())))
                                              for name, _ in SUMMARY_METRICS) + " |", ""]
    effects: Effects = {}
    for i, axis in enumerate(sweep.axes):
        section, effects[axis.key] = _axis_section(sweep, i, ok, seeds)
        lines += section
    heatmap = _heatmap(sweep, ok, seeds)
    if heatmap is not None:
        lines += ["Heatmaps of the two axes (mean over seeds): `plots/heatmap_*.png`.", ""]
    if failed:
        lines += _failed_section(sweep, failed)
    return "\n".join(lines), effects, heatmap


def _axis_section(sweep: Sweep, axis_index: int, ok: list[dict[str, str]], seeds: list[str]
                  ) -> tuple[list[str], dict[str, list[tuple[str, float, float]]]]:
    """One axis's table (each value's figures, then each value's difference from the first,
    paired by seed) and its effects: metric label -> [(value label, mean, CI half-width)]."""
    axis = sweep.axes[axis_index]
    effects: dict[str, list[tuple[str, float, float]]] = {label: [] for _, label in SUMMARY_METRICS}
    lines = [f"## {axis.key}", "",
             "| value | runs | " + " | ".join(lb for _, lb in SUMMARY_METRICS) + " |",
             "|---" * (len(SUMMARY_METRICS) + 2) + "|"]
    per_group = []
    for label, pred in _groups(sweep, axis_index, ok):
        members = [r for r in ok if pred(r[axis.key])]
        seed_means = {name: _per_seed(members, name, seeds) for name, _ in SUMMARY_METRICS}
        per_group.append((label, seed_means))
        cells = []
        for name, mlabel in SUMMARY_METRICS:
            mean, half = mean_ci(list(seed_means[name].values()))
            effects[mlabel].append((label, mean, half))
            cells.append(_fmt(mean, half))
        lines.append(f"| {label} | {len(members)} | " + " | ".join(cells) + " |")
    first_label, first = per_group[0] if per_group else ("", {})
    for label, seed_means in per_group[1:]:
        cells = []
        for name, _ in SUMMARY_METRICS:
            diffs = [seed_means[name][s] - first[name][s] for s in seeds
                     if s in seed_means[name] and s in first[name]]
            cells.append(_fmt(*mean_ci(diffs)))
        lines.append(f"| {label} - {first_label} | | " + " | ".join(cells) + " |")
    lines.append("")
    return lines, effects


def _heatmap(sweep: Sweep, ok: list[dict[str, str]], seeds: list[str]) -> Heatmap | None:
    """A two-axis grid's mean over seeds of every metric in each cell (None for any other)."""
    if sweep.random_n is not None or len(sweep.axes) != 2 or not ok:
        return None
    a, b = sweep.axes
    la, lb = [cell_text(v) for v in a.values], [cell_text(v) for v in b.values]
    grids: dict[str, list[list[float]]] = {}
    for name, mlabel in SUMMARY_METRICS:
        grids[mlabel] = [[mean_ci(list(_per_seed(
            [r for r in ok if r[a.key] == x and r[b.key] == y], name, seeds).values()))[0]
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
