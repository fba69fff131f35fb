"""The benchmark's figures: per scenario, each method's mission-complete rate, steps to first
find and steps to all rescued, with the leaderboard's 95 % intervals (Wilson for the rate, the
order-statistic interval for the medians), the reference method drawn apart. Sizes, fonts and
formats: `sar_viz.runs.figures`."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from sar_viz.runs.figures import PAGE_IN, PlotOptions, figure_style, pyplot, save_figure
from sar_viz.sweeps.benchmark.leaderboard import FIGURES, Entry
from sar_viz.sweeps.benchmark.suite import REFERENCE

__all__ = ["PLOTTED", "benchmark_figures", "plot_stem", "write_benchmark_plots"]

PLOTTED = ("complete_rate", "steps_first_find_median", "steps_all_rescued_median")
_FIGURE = {f.name: f for f in FIGURES}


def plot_stem(scenario: str) -> str:
    """A scenario label as a file name: `leaderboard_<label>` (other characters as `_`)."""
    return "leaderboard_" + ("".join(c if c.isalnum() or c in "-." else "_" for c in scenario)
                             .strip("._") or "scenario")


def benchmark_figures(entries: list[Entry]) -> dict[str, Any]:
    """One figure per scenario (file stem -> Figure, not saved): a panel per `PLOTTED` figure,
    a row per method."""
    plt = pyplot()
    figures: dict[str, Any] = {}
    for scenario in dict.fromkeys(e.scenario for e in entries):
        own = [e for e in entries if e.scenario == scenario]
        height = max(1.6, 0.9 + 0.22 * len(own))
        fig, axes = plt.subplots(1, len(PLOTTED), figsize=(PAGE_IN, height), sharey=True,
                                 layout="constrained", squeeze=False)
        y = list(range(len(own)))[::-1]  # the reference (first) on top
        for ax, name in zip(axes[0], PLOTTED, strict=True):
            for yi, entry in zip(y, own, strict=True):
                e = entry.figures[name]
                colour = "tab:green" if entry.method == REFERENCE else "tab:blue"
                if math.isnan(e.value):
                    ax.text(0.02, yi, "none", transform=ax.get_yaxis_transform(), va="center",
                            fontsize=6, color="grey")
                    continue
                err = None if math.isnan(e.low) else [[e.value - e.low], [e.high - e.value]]
                ax.errorbar([e.value], [yi], xerr=err, fmt="o", capsize=2, markersize=3,
                            color=colour)
            ax.set_xlabel(_FIGURE[name].label)
            if _FIGURE[name].kind == "rate":
                ax.set_xlim(-0.05, 1.05)
            ax.grid(alpha=0.3, axis="x")
        axes[0][0].set_yticks(y, [e.method.label for e in own])
        axes[0][0].set_ylim(-0.6, len(own) - 0.4)
        fig.suptitle(f"{scenario}: 95 % intervals (rate: Wilson; medians: order statistics)",
                     fontsize=7)
        stem = plot_stem(scenario)
        while stem in figures:  # labels that differ only in characters a file name drops
            stem += "_"
        figures[stem] = fig
    return figures


def write_benchmark_plots(plots: Path, entries: list[Entry],
                          options: PlotOptions | None = None) -> list[Path]:
    """The figures (`benchmark_figures`) into `plots`, in every format of `options` (default:
    PNG at 300 dpi and PDF)."""
    options = options or PlotOptions()
    plots = Path(plots)
    plots.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    with figure_style():
        for stem, fig in benchmark_figures(entries).items():
            written += save_figure(fig, plots / stem, options)
    return written
