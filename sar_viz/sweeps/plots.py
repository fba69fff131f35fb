"""Many runs' panels: a sweep's effects and heatmaps, an experiment's comparison panels.

Every axis has its unit (a sweep axis's from its key: `sar_viz.runs.figures.unit_of_key`); a
yes/no outcome's error bars are its Wilson interval (inside [0, 1]), a measured quantity's the
Student-t interval over seeds. Sizes, fonts and formats: `sar_viz.runs.figures` (PNG and PDF
by default).
"""

from __future__ import annotations

import textwrap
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
    unit_of_key,
)
from sar_viz.sweeps.effects import SUMMARY_METRICS, Effects, Heatmap

__all__ = ["EXPERIMENT_FIGURES", "experiment_figures", "sweep_figures",
           "write_experiment_panels", "write_sweep_plots"]

EXPERIMENT_FIGURES = ("belief_conflict", "terrain_std", "lateral_slopes")
"""An experiment's panels, each written as <name>.<format> into its directory."""
_LABELS = {m.name: m.label for m in SUMMARY_METRICS}
_PROPORTIONS = {m.name for m in SUMMARY_METRICS if m.proportion}


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_") or "axis"


def _wrapped(label: str, width: int = 32) -> str:
    """A metric's label on lines short enough for the side of a panel."""
    return textwrap.fill(label, width=width)


def _axis_label(key: str) -> str:
    """A sweep axis's key with its unit, if its name carries one."""
    unit = unit_of_key(key)
    return key if unit is None else f"{key} [{unit}]"


def sweep_figures(effects: Effects, heatmap: Heatmap | None) -> dict[str, Any]:
    """A sweep's figures, not saved (file stem -> Figure): per axis, each metric's figure and
    95 % interval against the axis's values (`effect_<axis>`); for a two-axis grid, a heatmap
    per metric (`heatmap_<metric>`)."""
    plt = pyplot()
    import numpy as np

    figures: dict[str, Any] = {}
    for axis, metrics in effects.items():
        n = len(metrics)
        cols = min(3, n)
        rows = -(-n // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(PAGE_IN, 2.1 * rows), squeeze=False,
                                 layout="constrained")
        for ax, (name, points) in zip(axes.flat, metrics.items(), strict=False):
            x = np.arange(len(points))
            y = np.array([p.estimate for p in points], float)
            low = np.nan_to_num(y - np.array([p.low for p in points], float))
            high = np.nan_to_num(np.array([p.high for p in points], float) - y)
            ax.errorbar(x, y, yerr=np.vstack([low, high]), fmt="o-", capsize=2, markersize=3,
                        color="tab:blue")
            ax.set_xticks(x, [p.label for p in points], rotation=20)
            ax.set_ylabel(_wrapped(_LABELS.get(name, name)))
            if name in _PROPORTIONS:
                ax.set_ylim(-0.05, 1.05)
            ax.set_xlabel(_axis_label(axis))
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        figures[f"effect_{_slug(axis)}"] = fig
    if heatmap is not None:
        a_key, a_labels, b_key, b_labels, grids = heatmap
        for name, grid in grids.items():
            data = np.array(grid, float)
            height = min(PAGE_IN, max(2.3, 1.0 + 0.35 * len(a_labels)))
            fig, ax = plt.subplots(figsize=(COLUMN_IN, height), layout="constrained")
            image = ax.imshow(np.ma.masked_invalid(data), cmap="viridis", aspect="auto",
                              **({"vmin": 0.0, "vmax": 1.0} if name in _PROPORTIONS else {}))
            ax.set_xticks(range(len(b_labels)), b_labels)
            ax.set_yticks(range(len(a_labels)), a_labels)
            ax.set_xlabel(_axis_label(b_key))
            ax.set_ylabel(_axis_label(a_key))
            for i in range(data.shape[0]):
                for j in range(data.shape[1]):
                    if np.isfinite(data[i, j]):
                        # dark text on viridis' light (yellow-green) end, white on the rest
                        light = float(image.norm(data[i, j])) > 0.6
                        ax.text(j, i, f"{data[i, j]:.3g}", ha="center", va="center",
                                fontsize=6, color="black" if light else "white")
            fig.colorbar(image, ax=ax).set_label(_wrapped(_LABELS.get(name, name), 26))
            figures[f"heatmap_{_slug(name)}"] = fig
    return figures


def write_sweep_plots(plots: Path, effects: Effects, heatmap: Heatmap | None,
                      options: PlotOptions | None = None) -> list[Path]:
    """A sweep's figures (`sweep_figures`) into `plots`, each in every format of `options`
    (default: PNG at 300 dpi and PDF)."""
    options = options or PlotOptions()
    plots = Path(plots)
    plots.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    with figure_style():
        for stem, fig in sweep_figures(effects, heatmap).items():
            written += save_figure(fig, plots / stem, options)
    return written


def experiment_figures(results: list[Any], step_s: float | None = None) -> dict[str, Any]:
    """An experiment's panels, not saved (name -> Figure): average belief and terrain std
    against the step, with and without conflict resolution (mean and one standard deviation
    over seeds), and the bipeds' lateral slopes of the terrain variants. `step_s`: D [s], for
    the time axis on top."""
    plt = pyplot()
    import numpy as np

    def curves(variant: str, attr: str) -> Any:
        return np.array([getattr(r, attr) for r in results if r.variant == variant])

    figures: dict[str, Any] = {}
    for attr, label, name in (("belief_curve", "average belief [-]", "belief_conflict"),
                              ("terrain_std_curve", "average terrain std [m]", "terrain_std")):
        fig, ax = plt.subplots(figsize=(COLUMN_IN, 2.3), layout="constrained")
        for variant, colour in (("full", "tab:green"), ("no_conflict", "tab:red")):
            c = curves(variant, attr)
            if len(c) == 0:
                continue
            mean, sd = c.mean(axis=0), c.std(axis=0)
            ax.plot(mean, color=colour, label=variant)
            ax.fill_between(range(len(mean)), mean - sd, mean + sd, color=colour, alpha=0.2,
                            linewidth=0)
        ax.set_ylabel(label)
        ax.legend(title="mean ± 1 s.d. over seeds")
        ax.grid(alpha=0.3)
        add_time_axis(ax, step_s)
        figures[name] = fig
    variants = [v for v in ("full", "no_traversability", "no_slope_cost", "no_terrain")
                if any(r.variant == v for r in results)]
    fig, ax = plt.subplots(figsize=(COLUMN_IN, 2.3), layout="constrained")
    data = [[r.mean_lateral_slope for r in results if r.variant == v] for v in variants]
    ax.boxplot(data)
    ax.set_xticks(range(1, len(variants) + 1), variants, fontsize=6)
    ax.set_xlabel("variant")
    ax.set_ylabel("bipeds' mean |lateral slope| [m/m]")
    ax.grid(alpha=0.3, axis="y")
    figures["lateral_slopes"] = fig
    return figures


def write_experiment_panels(out: Path, results: list[Any], step_s: float | None = None,
                            options: PlotOptions | None = None) -> list[Path]:
    """An experiment's panels (`experiment_figures`) into `out`, each in every format of
    `options` (default: PNG at 300 dpi and PDF)."""
    options = options or PlotOptions()
    written: list[Path] = []
    with figure_style():
        for name, fig in experiment_figures(results, step_s).items():
            written += save_figure(fig, Path(out) / name, options)
    return written
