"""The planned items in the scene, under `/edit/` (the state is `editing.EditState`'s).

- `/edit/items/<key>`: a frame on the terrain estimate at each item, with its symbol: subjects
  as violet spheres where they hide, belief points as orange circles of their confidence radius,
  wind zones as blue discs, robots as their meshes at their start poses, R as a ring and pole,
  each labelled "<label> (edit)" just below it by `/edit/labels/<key>` (the mission's own
  labels sit above their objects, so an item and its edit twin at one place keep both labels
  readable), labels that would overlap merged into one as the scene merges its own
  ("S3 · R (safe) (edit)");
- `/edit/keepout/`: where the loader refuses things by distance (`keepout`): the union of the
  `belief.min_start_distance_m` discs around every robot start shaded red (`fill`), each disc's
  circle (`subjects_<i>`, robot i), and a white ring of `mpc.d_lower_m - mpc.eps_m` around every
  biped start (`bipeds_<i>`); re-sent only when a start or a radius changed;
- `/edit/selected`: a yellow ring around the selected item;
- `/edit/gizmo`: the transform controls that drag the selected item (their callback only sends
  a `commands.MoveItem`);
- `/edit/live/wind_<k>`: the wind zones dropped into the running mission.

Discs and circles are draped over the terrain estimate, so a hill does not cut them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf

from sar_viz.app.commands import MoveItem
from sar_viz.app.edit.editing import EditState, ItemView
from sar_viz.app.edit.keepout import (
    KeepOut,
    hatch_segments,
    keep_out_discs,
    union_edge,
    union_fill,
)
from sar_viz.app.scene.meshes import mesh_for
from sar_viz.app.scene.scene import circle_segments
from sar_viz.config import WindZoneConfig
from sar_viz.kinds import profile

LABEL_CLUSTER_FRACTION = 0.07
"""Edit labels closer than this fraction of the map's larger side merge into one (they are
drawn once per edit, not re-laid out with the camera as the mission's are)."""

SUBJECT_RGB = (190, 75, 230)
DRAWN_SUBJECT_RGB = (215, 160, 240)
BELIEF_RGB = (255, 150, 40)
WIND_RGB = (90, 170, 255)
LIVE_WIND_RGB = (40, 110, 230)
ROBOT_RGB = (230, 230, 235)
RESCUE_RGB = (120, 230, 150)
SELECTED_RGB = (255, 212, 59)
KEEP_OUT_RGB = (235, 64, 52)
KEEP_OUT_FILL_RGB = (235, 235, 235)
KEEP_OUT_OPACITY = 0.35
"""The keep-out union is veiled in light grey (the belief colours are reds and purples: a red
veil would hide in them) and hatched and outlined in red."""
BIPED_SPACING_RGB = (250, 250, 250)
KEEP_OUT_SEGMENTS = 96
"""Segments of a keep-out circle (an 8 m circle stays round at full-screen size)."""


def disc_mesh(radius_m: float, n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """A flat disc as a triangle fan: vertices (n + 1, 3), faces (n, 3)."""
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ring = np.stack([radius_m * np.cos(a), radius_m * np.sin(a), np.zeros(n)], 1)
    verts = np.vstack([[0.0, 0.0, 0.0], ring]).astype(np.float32)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)], dtype=np.uint32)
    return verts, faces


def marker_m(size_on_20_m_map: float, map_scale_m: float) -> float:
    """A symbol's size on a map of `map_scale_m`: as on a 20 m map, growing with larger ones
    (like the scene's symbols)."""
    return size_on_20_m_map * max(1.0, map_scale_m / 20.0)


def node_name(key: str) -> str:
    """An item's key as a scene-node name part (`robot:3` -> `robot_3`)."""
    return key.replace(":", "_")


