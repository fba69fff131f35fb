"""Figures fit for a paper: their sizes, fonts and file formats, shared by every panel a run,
a sweep or an experiment draws (`sar_viz.runs.plots`, `sar_viz.sweeps.plots`).

A panel is one column of a two-column paper wide (IEEE: 3.5 in), a timeline the whole page
width (7.16 in), with 8 pt text: printed at 100 %, its text is as large as the paper's. Each
figure is written in every format asked for: PNG at `dpi` (300 by default, the usual print
requirement for raster images), PDF and SVG as vector graphics (the PDF's fonts embedded as
TrueType, as publishers ask, not Type 3). The PDF and SVG carry no creation date, so the same
run draws the same files.

matplotlib is imported only when a figure is drawn (with its non-interactive Agg backend).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["COLUMN_IN", "DEFAULT_DPI", "DEFAULT_FORMATS", "MAX_DPI", "MIN_DPI", "PAGE_IN",
           "PLOT_FORMATS", "PlotOptions", "add_time_axis", "figure_style", "parse_formats",
           "pyplot", "save_figure", "unit_of_key"]

PLOT_FORMATS = ("png", "pdf", "svg")
"""The formats a figure can be written in."""
DEFAULT_FORMATS = ("png", "pdf")
DEFAULT_DPI = 300
"""PNG resolution: a column-wide panel is 1050 pixels wide, print quality."""
MIN_DPI, MAX_DPI = 50, 1200
"""The resolutions accepted: at 1200 dpi a page-wide figure is 8600 pixels wide (~200 MB of
raster while drawn); more is refused before anything is drawn."""
COLUMN_IN = 3.5
"""One column of a two-column paper [in]."""
PAGE_IN = 7.16
"""The text width of a two-column paper [in]."""
FONT_PT = 8.0

_UNIT_SUFFIXES = (("_mps", "m/s"), ("_deg", "deg"), ("_rad", "rad"), ("_m", "m"), ("_s", "s"),
                  ("_steps", "steps"))


@dataclass(frozen=True)
class PlotOptions:
    """Which files each figure is written as, and the PNGs' resolution."""

    formats: tuple[str, ...] = DEFAULT_FORMATS
    dpi: int = DEFAULT_DPI

    def __post_init__(self) -> None:
        unknown = [f for f in self.formats if f not in PLOT_FORMATS]
        if unknown or not self.formats:
            raise ValueError(f"plot formats: expected some of {', '.join(PLOT_FORMATS)}, got "
                             f"{','.join(self.formats) or 'none'}")
        if not MIN_DPI <= self.dpi <= MAX_DPI:
            raise ValueError(f"plot dpi: expected {MIN_DPI}..{MAX_DPI}, got {self.dpi}")


def parse_formats(text: str) -> tuple[str, ...]:
    """`png,pdf,svg` (any of them, in any order, case and spaces ignored) -> the formats in
    `PLOT_FORMATS` order; ValueError naming what is not a format."""
    names = [t.strip().lower() for t in text.split(",") if t.strip()]
    unknown = [n for n in names if n not in PLOT_FORMATS]
    if unknown or not names:
        raise ValueError(f"expected a comma-separated list of {', '.join(PLOT_FORMATS)}, got "
                         f"{text!r}")
    return tuple(f for f in PLOT_FORMATS if f in names)


def unit_of_key(key: str) -> str | None:
    """The unit of a scenario key path, from the naming rule of its fields (`size_m` [m],
    `step_s` [s], `v_max_mps` [m/s], `..._deg`, `..._rad`, `..._steps`); None for one without
    (a weight, a count, an on/off option)."""
    name = key.rsplit(".", 1)[-1]
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return None


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@contextmanager
def figure_style() -> Iterator[Any]:
    """pyplot with the paper's text sizes and embedded TrueType fonts, for the figures drawn
    (and saved) inside the block."""
    plt = pyplot()
    with plt.rc_context({
        "font.size": FONT_PT, "axes.titlesize": FONT_PT, "axes.labelsize": FONT_PT,
        "xtick.labelsize": FONT_PT - 1, "ytick.labelsize": FONT_PT - 1,
        "legend.fontsize": FONT_PT - 1.5, "lines.linewidth": 1.0, "axes.linewidth": 0.6,
        "grid.linewidth": 0.4, "pdf.fonttype": 42, "ps.fonttype": 42,
    }):
        yield plt


def add_time_axis(ax: Any, step_s: float | None) -> None:
    """The step below, the mission time t = step x D [s] above (D = `step_s`, the scenario's
    `mpc.step_s`; without it, the step alone)."""
    if step_s is None or not step_s > 0:
        ax.set_xlabel("step")
        return
    d = float(step_s)
    ax.set_xlabel(f"step (D = {d:g} s)")
    top = ax.secondary_xaxis("top", functions=(lambda s: s * d, lambda t: t / d))
    top.set_xlabel("time t = step × D [s]")


def save_figure(fig: Any, stem: Path, options: PlotOptions) -> list[Path]:
    """Write `fig` as `stem`.<format> for each format asked for, then close it."""
    plt = pyplot()
    written = []
    try:
        for fmt in options.formats:
            path = stem.with_name(f"{stem.name}.{fmt}")
            metadata: dict[str, Any] = {"pdf": {"CreationDate": None},
                                        "svg": {"Date": None}}.get(fmt, {})
            fig.savefig(path, format=fmt, dpi=options.dpi, metadata=metadata)
            written.append(path)
    finally:
        plt.close(fig)
    return written
