"""Labels that would overlap on screen merge into one ("biped_0 · biped_1 · S2 carried").

Whether two labels overlap depends on the camera: a team that stands in one spot of a 100 m
map is one blob from the opening view and a dozen separate robots once zoomed in. So the labels
are laid out for a view (`LabelView`: a browser's camera and canvas size): each label's box
(viser draws screen-space labels at a fixed pixel size, `LABEL_EM_PX`) is projected onto that
canvas, boxes that overlap join one cluster (transitively), and a cluster's first label (the
items' order is their priority: R, wind zones, robots, subjects) shows all its texts while the
others hide. A merged label is wider than its members, so the clustering repeats with the
merged boxes until no two shown labels overlap. Long merged texts are shortened
(`merged_text`: "biped_0–5 · quad_0–5"), so a team's label stays on screen.

The app lays the labels out again whenever a browser's camera moves (`MissionScene.relabel`).
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import viser

LABEL_FONT_SCALE = 0.85
"""`font_screen_scale` of the scene's labels."""
LABEL_EM_PX = 12.0 * LABEL_FONT_SCALE
"""A label's font size on screen [CSS px]: viser draws a screen-space label's em at 12 px
times its font_screen_scale, whatever the canvas size (viser client, label/LabelRenderer)."""
CHAR_WIDTH_EM = 0.6
"""Average width of a character of the labels' sans-serif font, in ems (a little wide: two
labels that nearly touch count as overlapping)."""
LINE_HEIGHT_EM = 1.5
"""Height of a label's box (text line plus its background padding), in ems."""
LABEL_GAP_PX = 4.0
"""Labels closer than this on screen count as overlapping."""
MAX_LABEL_CHARS = 40
"""A merged label longer than this is shortened (`merged_text`)."""
MAX_MERGE_PASSES = 8
"""Re-clustering passes with the merged boxes (each pass only merges; a few suffice)."""


