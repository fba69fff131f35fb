"""A run's plots/: panels like the paper's Fig. 5, drawn from its metrics.csv.

Each panel's x axis is the step, with the mission time t = step x D on top (D: the scenario's
`mpc.step_s`, read from the run's scenario.toml); every quantity has its unit. The time series
mark when each subject was found (dotted) and rescued (solid), from summary.json. The timeline
shows each robot's task and each subject's automaton state, the state labelled with what it
waits for (metrics.csv's `waiting_for_<subject>`), not its bare number.

Sizes, fonts and formats: `sar_viz.runs.figures` (PNG and PDF by default).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sar_viz.runs.figures import (
    COLUMN_IN,
    PAGE_IN,
    PlotOptions,
    add_time_axis,
    figure_style,
    pyplot,
    save_figure,
)
from sar_viz.runs.metrics_csv import read_metrics

__all__ = ["RUN_FIGURES", "SubjectEvents", "run_figures", "step_seconds", "subject_events",
           "write_plots"]

RUN_FIGURES = ("avg_belief", "terrain_std", "lateral_slopes", "timeline")
"""The figures of a run's plots/, each written as <name>.<format>."""
PANEL_SIZE_IN = (COLUMN_IN, 2.3)
MIN_LABELLED_FRACTION = 0.07
"""A timeline segment this share of the run (or longer) carries its state's number."""


@dataclass(frozen=True)
class SubjectEvents:
    """When a subject was found and rescued (None: not in this run)."""

    subject_id: str
    found_step: int | None
    rescued_step: int | None
    rescued_by: str | None = None


def _runs(values: list[Any]) -> list[tuple[int, int, Any]]:
    """Run-length encoding: (start index, length, value)."""
    runs: list[tuple[int, int, Any]] = []
    for i, v in enumerate(values):
        if runs and runs[-1][2] == v:
            runs[-1] = (runs[-1][0], runs[-1][1] + 1, v)
        else:
            runs.append((i, 1, v))
    return runs


def step_seconds(run_dir: Path, cols: dict[str, list[Any]]) -> float | None:
    """D [s]: the run's scenario.toml `mpc.step_s`, else t_s / step from metrics.csv; None if
    neither says."""
    try:
        with open(Path(run_dir) / "scenario.toml", "rb") as f:
            value = tomllib.load(f).get("mpc", {}).get("step_s")
        if isinstance(value, int | float) and value > 0:
            return float(value)
    except (OSError, tomllib.TOMLDecodeError):
        pass
    for step, t in zip(cols.get("step", []), cols.get("t_s", []), strict=False):
        if isinstance(step, int) and step > 0 and isinstance(t, int | float) and t > 0:
            return float(t) / step
    return None


def subject_events(run_dir: Path) -> list[SubjectEvents]:
    """Each subject's found and rescued steps from summary.json (none if it is missing)."""
    try:
        subjects = json.loads((Path(run_dir) / "summary.json").read_text()).get("subjects", {})
    except (OSError, ValueError):
        return []
    return [SubjectEvents(sid, info.get("found_step"), info.get("rescued_step"),
                          info.get("rescued_by")) for sid, info in subjects.items()]


def _mark_events(ax: Any, events: list[SubjectEvents], labels: bool = True) -> None:
    """A dotted line where a subject was found, a solid one where it was rescued, each named
    at the top of the axes."""
    import matplotlib.transforms as mtransforms

    colours = pyplot().get_cmap("Dark2")
    at_top = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    marks = sorted((step, i, style, f"{ev.subject_id} {what}")
                   for i, ev in enumerate(events)
                   for step, style, what in ((ev.found_step, ":", "found"),
                                             (ev.rescued_step, "-", "rescued"))
                   if step is not None)
    lo, hi = ax.get_xlim()
    last_at: dict[int, float] = {}  # label level -> step of the last label written there
    for step, i, style, text in marks:
        ax.axvline(step, color=colours(i % 8), linestyle=style, linewidth=0.8, alpha=0.9)
        if not labels:
            continue
        # a label closer than 4 % of the axis to the previous one goes one level down
        level = next((k for k in range(3) if step - last_at.get(k, -math.inf)
                      >= 0.04 * (hi - lo)), 0)
        last_at[level] = step
        ax.text(step, 0.98 - 0.33 * level, text, transform=at_top, rotation=90, ha="center",
                va="top", fontsize=5.5, color=colours(i % 8),
                bbox={"boxstyle": "square,pad=0.1", "facecolor": "white", "alpha": 0.8,
                      "linewidth": 0})


def _series(steps: list[Any], series: Sequence[tuple[str | None, list[Any]]], ylabel: str,
            step_s: float | None, events: list[SubjectEvents]) -> Any:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=PANEL_SIZE_IN, layout="constrained")
    for label, values in series:
        ax.plot(steps, values, label=label)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    add_time_axis(ax, step_s)
    _mark_events(ax, events)
    if any(label for label, _ in series):
        ax.legend(loc="upper right")
    return fig