class EditDrawing:
    """The `/edit/` scene nodes, redrawn from the edit state on the tick thread.

    Args:
        server: The viser server.
        height_at: Terrain estimate at points (M, 2): where the items stand.
        send: Sends the gizmo's `MoveItem`s (on viser's loop, only that).
    """

    def __init__(self, server: viser.ViserServer, height_at: Callable[[np.ndarray], np.ndarray],
                 send: Callable[[MoveItem], None]) -> None:
        self.server = server
        self.height_at = height_at
        self._send = send
        self._item_nodes: dict[str, list[Any]] = {}
        self._item_frames: dict[str, Any] = {}
        self._labels: dict[str, Any] = {}
        """Each cluster leader's label, by its item's key."""
        self._live_nodes: list[Any] = []
        self._selected_ring: Any = None
        self.gizmo: Any = None
        """The transform controls of the selected item (None: nothing selected)."""
        self._gizmo_key: str | None = None
        self._keep_out_nodes: list[Any] = []
        self._keep_out_shown: tuple[tuple[KeepOut, ...], tuple[float, ...]] | None = None
        """The discs and map size now drawn (None: none drawn)."""
        self._keep_out_stale = False
        """The terrain estimate they are laid on changed (another mission): re-send them."""

    def redraw(self, state: EditState, selected: str | None, active: bool,
               live_zones: Sequence[WindZoneConfig]) -> None:
        """Every node again: the items (only while editing), the gizmo, the live zones."""
        with self.server.atomic():
            self._clear_items()
            if active:
                items = state.items()
                if items:
                    heights = self.height_at(np.array([i.xy for i in items]))
                    for item, h in zip(items, heights, strict=True):
                        self._draw_item(state, item, float(h), selected)
                    self._draw_labels(state, items)
            self._draw_keep_out(state if active else None)
            self._draw_gizmo(state, selected if active else None)
            self.draw_live(live_zones)

    def move_frame(self, key: str, xy: tuple[float, float]) -> None:
        """Move the item `key` (and the selection ring) to `xy` while it is dragged."""
        frame = self._item_frames.get(key)
        z = float(self.height_at(np.array([xy]))[0])
        if frame is not None:
            frame.position = (xy[0], xy[1], z)
        if key in self._labels:
            self._labels[key].position = (xy[0], xy[1], z - 0.05)
        if self._selected_ring is not None:
            self._selected_ring.position = (xy[0], xy[1], z + 0.1)

    def rekey(self, old: str, new: str) -> None:
        """The item `old` is now `new` (in the middle of a drag): its frame and the gizmo
        follow it."""
        self._gizmo_key = new
        if old in self._item_frames:
            self._item_frames[new] = self._item_frames.pop(old)
        if old in self._labels:
            self._labels[new] = self._labels.pop(old)

    def terrain_changed(self) -> None:
        """Another mission (a Reset, another scenario): the keep-out discs are laid anew on
        its terrain estimate at the next redraw."""
        self._keep_out_stale = True

    def node_names(self) -> list[str]:
        return [n for n in self.server.scene._handle_from_node_name if n.startswith("/edit/")]

    # -- the nodes ------------------------------------------------------------------------------

    def _clear_items(self) -> None:
        for nodes in self._item_nodes.values():
            for node in reversed(nodes):  # children first
                node.remove()
        self._item_nodes.clear()
        self._item_frames.clear()
        self._labels.clear()
        if self._selected_ring is not None:
            self._selected_ring.remove()
            self._selected_ring = None

    def _draw_item(self, state: EditState, item: ItemView, ground_m: float,
                   selected: str | None) -> None:
        sc = self.server.scene
        base = f"/edit/items/{node_name(item.key)}"
        frame = sc.add_frame(base, show_axes=False, position=(item.xy[0], item.xy[1], ground_m))
        nodes: list[Any] = [frame]

        def m(size_on_20_m_map: float) -> float:
            return marker_m(size_on_20_m_map, state.map_scale_m)

        if item.kind == "subject":
            rgb = DRAWN_SUBJECT_RGB if item.drawn else SUBJECT_RGB
            nodes.append(sc.add_icosphere(f"{base}/body", radius=m(0.3), color=rgb,
                                          position=(0.0, 0.0, m(0.3))))
        elif item.kind == "belief point":
            nodes.append(sc.add_line_segments(
                f"{base}/radius", self._draped(circle_segments(item.radius_m), item.xy,
                                               ground_m, 0.08), BELIEF_RGB, thickness=0.08))
            nodes.append(sc.add_icosphere(f"{base}/body", radius=m(0.12), color=BELIEF_RGB,
                                          position=(0.0, 0.0, 0.12)))
        elif item.kind == "wind zone":
            verts, faces = disc_mesh(item.radius_m)
            verts = self._draped(verts, item.xy, ground_m, 0.06).astype(np.float32)
            nodes.append(sc.add_mesh_simple(f"{base}/disc", verts, faces, color=WIND_RGB,
                                            opacity=0.35, cast_shadow=False,
                                            receive_shadow=False))
            nodes.append(sc.add_line_segments(
                f"{base}/edge", self._draped(circle_segments(item.radius_m), item.xy, ground_m,
                                             0.07), WIND_RGB, thickness=0.06))
        elif item.kind == "robot start":
            b = state.base
            kind = profile(item.robot_kind)
            lift = kind.body_height_m(b)
            pose = sc.add_frame(f"{base}/pose", show_axes=False, position=(0.0, 0.0, lift),
                                wxyz=vtf.SO3.from_z_radians(item.heading_rad).wxyz)
            mesh = mesh_for(kind.mesh, b)
            nodes += [pose, sc.add_mesh_trimesh(f"{base}/pose/body", mesh)]
            heading = np.array([[[0.0, 0.0, 0.05], [m(0.9), 0.0, 0.05]]])
            nodes.append(sc.add_line_segments(f"{base}/pose/heading", heading, ROBOT_RGB,
                                              thickness=0.08, position=(0.0, 0.0, -lift)))
        else:  # R
            nodes.append(sc.add_line_segments(f"{base}/ring", circle_segments(m(1.0)),
                                              RESCUE_RGB, thickness=0.1,
                                              position=(0.0, 0.0, 0.06)))
            nodes.append(sc.add_line_segments(f"{base}/pole",
                                              np.array([[[0, 0, 0], [0, 0, 2.4]]]),
                                              RESCUE_RGB, thickness=0.08))
        self._item_nodes[item.key] = nodes
        self._item_frames[item.key] = frame
        if item.key == selected:
            self._selected_ring = sc.add_line_segments(
                "/edit/selected", circle_segments(max(m(0.75), item.radius_m + 0.2)),
                SELECTED_RGB, thickness=0.12, position=(item.xy[0], item.xy[1], ground_m + 0.1))

    def _draw_labels(self, state: EditState, items: list[ItemView]) -> None:
        """One label per cluster of items that would overlap, just below the items: the
        mission's labels stand above its objects (bottom-anchored), these hang from the
        ground (top-anchored), so an unmoved item's two labels do not cover each other."""
        leaders = cluster_labels(np.array([i.xy for i in items], dtype=np.float64),
                                 LABEL_CLUSTER_FRACTION * state.map_scale_m)
        for k, item in enumerate(items):
            if leaders[k] != k:
                continue
            text = " · ".join(items[j].label for j in range(len(items)) if leaders[j] == k)
            # In world coordinates, not under the item's frame: a label created with its
            # parent in one update was at times drawn at the parent's origin by the browser.
            ground = self._item_frames[item.key].position[2]
            label = self.server.scene.add_label(
                f"/edit/labels/{node_name(item.key)}", f"{text} (edit)",
                position=(item.xy[0], item.xy[1], ground - 0.05), anchor="top-center",
                font_screen_scale=0.8)
            self._item_nodes[item.key].append(label)
            self._labels[item.key] = label

    def _draw_keep_out(self, state: EditState | None) -> None:
        """The keep-out discs of `state`'s starts (None: not editing, none)."""
        shown = None if state is None else (keep_out_discs(state.to_scenario()),
                                            tuple(state.base.map.size_m))
        if shown == self._keep_out_shown and not self._keep_out_stale:
            return  # nothing they depend on changed: not re-sent
        self._keep_out_stale = False
        for node in reversed(self._keep_out_nodes):
            node.remove()
        self._keep_out_nodes = []
        self._keep_out_shown = shown
        if shown is None:
            return
        discs, size = shown
        sc = self.server.scene
        subjects = [d for d in discs if d.rule == "subjects"]
        verts, faces = union_fill(subjects, size)
        if len(faces):
            heights = self.height_at(verts) + 0.03
            self._keep_out_nodes.append(sc.add_mesh_simple(
                "/edit/keepout/fill", np.column_stack([verts, heights]).astype(np.float32),
                faces, color=KEEP_OUT_FILL_RGB, opacity=KEEP_OUT_OPACITY, cast_shadow=False,
                receive_shadow=False))
        scale = float(max(size))
        wide = max(1.0, scale / 10.0)  # lines as wide on screen as on a 10 m map
        hatch = hatch_segments(subjects, size, scale / 32.0, scale / 128.0)
        for name, flat, thickness in (
                ("hatch", hatch, 0.02 * wide),
                ("edge", union_edge(subjects, size, KEEP_OUT_SEGMENTS), 0.09 * wide)):
            if len(flat):
                self._keep_out_nodes.append(sc.add_line_segments(
                    f"/edit/keepout/{name}", self._laid(flat, 0.05), KEEP_OUT_RGB,
                    thickness=thickness))
        for disc in discs:
            segments = circle_segments(disc.radius_m, KEEP_OUT_SEGMENTS)
            middle = segments.mean(axis=1)[:, :2] + np.asarray(disc.center_m)
            on_map = np.all((middle >= 0.0) & (middle <= np.asarray(size)), axis=1)
            if not on_map.any():
                continue
            ground = float(self.height_at(np.array([disc.center_m]))[0])
            is_subjects = disc.rule == "subjects"
            self._keep_out_nodes.append(sc.add_line_segments(
                f"/edit/keepout/{disc.rule}_{disc.robot_index}",
                self._draped(segments[on_map], disc.center_m, ground, 0.06),
                KEEP_OUT_RGB if is_subjects else BIPED_SPACING_RGB,
                thickness=(0.03 if is_subjects else 0.05) * wide,
                position=(disc.center_m[0], disc.center_m[1], ground)))

    def _laid(self, segments_xy: np.ndarray, lift_m: float) -> np.ndarray:
        """Segments (K, 2, 2) in map coordinates as (K, 2, 3) on the terrain estimate."""
        flat = segments_xy.reshape(-1, 2)
        z = self.height_at(flat) + lift_m
        return np.column_stack([flat, z]).reshape(-1, 2, 3).astype(np.float32)

    def _draped(self, local: np.ndarray, xy: tuple[float, float], ground_m: float,
                lift_m: float) -> np.ndarray:
        """Points (..., 3) around an item at `xy` (whose frame stands at `ground_m`) laid on
        the terrain estimate `lift_m` above it: a disc or circle is not cut by a hill."""
        pts = np.array(local, dtype=np.float64)
        flat = pts.reshape(-1, 3)
        flat[:, 2] = self.height_at(flat[:, :2] + np.asarray(xy)) - ground_m + lift_m
        return flat.reshape(pts.shape)

    def _draw_gizmo(self, state: EditState, key: str | None) -> None:
        """The selected item's transform controls (`key`: None while not editing)."""
        item = state.item(key) if key is not None else None
        if item is None:
            if self.gizmo is not None:
                self.gizmo.remove()
                self.gizmo, self._gizmo_key = None, None
            return
        z = float(self.height_at(np.array([item.xy]))[0]) + 0.3
        if self.gizmo is not None and self._gizmo_key == key:
            return  # the one being dragged: leave it where the browser holds it
        if self.gizmo is not None:
            self.gizmo.remove()
        gizmo = self.server.scene.add_transform_controls(
            "/edit/gizmo", scale=marker_m(1.5, state.map_scale_m), active_axes=(True, True, False),
            disable_rotations=True, depth_test=False, position=(item.xy[0], item.xy[1], z))
        moved_key: str = item.key

        async def moved(event: Any) -> None:  # on viser's loop, in phase order: only enqueue
            p = event.target.position
            cid = int(event.client_id) if event.client_id is not None else -1
            self._send(MoveItem(cid, moved_key, (float(p[0]), float(p[1])),
                                event.phase == "end"))

        gizmo.on_update(moved)
        self.gizmo, self._gizmo_key = gizmo, key

    def draw_live(self, zones: Sequence[WindZoneConfig]) -> None:
        """The wind zones dropped into the running mission."""
        for node in reversed(self._live_nodes):  # children first
            node.remove()
        self._live_nodes = []
        sc = self.server.scene
        for k, zone in enumerate(zones):
            z = float(self.height_at(np.array([zone.center_m]))[0])
            verts, faces = disc_mesh(zone.radius_m)
            verts = self._draped(verts, zone.center_m, z, 0.08).astype(np.float32)
            pos = (zone.center_m[0], zone.center_m[1], z)
            self._live_nodes.append(sc.add_mesh_simple(
                f"/edit/live/wind_{k}", verts, faces, color=LIVE_WIND_RGB, opacity=0.3,
                position=pos, cast_shadow=False, receive_shadow=False))
            self._live_nodes.append(sc.add_label(
                f"/edit/live/wind_{k}/label", "wind (dropped live)", position=(0.0, 0.0, 0.5),
                anchor="bottom-center", font_screen_scale=0.8))


def cluster_labels(xy: np.ndarray, radius_m: float) -> list[int]:
    """Items closer than `radius_m` (transitively: single linkage) share one label; returns each
    item's leader, the earliest item of its cluster (the items' order is their priority)."""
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
