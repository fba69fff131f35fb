"""Many runs' panels: a sweep's effects and heatmaps, an experiment's comparison panels.

Drawn with matplotlib's non-interactive Agg backend (imported only when a panel is drawn).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["write_experiment_panels", "write_sweep_plots"]


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_") or "axis"


def write_sweep_plots(plots: Path, effects: dict[str, dict[str, list[tuple[str, float, float]]]],
                      heatmap: tuple[str, list[str], str, list[str],
                                     dict[str, list[list[float]]]] | None) -> list[Path]:
    """A sweep's panels: per axis, each metric's mean and 95 % CI against the axis's values
    (`effect_<axis>.png`); for a two-axis grid, a heatmap per metric (`heatmap_<metric>.png`).
    `effects`: axis -> metric label -> [(value label, mean, CI half-width)];
    `heatmap`: (axis A, A's labels, axis B, B's labels, metric label -> mean[a][b])."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    plots = Path(plots)
    plots.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for axis, metrics in effects.items():
        n = len(metrics)
        cols = min(3, n)
        rows = -(-n // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
        for ax, (label, points) in zip(axes.flat, metrics.items(), strict=False):
            x = np.arange(len(points))
            mean = np.array([p[1] for p in points], float)
            half = np.nan_to_num(np.array([p[2] for p in points], float))
            ax.errorbar(x, mean, yerr=half, fmt="o-", capsize=3, color="tab:blue")
            ax.set_xticks(x, [p[0] for p in points], fontsize=7, rotation=20)
            ax.set_title(label, fontsize=9)
            ax.set_xlabel(axis, fontsize=8)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        fig.tight_layout()
        path = plots / f"effect_{_slug(axis)}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    if heatmap is not None:
        a_key, a_labels, b_key, b_labels, grids = heatmap
        for label, grid in grids.items():
            data = np.array(grid, float)
            fig, ax = plt.subplots(figsize=(1.2 * len(b_labels) + 2.5, 0.8 * len(a_labels) + 2))
            image = ax.imshow(np.ma.masked_invalid(data), cmap="viridis", aspect="auto")
            ax.set_xticks(range(len(b_labels)), b_labels, fontsize=8)
            ax.set_yticks(range(len(a_labels)), a_labels, fontsize=8)
            ax.set_xlabel(b_key)
            ax.set_ylabel(a_key)
            ax.set_title(label, fontsize=9)
            for i in range(data.shape[0]):
                for j in range(data.shape[1]):
                    if np.isfinite(data[i, j]):
                        ax.text(j, i, f"{data[i, j]:.3g}", ha="center", va="center",
                                fontsize=7, color="white")
            fig.colorbar(image, ax=ax)
            fig.tight_layout()
            path = plots / f"heatmap_{_slug(label)}.png"
            fig.savefig(path, dpi=100)
            plt.close(fig)
            written.append(path)
    return written


def write_experiment_panels(out: Path, results: list[Any]) -> None:
    """An experiment's panels: average belief and terrain std against the step, with and
    without conflict resolution (mean and one standard deviation over seeds), and the bipeds'
    lateral slopes of the terrain variants."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    def curves(variant: str, attr: str) -> Any:
        return np.array([getattr(r, attr) for r in results if r.variant == variant])

    for attr, label, name in (("belief_curve", "average belief", "belief_conflict.png"),
                              ("terrain_std_curve", "average terrain std [m]", "terrain_std.png")):
        fig, ax = plt.subplots(figsize=(5, 3))
        for variant, colour in (("full", "tab:green"), ("no_conflict", "tab:red")):
            c = curves(variant, attr)
            if len(c) == 0:
                continue
            mean, sd = c.mean(axis=0), c.std(axis=0)
            ax.plot(mean, color=colour, label=variant)
            ax.fill_between(range(len(mean)), mean - sd, mean + sd, color=colour, alpha=0.2)
        ax.set_xlabel("step")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
    variants = [v for v in ("full", "no_traversability", "no_slope_cost", "no_terrain")
                if any(r.variant == v for r in results)]
    fig, ax = plt.subplots(figsize=(5.5, 3))
    data = [[r.mean_lateral_slope for r in results if r.variant == v] for v in variants]
    ax.boxplot(data)
    ax.set_xticks(range(1, len(variants) + 1), variants, fontsize=7)
    ax.set_ylabel("mean |lateral slope|")
    fig.tight_layout()
    fig.savefig(out / "lateral_slopes.png", dpi=110)
    plt.close(fig)