def _timeline(cols: dict[str, list[Any]], steps: list[Any], step_s: float | None,
              events: list[SubjectEvents]) -> Any:
    """Tasks per robot (top) and automaton states per subject (bottom), each state's segment
    coloured by what the automaton waits for in it and numbered (q<state>) where it fits."""
    plt = pyplot()
    from matplotlib.patches import Rectangle

    task_keys = [k for k in cols if k.startswith("task_")]
    auto_keys = [k for k in cols if k.startswith("automaton_")]
    n_rows = max(1, len(task_keys)) + max(1, len(auto_keys))
    fig, axes = plt.subplots(
        2, 1, figsize=(PAGE_IN, min(9.0, 1.3 + 0.2 * n_rows)), sharex=True, layout="constrained",
        gridspec_kw={"height_ratios": [max(1, len(task_keys)), max(1, len(auto_keys))]})
    span = (steps[-1] - steps[0] + 1) if steps else 1
    names = sorted({str(v) for k in task_keys for v in cols[k]})
    colour = {n: plt.get_cmap("tab10")(i % 10) for i, n in enumerate(names)}
    for row, key in enumerate(task_keys):
        for start, length, value in _runs([str(v) for v in cols[key]]):
            axes[0].barh(row, length, left=steps[start], color=colour[value], linewidth=0)
    axes[0].set_yticks(range(len(task_keys)), [k.removeprefix("task_") for k in task_keys])
    axes[0].legend([Rectangle((0, 0), 1, 1, color=colour[n]) for n in names], names,
                   title="task", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[0].set_ylabel("robot")

    def waits(key: str) -> list[str]:
        sid = key.removeprefix("automaton_")
        texts = cols.get(f"waiting_for_{sid}")
        if texts is None:  # a run directory written before the column existed
            return [f"state {v}" for v in cols[key]]
        return [str(t) for t in texts]

    segments = {key: _runs(list(zip(cols[key], waits(key), strict=True))) for key in auto_keys}
    meanings = sorted({w for runs in segments.values() for *_, (_, w) in runs})
    shade = {m: plt.get_cmap("Set2")(i % 8) for i, m in enumerate(meanings)}
    for row, key in enumerate(auto_keys):
        for start, length, (state, meaning) in segments[key]:
            axes[1].barh(row, length, left=steps[start], color=shade[meaning], linewidth=0.4,
                         edgecolor="white")
            if length / span >= MIN_LABELLED_FRACTION:
                axes[1].text(steps[start] + length / 2, row, f"q{state}", ha="center",
                             va="center", fontsize=6)
    axes[1].set_yticks(range(len(auto_keys)), [k.removeprefix("automaton_") for k in auto_keys])
    axes[1].legend([Rectangle((0, 0), 1, 1, color=shade[m]) for m in meanings],
                   [_meaning(m) for m in meanings], title="automaton waits for",
                   loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[1].set_ylabel("subject")
    for ax in axes:
        _mark_events(ax, events, labels=ax is axes[0])
    add_time_axis(axes[0], step_s)
    axes[0].set_xlabel("")
    axes[1].set_xlabel("step" if step_s is None else f"step (D = {step_s:g} s)")
    return fig


def _meaning(waiting_for: str) -> str:
    """A legend entry: the observation the automaton needs next, or its end."""
    return {"accepted": "nothing: accepted (done)",
            "unsatisfiable": "nothing: unsatisfiable"}.get(waiting_for, waiting_for)


def run_figures(run_dir: Path) -> dict[str, Any]:
    """The figures of a run directory (name -> matplotlib Figure, `RUN_FIGURES`), not saved:
    draw them inside `figure_style()` to get the paper's text sizes."""
    run_dir = Path(run_dir)
    cols = read_metrics(run_dir / "metrics.csv")
    steps = cols.get("step", [])
    step_s = step_seconds(run_dir, cols)
    events = subject_events(run_dir)
    slopes = [(k.removeprefix("lateral_slope_"), [abs(_number(v)) for v in vals])
              for k, vals in cols.items() if k.startswith("lateral_slope_")]
    return {
        "avg_belief": _series(steps, [(None, cols.get("avg_belief", []))],
                              "average belief [-]", step_s, events),
        "terrain_std": _series(steps, [(None, cols.get("avg_terrain_std", []))],
                               "average terrain std [m]", step_s, events),
        "lateral_slopes": _series(steps, slopes, "|lateral slope| [m/m]", step_s, events),
        "timeline": _timeline(cols, steps, step_s, events),
    }


def _number(value: Any) -> float:
    return float(value) if isinstance(value, int | float) else math.nan


def write_plots(run_dir: Path, options: PlotOptions | None = None) -> list[Path]:
    """The run's figures (`RUN_FIGURES`) into `run_dir`/plots/, each in every format of
    `options` (default: PNG at 300 dpi and PDF)."""
    options = options or PlotOptions()
    plots = Path(run_dir) / "plots"
    plots.mkdir(exist_ok=True)
    written: list[Path] = []
    with figure_style():
        for name, fig in run_figures(run_dir).items():
            written += save_figure(fig, plots / name, options)
    return written
