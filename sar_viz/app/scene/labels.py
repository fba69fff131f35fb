"""Labels that would overlap merge into one ("biped_0 · biped_1 · S2 carried").

Labels closer than `LABEL_CLUSTER_FRACTION` of the map (transitively) form one cluster; its
first label (the items' order is their priority: R, wind zones, robots, subjects) shows all
the cluster's texts and the others hide, so no label is drawn over another.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import viser

LABEL_CLUSTER_FRACTION = 0.07
"""Labels closer than this fraction of the map's larger side merge into one."""


def cluster_labels(xy: np.ndarray, radius_m: float) -> list[int]:
    """Labels that would overlap, grouped: items closer than `radius_m` (xy distance) are in
    one cluster, and so, transitively, are their neighbours' neighbours (single linkage: no
    two visible labels end up within `radius_m` of each other). Returns each item's leader,
    the earliest item of its cluster (the order of the items is their priority)."""
    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    parent = list(range(len(pts)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    close = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1)) <= radius_m
    for i, j in zip(*np.nonzero(np.triu(close, 1)), strict=True):
        a, b = root(int(i)), root(int(j))
        if a != b:
            parent[max(a, b)] = min(a, b)
    return [root(i) for i in range(len(pts))]


class LabelItem(NamedTuple):
    """One label a layer shows this tick."""

    handle: viser.LabelHandle
    xy: tuple[float, float]
    """Where the labelled object stands [m]."""
    text: str
    """The label's own text (a cluster's leader shows its members' texts joined)."""


class LabelLayout:
    """Merges the layers' labels each tick; sends a label only when its text or visibility
    changed.

    Args:
        map_scale_m: The map's larger side [m].
    """

    def __init__(self, map_scale_m: float) -> None:
        self.radius_m = LABEL_CLUSTER_FRACTION * map_scale_m
        """Labels closer than this merge."""
        self.shown: dict[str, tuple[str, bool]] = {}
        """(text, visible) of each label, by node name, as last sent."""

    def update(self, items: list[LabelItem]) -> None:
        """Merge labels that would overlap into their first member's label."""
        leaders = cluster_labels(np.array([item.xy for item in items], dtype=np.float64),
                                 self.radius_m)
        for i, item in enumerate(items):
            handle = item.handle
            if leaders[i] == i:
                text = " · ".join(items[j].text for j in range(len(items)) if leaders[j] == i)
                state = (text, True)
            else:
                state = (self.shown.get(handle.name, ("", True))[0], False)
            if self.shown.get(handle.name) != state:
                if state[1]:
                    handle.text = state[0]
                handle.visible = state[1]
                self.shown[handle.name] = state
