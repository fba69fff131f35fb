"""The scene nodes of one layer, and the few ways the layers touch a node.

Each layer adds its nodes through its own `NodeGroup` (viser's typed handle comes back from
`add`) and removes them together; the mission's scene lists all of them by name.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np
import viser

Handle = TypeVar("Handle", bound=viser.SceneNodeHandle)


class NodeGroup:
    """The scene nodes one layer created, in creation order."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.api = server.scene
        """viser's scene API the layer adds its nodes with (`add_frame`, `add_glb`, ...)."""
        self.handles: list[viser.SceneNodeHandle] = []
        """Every node added through `add`, in order."""

    def add(self, handle: Handle) -> Handle:
        """Record a node this layer created; returns the same, typed handle."""
        self.handles.append(handle)
        return handle

    def remove(self) -> None:
        """Remove every node of the layer."""
        for handle in self.handles:
            # Children go with their parent; removing them again would only warn.
            if not handle._impl.removed:
                handle.remove()
        self.handles.clear()


def place(handle: viser.SceneNodeHandle, position: Sequence[float] | np.ndarray,
          wxyz: tuple[float, float, float, float] | None = None) -> None:
    """Set a node's pose only where it changed: viser's own check (np.allclose on every
    assignment) cost ~45 us a call, and most markers stand still from one step to the next."""
    x, y, z = (float(v) for v in position)
    p = (x, y, z)
    if p != tuple(handle.position.tolist()):
        handle.position = p
    if wxyz is not None and wxyz != tuple(handle.wxyz.tolist()):
        handle.wxyz = wxyz


def marker_size_m(size_on_20_m_map: float, map_scale_m: float) -> float:
    """Symbols (subjects, R, the selection ring) grow with the map beyond 20 m so they stay
    visible from a camera that frames all of it; robots keep their true size."""
    return size_on_20_m_map * max(1.0, map_scale_m / 20.0)


def on_click_select(handle: viser.GlbHandle | viser.IcosphereHandle,
                    on_select: Callable[[str], None] | None, what: str) -> None:
    """Make a clicked node call `on_select(what)` (nothing when there is no `on_select`)."""
    if on_select is not None:
        handle.on_click(lambda _event: on_select(what))