def xyz_of(v: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """Three floats (a camera's position or look-at point)."""
    x, y, z = (float(c) for c in v)
    return (x, y, z)


@dataclass(frozen=True)
class LabelView:
    """A camera the labels are laid out for: a browser's, or the opening view."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    fov_rad: float
    """Vertical field of view."""
    width_px: float
    height_px: float


@functools.lru_cache(maxsize=8)
def _camera_basis(view: LabelView) -> tuple[np.ndarray, np.ndarray]:
    """(3 x 3 rows right, up, forward; the camera's position) of a view (a few views are
    in use at a time, each laid out for many ticks)."""
    px, py, pz = view.position
    fx, fy, fz = (view.look_at[0] - px, view.look_at[1] - py, view.look_at[2] - pz)
    n = math.sqrt(fx * fx + fy * fy + fz * fz) or 1.0
    fx, fy, fz = fx / n, fy / n, fz / n
    rx, ry = fy, -fx  # forward x +z
    n = math.hypot(rx, ry)
    rx, ry = (rx / n, ry / n) if n > 1e-9 else (1.0, 0.0)  # straight down: any right will do
    ux, uy, uz = ry * fz, -rx * fz, rx * fy - ry * fx  # right x forward
    basis = np.array([[rx, ry, 0.0], [ux, uy, uz], [fx, fy, fz]])
    return basis, np.array([px, py, pz])


def project_to_pixels(points: np.ndarray, view: LabelView) -> tuple[np.ndarray, np.ndarray]:
    """Canvas pixels (x right, y up from the canvas's centre) of world points (M, 3) seen by
    `view`, and whether each is in front of the camera."""
    basis, position = _camera_basis(view)
    cam = (np.asarray(points, dtype=np.float64).reshape(-1, 3) - position) @ basis.T
    depth = cam[:, 2]
    in_front = depth > 1e-6
    px_per_unit = 0.5 * view.height_px / math.tan(0.5 * view.fov_rad)  # at depth 1
    xy = cam[:, :2] * (px_per_unit / np.where(in_front, depth, 1.0))[:, None]
    return xy, in_front


def label_half_width_px(text: str) -> float:
    """Half the width of a label showing `text` on screen [px] (an estimate, see
    `CHAR_WIDTH_EM`)."""
    return 0.5 * (len(text) * CHAR_WIDTH_EM + LINE_HEIGHT_EM - 1.0) * LABEL_EM_PX


LABEL_HEIGHT_PX = LINE_HEIGHT_EM * LABEL_EM_PX
"""Height of a label's box on screen [px]."""


def cluster_on_screen(centres_px: np.ndarray | Sequence[Sequence[float]], texts: Sequence[str],
                      in_view: np.ndarray | Sequence[bool] | None = None) -> list[int]:
    """Labels that would overlap on screen, grouped: returns each label's leader, the earliest
    label of its cluster (the order is the labels' priority). `centres_px` (M, 2): each
    label's anchor on the canvas [px] (all labels are anchored bottom-centre, one line high);
    `in_view`: labels that are drawn at all (one behind the camera is its own cluster). Boxes
    that overlap join (single linkage); then the clusters' merged labels (`merged_text`, at
    the leader's anchor) are checked again, until no two shown labels overlap.

    Plain Python: a scene has tens of labels, where numpy's per-call cost dominates."""
    pts = [(float(x), float(y)) for x, y in np.asarray(centres_px, dtype=np.float64)
           .reshape(-1, 2)]
    n = len(pts)
    shown = [True] * n if in_view is None else [bool(v) for v in in_view]
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    half = [label_half_width_px(t) for t in texts]
    tall = LABEL_HEIGHT_PX + LABEL_GAP_PX
    active = [i for i in range(n) if shown[i]]
    for _ in range(MAX_MERGE_PASSES):
        merged = False
        for a_pos, i in enumerate(active):
            xi, yi = pts[i]
            for j in active[a_pos + 1:]:
                xj, yj = pts[j]
                if abs(xi - xj) < half[i] + half[j] + LABEL_GAP_PX and abs(yi - yj) < tall:
                    a, b = root(i), root(j)
                    if a != b:
                        parent[max(a, b)] = min(a, b)
                        merged = True
        if not merged:
            break
        # the leaders, each as wide as its cluster's merged label
        members: dict[int, list[str]] = {}
        for k in range(n):
            if shown[k]:
                members.setdefault(root(k), []).append(texts[k])
        active = sorted(members)
        for lead, group in members.items():
            half[lead] = label_half_width_px(merged_text(group))
    return [root(i) for i in range(n)]


_NUMBERED = re.compile(r"^(?P<stem>.*?)(?P<n>\d+)$")


def _ranges(numbers: Sequence[int]) -> str:
    """1, 2, 3, 5 -> "1–3,5"."""
    out: list[str] = []
    run: list[int] = []
    for v in sorted(set(numbers)):
        if run and v == run[-1] + 1:
            run.append(v)
            continue
        if run:
            out.append(f"{run[0]}–{run[-1]}" if len(run) > 2 else ",".join(map(str, run)))
        run = [v]
    if run:
        out.append(f"{run[0]}–{run[-1]}" if len(run) > 2 else ",".join(map(str, run)))
    return ",".join(out)


def merged_text(texts: Sequence[str]) -> str:
    """What a cluster's label shows: its members' texts joined ("biped_0 · S2 carried"); when
    that is longer than `MAX_LABEL_CHARS`, numbered names with a common stem are folded into
    ranges ("biped_0–5 · quad_0–5"), and if that is still too long the first ones are shown
    with a count of the rest ("… +3 more")."""
    joined = " · ".join(texts)
    if len(joined) <= MAX_LABEL_CHARS:
        return joined
    groups: dict[str, list[int]] = {}
    parts: list[str] = []
    for text in texts:
        m = _NUMBERED.match(text)
        if m and " " not in text:
            stem = m["stem"]
            if stem not in groups:
                groups[stem] = []
                parts.append("\0" + stem)  # where the group goes, in first-seen order
            groups[stem].append(int(m["n"]))
        else:
            parts.append(text)
    folded = [f"{p[1:]}{_ranges(groups[p[1:]])}" if p.startswith("\0") else p for p in parts]
    joined = " · ".join(folded)
    if len(joined) <= MAX_LABEL_CHARS:
        return joined
    shown: list[str] = []
    for k, part in enumerate(folded):
        rest = len(folded) - k - 1
        candidate = " · ".join([*shown, part]) + (f" · +{rest} more" if rest else "")
        if shown and len(candidate) > MAX_LABEL_CHARS:
            break
        shown.append(part)
    rest = len(folded) - len(shown)
    return " · ".join(shown) + (f" · +{rest} more" if rest else "")


class LabelItem(NamedTuple):
    """One label a layer shows this tick."""

    handle: viser.LabelHandle
    xyz: tuple[float, float, float]
    """Where the label is anchored in the world [m] (its bottom centre)."""
    text: str
    """The label's own text (a cluster's leader shows its members' texts merged)."""


class LabelLayout:
    """Merges the layers' labels for a view; sends a label only when its text or visibility
    changed."""

    def __init__(self) -> None:
        self.shown: dict[str, tuple[str, bool]] = {}
        """(text, visible) of each label, by node name, as last sent."""
        self.items: list[LabelItem] = []
        """The labels laid out last (`relayout` lays them out again for another view)."""

    def update(self, items: list[LabelItem], view: LabelView) -> None:
        """Merge the labels that would overlap in `view` into their first member's label."""
        self.items = items
        xyz = np.array([item.xyz for item in items], dtype=np.float64).reshape(-1, 3)
        centres, in_front = project_to_pixels(xyz, view)
        texts = [item.text for item in items]
        leaders = cluster_on_screen(centres, texts, in_front)
        for i, item in enumerate(items):
            handle = item.handle
            if leaders[i] == i:
                text = merged_text([texts[j] for j in range(len(items)) if leaders[j] == i])
                state = (text, True)
            else:
                state = (self.shown.get(handle.name, ("", True))[0], False)
            if self.shown.get(handle.name) != state:
                if state[1]:
                    handle.text = state[0]
                handle.visible = state[1]
                self.shown[handle.name] = state

    def relayout(self, view: LabelView) -> None:
        """The last labels, laid out again for `view` (the camera moved)."""
        self.update(self.items, view)
