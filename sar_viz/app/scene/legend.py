"""The scene's legend as HTML (pure functions, no viser): a colour bar per coloured layer.

A bar is the layer's colour map as a CSS gradient (the very stops the scene interpolates, see
`colors.css_gradient`), the scale's ends with units, and a bracket over the part of the scale the
data cover now ("now 0.02 - 0.41 m"), so a fixed scale still tells how far the map has come.
Categorical keys (subject status, robots) follow as swatches, then the marks drawn in each
robot's colour (sensing footprint, MPC plan, target ring, assignment line), each with a small
drawing of its shape.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass

from sar_viz.app.scene import colors

LAYER_UNITS = {"std": "m", "slope": "m/m", "belief": "-", "scores": "-"}
"""Units of each coloured layer, as its colour bar shows them."""


@dataclass(frozen=True)
class ColourBar:
    layer: str
    """Machine name (`terrain_std`, `terrain_slope`, `belief`, `candidate_scores`)."""
    title: str
    units: str
    """Shown in brackets after the title, e.g. `m`; `-` for a dimensionless quantity."""
    table: tuple[colors.RGB, ...]
    lo: float
    """Value at the left end of the bar (the colour map's `lo`)."""
    hi: float
    data_lo: float = math.nan
    """Smallest value shown now (NaN: unknown)."""
    data_hi: float = math.nan
    note: str = ""
    """One line under the bar (what the layer is, where it is drawn)."""


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return "-"
    a = abs(v)
    if a != 0.0 and (a < 0.01 or a >= 1000.0):
        return f"{v:.2g}"
    return f"{v:.2f}".rstrip("0").rstrip(".") if a < 10.0 else f"{v:.1f}"


def colour_bar_html(bar: ColourBar) -> str:
    span = bar.hi - bar.lo if bar.hi - bar.lo > 1e-12 else 1.0
    now = ""
    bracket = ""
    if math.isfinite(bar.data_lo) and math.isfinite(bar.data_hi):
        a = min(max((bar.data_lo - bar.lo) / span, 0.0), 1.0)
        b = min(max((bar.data_hi - bar.lo) / span, 0.0), 1.0)
        bracket = (f'<div class="now" style="position:absolute;left:{100 * a:.1f}%;'
                   f"width:{max(100 * (b - a), 0.8):.1f}%;top:-4px;height:4px;"
                   'border:1.5px solid #212529;border-bottom:none;box-sizing:border-box"></div>')
        units = "" if bar.units == "-" else f" {html.escape(bar.units)}"
        now = f"now {_fmt(bar.data_lo)} – {_fmt(bar.data_hi)}{units}"
    note = (f'<div style="color:#868e96;font-size:10.5px">{html.escape(bar.note)}</div>'
            if bar.note else "")
    return (
        f'<div class="colour-bar" data-layer="{html.escape(bar.layer, True)}" '
        f'data-lo="{bar.lo:.6g}" data-hi="{bar.hi:.6g}" style="margin:4px 0 9px 0">'
        f'<div class="title" style="font-weight:600">{html.escape(bar.title)} '
        f'<span class="units">[{html.escape(bar.units)}]</span></div>'
        f'<div style="position:relative;margin-top:6px">{bracket}'
        f'<div class="gradient" style="height:11px;border-radius:2px;'
        f'background:{colors.css_gradient(bar.table)}"></div></div>'
        f'<div style="display:flex;justify-content:space-between;font-size:10.5px">'
        f'<span class="lo">{_fmt(bar.lo)}</span><span class="now-text">{now}</span>'
        f'<span class="hi">{_fmt(bar.hi)}</span></div>{note}</div>'
    )


def swatches_html(title: str, items: Sequence[tuple[str, colors.RGB]], shape: str = "50%") -> str:
    """A row of coloured dots with names (subject status, robots)."""
    cells = "".join(
        f'<span style="white-space:nowrap;margin-right:8px"><span style="display:inline-block;'
        f"width:9px;height:9px;border-radius:{shape};background:{colors.css_rgb(rgb)};"
        f'margin-right:3px;vertical-align:middle"></span>{html.escape(name)}</span> '
        for name, rgb in items)
    return (f'<div class="swatches" style="margin:3px 0 6px 0"><span style="font-weight:600">'
            f"{html.escape(title)}:</span> {cells}</div>")


MARK_GLYPHS = {
    # thin ring: the sensing footprint on the ground
    "footprint": '<circle cx="11" cy="7" r="5.5" fill="none" stroke-width="1"/>',
    # a line of dots ahead of the robot: the MPC's planned positions
    "plan": '<polyline points="2,11 8,8 14,5 20,3" fill="none" stroke-width="2.2"/>',
    # thick ring: the current target
    "target": '<circle cx="11" cy="7" r="4.5" fill="none" stroke-width="2.6"/>',
    # hairline: robot -> target
    "assignment": '<line x1="2" y1="11" x2="20" y2="3" stroke-width="0.8"/>',
}
"""Small drawings (22 x 14 px SVG bodies) of the marks drawn in a robot's colour."""
MARK_RGB = (73, 80, 87)
"""The marks' drawings are grey: each robot draws them in its own colour (swatches above)."""


def marks_html(title: str, marks: Sequence[tuple[str, str]]) -> str:
    """(mark, what it shows) rows, each with a drawing of the mark (`MARK_GLYPHS`)."""
    stroke = colors.css_rgb(MARK_RGB)
    rows = "".join(
        f'<div class="mark" data-mark="{html.escape(mark, True)}" style="display:flex;'
        f'align-items:center;gap:5px;margin:1px 0">'
        f'<svg width="22" height="14" viewBox="0 0 22 14" stroke="{stroke}" '
        f'style="flex:none">{MARK_GLYPHS.get(mark, "")}</svg>'
        f"<span>{html.escape(text)}</span></div>" for mark, text in marks)
    return (f'<div class="marks" style="margin:3px 0 6px 0"><span style="font-weight:600">'
            f"{html.escape(title)}:</span>{rows}</div>")


def legend_html(bars: Sequence[ColourBar],
                keys: Sequence[tuple[str, Sequence[tuple[str, colors.RGB]]]] = (),
                marks: Sequence[tuple[str, str]] = ()) -> str:
    body = "".join(colour_bar_html(b) for b in bars) + "".join(
        swatches_html(title, items) for title, items in keys)
    if marks:
        body += marks_html("In each robot's colour", marks)
    return (f'<div class="scene-legend" style="font-size:12px;line-height:1.3;padding:0 10px">'
            f"{body}</div>")
