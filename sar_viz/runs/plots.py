"""A run's plots/: PNG panels like the paper's Fig. 5, drawn from its metrics.csv.

Drawn with matplotlib's non-interactive Agg backend (imported only when a plot is drawn).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sar_viz.runs.metrics_csv import read_metrics

__all__ = ["write_plots"]


def _runs(values: list[str]) -> list[tuple[int, int, str]]:
    """Run-length encoding: (start index, length, value)."""
    runs: list[tuple[int, int, str]] = []
    for i, v in enumerate(values):
        if runs and runs[-1][2] == v:
            runs[-1] = (runs[-1][0], runs[-1][1] + 1, v)
        else:
            runs.append((i, 1, v))
    return runs


def write_plots(run_dir: Path) -> list[Path]:
    """PNG panels like the paper's Fig. 5 from a run directory's metrics.csv."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    cols = read_metrics(run_dir / "metrics.csv")
    plots = run_dir / "plots"
    plots.mkdir(exist_ok=True)
    written: list[Path] = []
    steps = cols.get("step", [])

    def save(fig: Any, name: str) -> None:
        path = plots / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    for key, label, name in (
        ("avg_belief", "average belief", "avg_belief.png"),
        ("avg_terrain_std", "average terrain std [m]", "terrain_std.png"),
    ):
        fig, ax = plt.subplots(figsize=(5, 3))
        ax.plot(steps, cols.get(key, []), color="tab:green")
        ax.set_xlabel("step")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        save(fig, name)

    fig, ax = plt.subplots(figsize=(5, 3))
    for key in cols:
        if key.startswith("lateral_slope_"):
            ax.plot(steps, cols[key], label=key.removeprefix("lateral_slope_"))
    ax.set_xlabel("step")
    ax.set_ylabel("|lateral slope|")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, "lateral_slopes.png")

    task_keys = [k for k in cols if k.startswith("task_")]
    auto_keys = [k for k in cols if k.startswith("automaton_")]
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 4), sharex=True)
    names = sorted({str(v) for k in task_keys for v in cols[k]})
    colour = {n: plt.get_cmap("tab10")(i % 10) for i, n in enumerate(names)}
    for row, key in enumerate(task_keys):
        for start, length, value in _runs([str(v) for v in cols[key]]):
            axes[0].barh(row, length, left=steps[start], color=colour[value], linewidth=0)
    axes[0].set_yticks(range(len(task_keys)), [k.removeprefix("task_") for k in task_keys])
    handles = [Rectangle((0, 0), 1, 1, color=colour[n]) for n in names]
    axes[0].legend(handles, names, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    axes[0].set_title("tasks and automaton states", fontsize=9)
    for key in auto_keys:
        axes[1].step(steps, cols[key], where="post", label=key.removeprefix("automaton_"))
    axes[1].set_xlabel("step")
    axes[1].set_ylabel("automaton state")
    axes[1].legend(fontsize=7)
    save(fig, "timeline.png")
    return written
