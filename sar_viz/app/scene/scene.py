"""Mission state -> viser scene nodes.

Every node is created once in `MissionScene.__init__` under a fixed name (`/robots/<id>`,
`/plans/<id>`, `/terrain/estimate`, ...); a tick only assigns properties of the existing handles
(`.position`, `.wxyz`, `.points`, `.glb_data`, `.batched_scales`, ...). The caller wraps `update`
in `server.atomic()` so one tick's changes reach each browser together.

The scene draws only from the `StepRecord` and the `MissionView` protocol (grids, candidates,
scores), so a replayed log implementing `MissionView` drives the very same code.

What it shows, and why so:
- The terrain estimate (GP mean) is one vertex-coloured mesh, coloured by the belief (the draped
  belief map) or by the terrain GP's std or slope: one layer over the terrain instead of a grid
  of dots, so both the terrain's shape and the colour stay readable.
- Candidate targets are small pucks whose radius and colour grow with the selected robot's score;
  each robot's current target gets a ring in the robot's colour and a line from the robot.
- Labels that would overlap (closer than `LABEL_CLUSTER_FRACTION` of the map, transitively)
  merge into one ("biped_0 · biped_1 · S2 carried"), so no label is drawn over another.
- Clicking a robot or a subject calls `on_select("robot:<id>" | "subject:<id>")` (the app only
  enqueues it); the selected object gets a ring.
- The camera opens framing the whole map (`framing_camera`) and may follow a robot.

The terrain mesh is the expensive part (a GLB): it is re-sent only when what colours it changed
(the terrain grid's or, in belief colour, the belief grid's `version`), and at most
`grid_refresh_hz` times a second, so a fast-running mission never floods the websocket.
"""

from __future__ import annotations

import io
import json
import math
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import trimesh
import viser
import viser.transforms as vtf

from sar_viz.app.scene import colors
from sar_viz.app.scene.legend import ColourBar
from sar_viz.app.scene.meshes import mesh_for
from sar_viz.config import Scenario
from sar_viz.kinds import profile
from sar_viz.record import GridView, StepRecord

MESH_SPACING_M = 0.4
"""The terrain mesh's vertices are at least this far apart (the display grid is subsampled):
the 20 m map's 100-point grid becomes a 50 x 50 mesh."""
MAX_MESH_CELLS = 160
"""...and at most this many per axis over the whole map (bounds what a browser draws)."""
TILE_SIDE_M = 20.0
"""The terrain mesh is cut into square tiles of about this side, one scene node each; a grid
refresh re-sends only the tiles whose heights or colours changed (a 100 x 100 m map
re-sends the few tiles the robots sensed, not the whole map). A 20 m map is one tile."""
MAX_TRUTH_CELLS = 24
"""The true terrain's wireframe has at most this many vertices per axis: it only hints at the
truth under the estimate, and every line costs a software renderer fill time."""
HILLSHADE_LIGHT = (-0.5, 0.5, 0.7071)
"""Direction towards the light of the baked hillshade (from the north-west, 45 deg up, the
cartographic convention)."""
HILLSHADE_EXAGGERATION = 3.0
"""Vertical exaggeration of the normals the hillshade uses (gentle relief still shows)."""
CANDIDATE_LIFT_M = 0.05
"""Candidate pucks sit this far above the terrain estimate (no z-fighting with the mesh)."""
CIRCLE_SEGMENTS = 48
LABEL_CLUSTER_FRACTION = 0.07
"""Labels closer than this fraction of the map's larger side merge into one."""
CAMERA_ELEVATION_DEG = 52.0
"""Angle of the opening view above the horizon: the terrain's relief shows, labels do not pile."""
CAMERA_AZIMUTH_DEG = -18.0
"""Opening view from the south, turned slightly west (0: looking due north)."""
NOMINAL_VIEWPORT_PX = (1280.0, 800.0)
"""Browser viewport the opening view is fitted to."""
GUI_PANEL_PX = 340.0
"""Width of viser's control panel over the right of the canvas; the map is framed left of it."""
NARROW_VIEWPORT_PX = 768.0
"""Below this canvas width viser shows its panel as a bottom sheet: frame the whole canvas."""
OPENING_FOV_DEG = 50.0
"""Vertical field of view of the opening camera: less perspective than three.js's 75 deg, so
the map's near edge is not drawn much larger than its far edge."""

SCORE_LOW_PERCENTILE = 10.0
"""Candidate colours and sizes span this percentile of the scores to their maximum: a few
heavily penalised candidates (untraversable, far) would otherwise squash all others together."""

LAYER_UNITS = {"std": "m", "slope": "m/m", "belief": "-", "scores": "-"}


class SceneSource(Protocol):
    """The part of `record.MissionView` the scene reads (every MissionView is one; the scene
    benchmark's synthetic mission is one too)."""

    @property
    def scenario(self) -> Scenario: ...
    def terrain_grid(self) -> GridView: ...
    def belief_grid(self) -> GridView: ...
    def truth_grid(self) -> GridView: ...
    def candidates(self) -> np.ndarray: ...
    def candidate_scores(self) -> dict[str, np.ndarray]: ...


@dataclass
class SceneSettings:
    """Display choices set from the GUI (read by the tick thread only)."""

    terrain_colour: str = "std"
    """Terrain colour when not coloured by belief: the terrain GP's `std` or `slope`."""
    show_truth: bool = False
    """Show the true terrain as a faint wireframe (off: the costliest layer to draw in a
    software renderer, and not what the robots know)."""
    show_belief: bool = True
    """Colour the terrain estimate by the belief map (else by `terrain_colour`)."""
    score_robot: str | None = None
    """Whose candidate scores size and colour the candidates (None or unknown: the first robot
    that has scores)."""
    grid_refresh_hz: float = 2.0
    """Upper bound on terrain / belief refreshes per second."""
    follow: str | None = None
    """Robot id the cameras follow (None: free camera)."""
    selected: str | None = None
    """`robot:<id>` or `subject:<id>` clicked in the scene (None: nothing)."""

    @property
    def colour_mode(self) -> str:
        """What colours the terrain estimate: `belief`, `std` or `slope`."""
        if self.show_belief:
            return "belief"
        return self.terrain_colour if self.terrain_colour in ("std", "slope") else "std"


# ---------------------------------------------------------------------------------------------
# Small geometry helpers (pure numpy, unit-tested).


def circle_segments(radius_m: float, n: int = CIRCLE_SEGMENTS) -> np.ndarray:
    """A horizontal circle around the origin as line segments, shape (n, 2, 3)."""
    angles = np.linspace(0.0, 2.0 * np.pi, n + 1)
    ring = np.stack([radius_m * np.cos(angles), radius_m * np.sin(angles), np.zeros(n + 1)], 1)
    return np.stack([ring[:-1], ring[1:]], axis=1)


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(K, 3) polyline -> (K - 1, 2, 3) segments; a single point gives one zero-length segment."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 2:
        pts = np.repeat(pts[:1] if len(pts) else np.zeros((1, 3)), 2, axis=0)
    return np.stack([pts[:-1], pts[1:]], axis=1)


def _place(handle: Any, position: Sequence[float] | np.ndarray,
           wxyz: tuple[float, float, float, float] | None = None) -> None:
    """Set a node's pose only where it changed: viser's own check (np.allclose on every
    assignment) cost ~45 us a call, and most markers stand still from one step to the next."""
    p = tuple(float(v) for v in position)
    if p != tuple(handle.position.tolist()):
        handle.position = p
    if wxyz is not None and wxyz != tuple(handle.wxyz.tolist()):
        handle.wxyz = wxyz


def sample_grid(xs: np.ndarray, ys: np.ndarray, values: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of `values` (len(ys), len(xs)) at points `xy` (M, 2), clamped."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    fx = np.interp(xy[:, 0], xs, np.arange(len(xs), dtype=np.float64))
    fy = np.interp(xy[:, 1], ys, np.arange(len(ys), dtype=np.float64))
    x0 = np.clip(np.floor(fx).astype(np.int64), 0, max(len(xs) - 2, 0))
    y0 = np.clip(np.floor(fy).astype(np.int64), 0, max(len(ys) - 2, 0))
    x1 = np.minimum(x0 + 1, len(xs) - 1)
    y1 = np.minimum(y0 + 1, len(ys) - 1)
    tx = np.clip(fx - x0, 0.0, 1.0)
    ty = np.clip(fy - y0, 0.0, 1.0)
    v = np.asarray(values, dtype=np.float64)
    top = v[y0, x0] * (1 - tx) + v[y0, x1] * tx
    bottom = v[y1, x0] * (1 - tx) + v[y1, x1] * tx
    out: np.ndarray = top * (1 - ty) + bottom * ty
    return out


def _stride(n: int, cap: int) -> int:
    return max(1, int(np.ceil(n / cap)))


def grid_mesh(xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (ny * nx, 3) and triangle faces of a height field z (ny, nx)."""
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.stack([gx.ravel(), gy.ravel(), np.asarray(z, dtype=np.float64).ravel()], 1)
    idx = np.arange(len(ys) * len(xs)).reshape(len(ys), len(xs))
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return vertices, faces


def hillshade(xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Brightness factor per grid vertex (ny, nx): 1 on flat ground, brighter on slopes facing
    `HILLSHADE_LIGHT`, darker away from it (Lambert on exaggerated normals, clipped)."""
    z = np.asarray(z, dtype=np.float64) * HILLSHADE_EXAGGERATION
    if z.shape[0] < 2 or z.shape[1] < 2:
        return np.ones_like(z)
    dz_dy, dz_dx = np.gradient(z, ys, xs)
    normals = np.stack([-dz_dx, -dz_dy, np.ones_like(z)], -1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    light = np.asarray(HILLSHADE_LIGHT) / np.linalg.norm(HILLSHADE_LIGHT)
    lambert = normals @ light
    shade: np.ndarray = np.clip(1.0 + 0.8 * (lambert - light[2]), 0.55, 1.2)
    return shade


def unlit_glb(vertices: np.ndarray, faces: np.ndarray, rgb: np.ndarray) -> bytes:
    """A vertex-coloured triangle mesh as GLB bytes with an unlit material
    (KHR_materials_unlit: three.js draws it with MeshBasicMaterial, no per-pixel lighting).

    Unlit because the colours carry data: they stay exactly the legend's (shape comes from the
    baked `hillshade`), and a software renderer skips the lighting of every terrain pixel.
    """
    pos = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    col = np.ascontiguousarray(rgb, dtype=np.uint8).reshape(-1, 3)
    col = np.ascontiguousarray(np.concatenate([col, np.full((len(col), 1), 255, np.uint8)], 1))
    idx = np.ascontiguousarray(faces, dtype=np.uint32).reshape(-1)
    blobs = [pos.tobytes(), col.tobytes(), idx.tobytes()]
    offsets = np.cumsum([0] + [len(b) for b in blobs]).tolist()
    binary = b"".join(blobs)
    gltf = {
        "asset": {"version": "2.0", "generator": "sar_viz"},
        "extensionsUsed": ["KHR_materials_unlit"],
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "COLOR_0": 1},
                                    "indices": 2, "material": 0, "mode": 4}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1],
                                                "metallicFactor": 0.0, "roughnessFactor": 1.0},
                       "doubleSided": True, "extensions": {"KHR_materials_unlit": {}}}],
        "buffers": [{"byteLength": len(binary)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": offsets[0], "byteLength": len(blobs[0]),
             "target": 34962},
            {"buffer": 0, "byteOffset": offsets[1], "byteLength": len(blobs[1]),
             "target": 34962},
            {"buffer": 0, "byteOffset": offsets[2], "byteLength": len(blobs[2]),
             "target": 34963}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(pos), "type": "VEC3",
             "min": pos.min(0).tolist() if len(pos) else [0, 0, 0],
             "max": pos.max(0).tolist() if len(pos) else [0, 0, 0]},
            {"bufferView": 1, "componentType": 5121, "normalized": True, "count": len(col),
             "type": "VEC4"},
            {"bufferView": 2, "componentType": 5125, "count": len(idx), "type": "SCALAR"}],
    }
    text = json.dumps(gltf, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (struct.pack("<III", 0x46546C67, 2, total)
            + struct.pack("<II", len(text), 0x4E4F534A) + text
            + struct.pack("<II", len(binary), 0x004E4942) + binary)


def coloured_glb(vertices: np.ndarray, faces: np.ndarray, rgb: np.ndarray) -> bytes:
    """A vertex-coloured (lit) mesh as GLB bytes (viser's simple meshes have one colour only)."""
    rgba = np.concatenate([rgb.reshape(-1, 3), np.full((len(vertices), 1), 255, np.uint8)], 1)
    mesh = trimesh.Trimesh(vertices, faces, vertex_colors=rgba, process=False)
    return _glb(mesh)


def _glb(mesh: trimesh.Trimesh) -> bytes:
    with io.BytesIO() as buf:
        mesh.export(buf, file_type="glb")
        data: bytes = buf.getvalue()
        return data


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


def score_range(score: np.ndarray) -> tuple[float, float]:
    """(low, high) of the candidate colour / size scale: the `SCORE_LOW_PERCENTILE`-th
    percentile of the finite scores to their maximum ((0, 1) when there are none)."""
    finite = np.asarray(score, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    if not finite.size:
        return 0.0, 1.0
    return float(np.percentile(finite, SCORE_LOW_PERCENTILE)), float(finite.max())


def _look_at_frame(position: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, ...]:
    """(forward, right, up) unit vectors of a camera at `position` looking at `target`, +z up."""
    forward = target - position
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    right = right / np.linalg.norm(right)
    up = np.cross(right, forward)
    return forward, right, up


def framing_camera(size_m: tuple[float, float], *, fov_rad: float = math.radians(75.0),
                   z_range_m: tuple[float, float] = (0.0, 0.0),
                   viewport_px: tuple[float, float] = NOMINAL_VIEWPORT_PX,
                   panel_px: float = GUI_PANEL_PX,
                   elevation_deg: float = CAMERA_ELEVATION_DEG,
                   azimuth_deg: float = CAMERA_AZIMUTH_DEG,
                   fill: float = 0.9) -> tuple[np.ndarray, np.ndarray]:
    """Camera (position, look_at) that shows the whole map [0, sx] x [0, sy] (heights in
    `z_range_m`) in the part of a `viewport_px` canvas left of the GUI panel, seen from
    `elevation_deg` above the horizon, as large as fits, for any map size.

    With the viewing direction fixed, the camera is the map's centre C plus a * right + b * up
    minus D * forward. A corner r (relative to C) projects to x = (r.right - a) / (tan_x depth),
    y = (r.up - b) / (tan_y depth), depth = r.forward + D: keeping x in [x_min, x_max] is linear
    in (a, D), y in [y_min, y_max] linear in (b, D). The smallest D for which some a and some b
    exist is closed-form (pairs of corners); a and b are then the middles of their intervals.
    """
    sx, sy = float(size_m[0]), float(size_m[1])
    z_lo, z_hi = float(z_range_m[0]), float(z_range_m[1])
    width, height = viewport_px
    visible = max(width - panel_px, 0.25 * width)
    # The free region in normalised device coordinates: x in [-1, x_hi], y in [-1, 1].
    x_hi = 2.0 * visible / width - 1.0
    cx, half_w = 0.5 * (x_hi - 1.0), 0.5 * (x_hi + 1.0)
    x_bounds = (cx - fill * half_w, cx + fill * half_w)
    y_bounds = (-fill, fill)
    tan_y = math.tan(0.5 * fov_rad)
    tan_x = tan_y * width / height
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    look_dir = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el),
                         -math.sin(el)])
    centre = np.array([0.5 * sx, 0.5 * sy, 0.5 * (z_lo + z_hi)])
    corners = np.array([[x, y, z] for x in (0.0, sx) for y in (0.0, sy) for z in (z_lo, z_hi)])
    forward, right, up = _look_at_frame(centre - look_dir, centre)
    rel = corners - centre
    depth0 = rel @ forward

    def solve(side: np.ndarray, tan: float, lo: float, hi: float) -> tuple[float, Any]:
        # a >= side_k - hi tan (depth0_k + D) and a <= side_j - lo tan (depth0_j + D) for all
        # k, j: feasible iff D >= (side_k - side_j - tan (hi depth0_k - lo depth0_j)) /
        # (tan (hi - lo)).
        need = ((side[:, None] - side[None, :]
                 - tan * (hi * depth0[:, None] - lo * depth0[None, :])) / (tan * (hi - lo)))
        d_min = float(need.max())

        def middle(d: float) -> float:
            a_lo = float(np.max(side - hi * tan * (depth0 + d)))
            a_hi = float(np.min(side - lo * tan * (depth0 + d)))
            return 0.5 * (a_lo + a_hi)

        return d_min, middle

    d_x, a_of = solve(rel @ right, tan_x, *x_bounds)
    d_y, b_of = solve(rel @ up, tan_y, *y_bounds)
    # In front of the camera with room to spare, and never closer than 1 m.
    distance = max(d_x, d_y, float(-depth0.min()) + 0.5, 1.0)
    look_at = centre + a_of(distance) * right + b_of(distance) * up
    return look_at - distance * forward, look_at


def project_to_ndc(points: np.ndarray, position: np.ndarray, look_at: np.ndarray,
                   fov_rad: float, aspect: float) -> np.ndarray:
    """Normalised device coordinates (x, y in [-1, 1] when visible) and depth of points seen by
    a +z-up pinhole camera: (M, 3) -> (M, 3). The reference the camera tests check against."""
    forward, right, up = _look_at_frame(np.asarray(position, float), np.asarray(look_at, float))
    rel = np.asarray(points, dtype=np.float64).reshape(-1, 3) - position
    depth = rel @ forward
    tan_v = math.tan(0.5 * fov_rad)
    return np.stack([(rel @ right) / (depth * tan_v * aspect), (rel @ up) / (depth * tan_v),
                     depth], 1)


def _puck_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A unit-radius, unit-height cylinder standing on z = 0 (scaled per candidate)."""
    puck = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=8)
    puck.apply_translation((0.0, 0.0, 0.5))
    return np.asarray(puck.vertices), np.asarray(puck.faces)


# ---------------------------------------------------------------------------------------------


class MissionScene:
    """All scene nodes of one mission; `update(record)` moves them, never creates new ones.

    Args:
        server: The viser server.
        mission: What the scene reads besides the records (any `MissionView`).
        settings: Display choices (shared with the app, which changes them between ticks).
        on_select: Called (on viser's threads) with `robot:<id>` / `subject:<id>` when an
            object is clicked; it must only enqueue (the tick thread redraws).
    """

    def __init__(self, server: viser.ViserServer, mission: SceneSource,
                 settings: SceneSettings | None = None,
                 on_select: Callable[[str], None] | None = None) -> None:
        self.server = server
        self.settings = settings or SceneSettings()
        self.scenario: Scenario = mission.scenario
        self._on_select = on_select
        self._handles: list[Any] = []
        self._terrain_version = -1
        self._belief_version = -1
        self._mode_shown = ""
        self._last_grid_refresh_s = -np.inf
        self._terrain: GridView | None = None
        self._truth: GridView | None = None
        self._belief: GridView | None = None
        self._candidates = np.zeros((0, 2))
        self._scores_shown: tuple[str | None, np.ndarray | None] = (None, None)
        self._label_state: dict[str, tuple[str, bool]] = {}
        self._follow_last: np.ndarray | None = None
        self.record: StepRecord | None = None
        """The record drawn last."""
        self._build(mission)

    # -- construction ------------------------------------------------------------------------

    def _add(self, handle: Any) -> Any:
        self._handles.append(handle)
        return handle

    def _marker_m(self, size_on_20_m_map: float) -> float:
        """Symbols (subjects, R, the selection ring) grow with the map beyond 20 m so they stay
        visible from a camera that frames all of it; robots keep their true size."""
        return size_on_20_m_map * max(1.0, self._map_scale_m / 20.0)

    def _select(self, what: str) -> None:
        if self._on_select is not None:
            self._on_select(what)

    def _build(self, mission: SceneSource) -> None:
        sc = self.server.scene
        scenario = self.scenario
        size_x, size_y = scenario.map.size_m
        self._map_scale_m = max(size_x, size_y)

        self._truth = mission.truth_grid()
        self._terrain = mission.terrain_grid()
        self._belief = mission.belief_grid()
        tx, ty, tz = self._truth_subsampled()
        verts, faces = grid_mesh(tx, ty, tz)
        self.truth_mesh = self._add(sc.add_mesh_simple(
            "/terrain/truth", verts, faces, color=(200, 200, 210), wireframe=True,
            opacity=0.25, visible=self.settings.show_truth))
        self.terrain_tiles: dict[tuple[int, int], Any] = {}
        """Scene handle of each terrain tile, by (column, row) (`/terrain/estimate[/tile_c_r]`)."""
        self._tile_sent: dict[tuple[int, int], bytes] = {}
        """What each tile shows (heights and colours), as last sent."""
        self.tiles_sent = 0
        """Tiles (re-)sent so far (a refresh sends only the changed ones)."""
        self._send_terrain_tiles()
        self._terrain_version = self._terrain.version
        self._belief_version = self._belief.version
        self._mode_shown = self.settings.colour_mode

        boundary = np.array([[0, 0, 0], [size_x, 0, 0], [size_x, size_y, 0], [0, size_y, 0],
                             [0, 0, 0]], dtype=np.float64)
        self._add(sc.add_line_segments("/map/boundary", polyline_segments(boundary),
                                       (120, 120, 120), thickness=0.04))

        # Candidates: pucks sized and coloured by score (one batched mesh: one draw call).
        self._candidates = np.asarray(mission.candidates(), dtype=np.float64).reshape(-1, 2)
        n_cand = len(self._candidates)
        spacing = math.sqrt(size_x * size_y / max(n_cand, 1))
        self._puck_radius_m = 0.2 * spacing
        self._puck_height_m = 0.04 * self._map_scale_m / 20.0 + 0.04
        pv, pf = _puck_mesh()
        self.candidate_marks = self._add(sc.add_batched_meshes_simple(
            "/candidates/scores", pv, pf,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (max(n_cand, 1), 1)),
            batched_positions=self._candidate_positions() if n_cand else np.zeros((1, 3)),
            batched_scales=self._candidate_scales(None) if n_cand else np.zeros((1, 3)),
            batched_colors=np.full((max(n_cand, 1), 3), 150, np.uint8),
            cast_shadow=False, receive_shadow=False, lod="off", material="toon3",
            visible=n_cand > 0))

        self.robot_frames: dict[str, Any] = {}
        self.robot_bodies: dict[str, Any] = {}
        self.footprints: dict[str, Any] = {}
        self.plans: dict[str, Any] = {}
        self.robot_labels: dict[str, Any] = {}
        self.target_rings: dict[str, Any] = {}
        self.robot_rgb: dict[str, tuple[int, int, int]] = {}
        ring_r = max(0.42 * spacing, 0.4)
        for i, robot in enumerate(scenario.robots):
            rgb = colors.robot_rgb(i)
            self.robot_rgb[robot.id] = rgb
            x, y, heading = robot.start
            ground = float(self.ground_height(np.array([[x, y]]))[0])
            kind = profile(robot.kind)
            z0 = ground + kind.body_height_m(scenario)
            frame = self._add(sc.add_frame(
                f"/robots/{robot.id}", show_axes=False, position=(x, y, z0),
                wxyz=vtf.SO3.from_z_radians(float(heading)).wxyz))
            mesh = mesh_for(kind.mesh, scenario)
            body = self._add(sc.add_glb(f"/robots/{robot.id}/body", glb_data=_glb(mesh),
                                        cast_shadow=False, receive_shadow=False))
            if self._on_select is not None:
                body.on_click(lambda _e, rid=robot.id: self._select(f"robot:{rid}"))
            self.robot_bodies[robot.id] = body
            self.robot_labels[robot.id] = self._add(sc.add_label(
                f"/robots/{robot.id}/label", robot.id,
                position=(0.0, 0.0, kind.label_height_m),
                anchor="bottom-center", font_screen_scale=0.85))
            self.robot_frames[robot.id] = frame
            radius = profile(robot.kind).sensing(scenario).footprint_radius_m()
            self.footprints[robot.id] = self._add(sc.add_line_segments(
                f"/footprints/{robot.id}", circle_segments(radius), rgb, thickness=0.04,
                position=(x, y, ground + 0.05)))
            n_plan = scenario.mpc.horizon + 1
            self.plans[robot.id] = self._add(sc.add_line_segments(
                f"/plans/{robot.id}", polyline_segments(np.tile([[x, y, z0]], (n_plan, 1))),
                rgb, thickness=0.06))
            # The robot's current target: a ring in its colour (the chosen candidate when
            # searching), joined to the robot by its assignment line.
            self.target_rings[robot.id] = self._add(sc.add_line_segments(
                f"/candidates/chosen/{robot.id}", circle_segments(ring_r, 32), rgb,
                thickness=0.1, position=(x, y, ground + 0.1)))

        start_pts = np.array([[r.start[0], r.start[1], 0.0] for r in scenario.robots])
        self.assignment_lines = self._add(sc.add_line_segments(
            "/assignments", np.stack([start_pts, start_pts], 1),
            self._robot_segment_rgb(), thickness=0.03))

        self.subjects: dict[str, Any] = {}
        self.subject_labels: dict[str, Any] = {}
        for subject in scenario.subjects:
            xy = subject.position_m or (size_x / 2.0, size_y / 2.0)
            handle = self._add(sc.add_icosphere(
                f"/subjects/{subject.id}", radius=self._marker_m(0.3),
                color=colors.STATUS_RGB["unknown"], position=(xy[0], xy[1], 0.3)))
            if self._on_select is not None:
                handle.on_click(lambda _e, sid=subject.id: self._select(f"subject:{sid}"))
            self.subjects[subject.id] = handle
            self.subject_labels[subject.id] = self._add(sc.add_label(
                f"/subjects/{subject.id}/label", f"{subject.id} unknown",
                position=(0.0, 0.0, 0.45), anchor="bottom-center", font_screen_scale=0.85))

        rx, ry = scenario.map.rescue_xy_m
        rz = float(self.ground_height(np.array([[rx, ry]]))[0])
        self._rescue_xy = (rx, ry)
        self._add(sc.add_line_segments("/rescue/ring", circle_segments(self._marker_m(1.0)),
                                       (40, 200, 80),
                                       thickness=0.08, position=(rx, ry, rz + 0.05)))
        self._add(sc.add_line_segments("/rescue/pole", np.array([[[0, 0, 0], [0, 0, 2.0]]]),
                                       (40, 200, 80), thickness=0.06, position=(rx, ry, rz)))
        self.rescue_label = self._add(sc.add_label(
            "/rescue/label", "R (safe)", position=(rx, ry, rz + 2.1), anchor="bottom-center",
            font_screen_scale=0.85))
        self.wind_labels: list[tuple[tuple[float, float], Any]] = []
        for k, zone in enumerate(scenario.environment.wind_zones):
            cx, cy = zone.center_m
            cz = float(self.ground_height(np.array([[cx, cy]]))[0])
            self._add(sc.add_line_segments(f"/wind/zone_{k}", circle_segments(zone.radius_m),
                                           (90, 170, 255), thickness=0.06,
                                           position=(cx, cy, cz + 0.1)))
            self.wind_labels.append(((cx, cy), self._add(sc.add_label(
                f"/wind/zone_{k}/label", "wind (O_E1)", position=(0.0, 0.0, 0.5),
                anchor="bottom-center", font_screen_scale=0.8))))

        self.selection_ring = self._add(sc.add_line_segments(
            "/selection/ring", circle_segments(self._marker_m(0.75)), (255, 212, 59),
            thickness=0.12,
            visible=False))
        self.apply_initial_camera()

    # -- camera ------------------------------------------------------------------------------

    def opening_camera(self, viewport_px: tuple[float, float] = NOMINAL_VIEWPORT_PX,
                       fov_rad: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(position, look_at) of the opening view of this map in a canvas of `viewport_px`
        (see `framing_camera`): the terrain and the robots flying over it all in view."""
        assert self._truth is not None
        z = self._truth.layers["elevation"]
        z_lo, z_hi = (float(np.nanmin(z)), float(np.nanmax(z))) if z.size else (0.0, 0.0)
        above = max([profile(r.kind).body_height_m(self.scenario) for r in self.scenario.robots]
                    + [0.0])
        panel = GUI_PANEL_PX if viewport_px[0] >= NARROW_VIEWPORT_PX else 0.0
        fov = math.radians(OPENING_FOV_DEG) if fov_rad is None else fov_rad
        return framing_camera(self.scenario.map.size_m, fov_rad=fov,
                              z_range_m=(z_lo, z_hi + above), viewport_px=viewport_px,
                              panel_px=panel)

    def apply_initial_camera(self) -> None:
        """What new browsers (and viser's "Reset view") start from: the whole map."""
        position, look_at = self.opening_camera()
        cam = self.server.initial_camera
        cam.fov = math.radians(OPENING_FOV_DEG)
        cam.position = tuple(position)
        cam.look_at = tuple(look_at)
        distance = float(np.linalg.norm(position - look_at))
        cam.near = max(0.01, 0.002 * distance)
        cam.far = max(1000.0, 20.0 * distance)

    def frame_clients(self, client_id: int | None = None) -> None:
        """Move connected browsers' cameras (all, or one) to the opening view fitted to each
        one's own canvas size (the initial camera assumes `NOMINAL_VIEWPORT_PX`)."""
        for cid, client in self.server.get_clients().items():
            if client_id is not None and cid != client_id:
                continue
            try:
                cam = client.camera
                size = (float(cam.image_width), float(cam.image_height))
                viewport = size if min(size) > 0 else NOMINAL_VIEWPORT_PX
                position, look_at = self.opening_camera(viewport, float(cam.fov))
                cam.position = position
                cam.look_at = look_at
            except (AssertionError, ValueError):  # the browser has not reported a camera yet
                continue

    def _follow(self, record: StepRecord) -> None:
        rid = self.settings.follow
        robot = next((r for r in record.robots if r.id == rid), None)
        if robot is None:
            self._follow_last = None
            return
        target = np.asarray(robot.position_m, dtype=np.float64)
        for client in self.server.get_clients().values():
            try:
                cam = client.camera
                offset = target - np.asarray(cam.look_at, dtype=np.float64)
                if float(np.linalg.norm(offset)) > 1e-3:
                    # Translating the position moves look_at with it: the user's angle and
                    # zoom stay, the robot comes to the centre.
                    cam.position = np.asarray(cam.position, dtype=np.float64) + offset
            except (AssertionError, ValueError):
                continue
        self._follow_last = target

    # -- grid products -----------------------------------------------------------------------

    def _truth_subsampled(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        assert self._truth is not None
        g = self._truth
        z = g.layers["elevation"]
        s = max(_stride(len(g.xs), MAX_TRUTH_CELLS), _stride(len(g.ys), MAX_TRUTH_CELLS))
        return g.xs[::s], g.ys[::s], z[::s, ::s]

    def ground_height(self, xy: np.ndarray) -> np.ndarray:
        """True ground elevation at xy (M, 2) [m] (what robots stand on)."""
        assert self._truth is not None
        g = self._truth
        return sample_grid(g.xs, g.ys, g.layers["elevation"], xy)

    def estimate_height(self, xy: np.ndarray) -> np.ndarray:
        """Terrain GP mean at xy (M, 2) [m]."""
        assert self._terrain is not None
        g = self._terrain
        return sample_grid(g.xs, g.ys, g.layers["mean"], xy)

    def colour_range(self, mode: str) -> tuple[float, float]:
        """The fixed colour scale of a terrain colouring: comparable from tick to tick."""
        if mode == "slope":
            # At the O_E2 slope limit the colour saturates (paper Sec. IV, O_E2).
            return 0.0, float(self.scenario.environment.slope_limit)
        if mode == "belief":
            return 0.0, 1.0
        # [0, sigma_f]: the prior std is the brightest colour (the paper's Fig. 5 shows it
        # shrinking).
        return 0.0, float(self.scenario.terrain_gp.signal_std_m)

    def _colour_values(self, mode: str, xs: np.ndarray, ys: np.ndarray, s: int) -> np.ndarray:
        """The layer that colours the terrain mesh, at the mesh's vertices (ny, nx)."""
        assert self._terrain is not None
        t = self._terrain
        if mode == "belief" and self._belief is not None:
            b = self._belief
            if b.layers["mean"].shape == t.layers["mean"].shape and np.array_equal(
                    b.xs, t.xs) and np.array_equal(b.ys, t.ys):
                values: np.ndarray = b.layers["mean"][::s, ::s]
                return values
            gx, gy = np.meshgrid(xs, ys)
            pts = np.stack([gx.ravel(), gy.ravel()], 1)
            return sample_grid(b.xs, b.ys, b.layers["mean"], pts).reshape(gx.shape)
        layer = "slope" if mode == "slope" and "slope" in t.layers else "std"
        values = t.layers[layer][::s, ::s]
        return values

    @property
    def terrain_mesh(self) -> Any:
        """The terrain estimate's mesh on a one-tile map (its first tile on a larger one)."""
        return self.terrain_tiles[(0, 0)]

    def _mesh_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(xs, ys, heights, shaded colours) of the whole terrain mesh, subsampled."""
        assert self._terrain is not None
        grid = self._terrain
        spacing = float(min(np.diff(grid.xs[:2]).min(initial=1.0),
                            np.diff(grid.ys[:2]).min(initial=1.0)))
        s = max(_stride(len(grid.xs), MAX_MESH_CELLS), _stride(len(grid.ys), MAX_MESH_CELLS),
                int(np.ceil(MESH_SPACING_M / max(spacing, 1e-9) - 1e-9)))
        xs, ys = grid.xs[::s], grid.ys[::s]
        z = grid.layers["mean"][::s, ::s]
        mode = self.settings.colour_mode
        lo, hi = self.colour_range(mode)
        values = self._colour_values(mode, xs, ys, s)
        table = colors.HEAT if mode == "belief" else colors.VIRIDIS
        return xs, ys, z, self.shade(colors.ramp(values, table, lo, hi), xs, ys, z)

    @staticmethod
    def tile_slices(n_x: int, n_y: int, side_m: tuple[float, float]) -> dict[
            tuple[int, int], tuple[slice, slice]]:
        """Vertex index ranges (rows, columns) of each tile of an n_y x n_x vertex grid over a
        map of `side_m`: about `TILE_SIDE_M` square, neighbours sharing their border vertices
        (the surface is seamless)."""
        def cuts(n: int, side: float) -> list[int]:
            k = max(1, int(np.ceil(side / TILE_SIDE_M - 1e-9)))
            return [round(i * (n - 1) / k) for i in range(k + 1)]

        cx, cy = cuts(n_x, side_m[0]), cuts(n_y, side_m[1])
        return {(i, j): (slice(cy[j], cy[j + 1] + 1), slice(cx[i], cx[i + 1] + 1))
                for j in range(len(cy) - 1) for i in range(len(cx) - 1)}

    def _send_terrain_tiles(self, force: bool = False) -> int:
        """Send the tiles whose heights or colours changed (all of them the first time, or
        with `force`); returns how many were sent."""
        xs, ys, z, rgb = self._mesh_arrays()
        sent = 0
        tiles = self.tile_slices(len(xs), len(ys), self.scenario.map.size_m)
        one = len(tiles) == 1
        if not one and not self.terrain_tiles:  # the tiles' common parent
            self._add(self.server.scene.add_frame("/terrain/estimate", show_axes=False))
        for key, (rows, cols) in tiles.items():
            tz, trgb = z[rows, cols], rgb[rows, cols]
            shown = np.round(tz, 4).tobytes() + trgb.tobytes()  # 0.1 mm: below anything drawn
            if not force and self._tile_sent.get(key) == shown:
                continue
            verts, faces = grid_mesh(xs[cols], ys[rows], tz)
            glb = unlit_glb(verts, faces, trgb)
            handle = self.terrain_tiles.get(key)
            if handle is None:
                name = "/terrain/estimate" if one else f"/terrain/estimate/tile_{key[0]}_{key[1]}"
                self.terrain_tiles[key] = self._add(self.server.scene.add_glb(
                    name, glb_data=glb, cast_shadow=False, receive_shadow=False))
            else:
                handle.glb_data = glb
            self._tile_sent[key] = shown
            sent += 1
        self.tiles_sent += sent
        return sent

    @staticmethod
    def shade(rgb: np.ndarray, xs: np.ndarray, ys: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Data colours times the baked hillshade of the surface they are drawn on."""
        shaded = rgb.astype(np.float64) * hillshade(xs, ys, z)[..., None]
        out: np.ndarray = np.clip(np.rint(shaded), 0, 255).astype(np.uint8)
        return out

    def _candidate_positions(self) -> np.ndarray:
        z = self.estimate_height(self._candidates) + CANDIDATE_LIFT_M
        return np.concatenate([self._candidates, z[:, None]], 1)

    def _candidate_scales(self, score: np.ndarray | None) -> np.ndarray:
        n = len(self._candidates)
        if score is None or len(score) != n:
            t = np.zeros(n)
        else:
            lo, hi = score_range(score)
            t = np.clip((np.asarray(score, float) - lo) / (hi - lo if hi - lo > 1e-12 else 1.0),
                        0.0, 1.0)
            t = np.where(np.isfinite(t), t, 0.0)
        r = self._puck_radius_m * (0.3 + 0.7 * t ** 1.5)
        return np.stack([r, r, np.full(n, self._puck_height_m)], 1)

    def _robot_segment_rgb(self) -> np.ndarray:
        rgb = np.array([self.robot_rgb[r.id] for r in self.scenario.robots], np.uint8)
        return np.repeat(rgb.reshape(-1, 1, 3), 2, axis=1)

    def refresh_grids(self, mission: SceneSource, record: StepRecord | None,
                      now_s: float | None = None, force: bool = False) -> bool:
        """Re-send the terrain mesh when what it shows changed, at most `grid_refresh_hz`
        (a change of colouring, made in the GUI, goes out at once). Returns True when sent."""
        now_s = time.monotonic() if now_s is None else now_s
        mode = self.settings.colour_mode
        mode_changed = mode != self._mode_shown
        period_s = 1.0 / max(self.settings.grid_refresh_hz, 1e-3)
        if not (force or mode_changed) and now_s - self._last_grid_refresh_s < period_s:
            return False
        terrain_may_change = force or record is None or record.terrain_changed
        terrain_changed = belief_changed = False
        if terrain_may_change:
            terrain = mission.terrain_grid()
            terrain_changed = terrain.version != self._terrain_version
            self._terrain = terrain
        if mode == "belief" or force:
            belief = mission.belief_grid()
            belief_changed = belief.version != self._belief_version
            self._belief = belief
        if not (force or mode_changed or terrain_changed or (mode == "belief"
                                                             and belief_changed)):
            return False
        assert self._terrain is not None
        self._send_terrain_tiles(force=force)
        self._terrain_version = self._terrain.version
        if self._belief is not None:
            self._belief_version = self._belief.version
        self._mode_shown = mode
        if terrain_changed or force:
            # The candidates stand on the estimate.
            self.candidate_marks.batched_positions = self._candidate_positions()
        self._last_grid_refresh_s = now_s
        return True

    # -- per tick ----------------------------------------------------------------------------

    def _score_robot(self, record: StepRecord, scores: dict[str, np.ndarray]) -> str | None:
        """The chosen robot, or (auto) the first searching robot that has scores."""
        order = [r.id for r in self.scenario.robots]
        wanted = self.settings.score_robot
        if wanted in order:
            return wanted
        searching = {r.id for r in record.robots if r.task == "SEARCH"}
        return next((rid for rid in order if rid in scores and rid in searching),
                    next((rid for rid in order if rid in scores), order[0] if order else None))

    def _update_candidates(self, record: StepRecord, mission: SceneSource) -> None:
        if not len(self._candidates):
            return
        scores = mission.candidate_scores()
        rid = self._score_robot(record, scores)
        score = scores.get(rid) if rid is not None else None
        if score is not None and len(score) != len(self._candidates):
            score = None
        shown_rid, shown = self._scores_shown
        if shown_rid == rid and ((shown is None and score is None) or (
                shown is not None and score is not None and np.array_equal(shown, score))):
            return
        self._scores_shown = (rid, None if score is None else np.array(score, dtype=float))
        self.candidate_marks.batched_scales = self._candidate_scales(score)
        if score is None:
            self.candidate_marks.batched_colors = np.full((len(self._candidates), 3), 150,
                                                          np.uint8)
        else:
            self.candidate_marks.batched_colors = colors.ramp(np.asarray(score, float),
                                                              colors.ICE, *score_range(score))

    def _update_labels(self, record: StepRecord) -> None:
        """Merge labels that would overlap into their first member's label."""
        items: list[tuple[Any, tuple[float, float], str]] = [
            (self.rescue_label, self._rescue_xy, "R (safe)")]
        for (xy, handle) in self.wind_labels:
            items.append((handle, xy, "wind (O_E1)"))
        by_id = {r.id: r for r in record.robots}
        for r in self.scenario.robots:
            robot = by_id.get(r.id)
            if robot is not None:
                items.append((self.robot_labels[r.id],
                              (robot.position_m[0], robot.position_m[1]), r.id))
        for s in record.subjects:
            if s.id in self.subject_labels:
                items.append((self.subject_labels[s.id], s.position_m, f"{s.id} {s.status}"))
        leaders = cluster_labels(np.array([xy for _, xy, _ in items], dtype=np.float64),
                                 LABEL_CLUSTER_FRACTION * self._map_scale_m)
        for i, (handle, _, _) in enumerate(items):
            if leaders[i] == i:
                text = " · ".join(items[j][2] for j in range(len(items)) if leaders[j] == i)
                state = (text, True)
            else:
                state = (self._label_state.get(handle.name, ("", True))[0], False)
            if self._label_state.get(handle.name) != state:
                if state[1]:
                    handle.text = state[0]
                handle.visible = state[1]
                self._label_state[handle.name] = state

    def selected_position(self, record: StepRecord) -> tuple[float, float, float] | None:
        """Ground point under the selected object, or None."""
        sel = self.settings.selected or ""
        kind, _, oid = sel.partition(":")
        xy: tuple[float, float] | None = None
        if kind == "robot":
            robot = next((r for r in record.robots if r.id == oid), None)
            xy = None if robot is None else (robot.position_m[0], robot.position_m[1])
        elif kind == "subject":
            subject = next((s for s in record.subjects if s.id == oid), None)
            xy = None if subject is None else subject.position_m
        if xy is None:
            return None
        z = float(self.ground_height(np.array([xy]))[0])
        return (float(xy[0]), float(xy[1]), z + 0.08)

    def update(self, record: StepRecord, mission: SceneSource,
               now_s: float | None = None) -> None:
        """Move every node to `record`'s state (call inside `server.atomic()`)."""
        self.record = record
        self.truth_mesh.visible = self.settings.show_truth
        self.refresh_grids(mission, record, now_s)

        order = [r.id for r in self.scenario.robots]
        by_id = {r.id: r for r in record.robots}
        robots = [(i, rid, by_id[rid]) for i, rid in enumerate(order) if rid in by_id]
        subjects = [(s, self.subjects[s.id]) for s in record.subjects if s.id in self.subjects]
        # every height of the step in two grid lookups, not one per node (the
        # lookups were a third of the scene's cost on large_area's 12 robots and 6 subjects)
        ground_xy = np.array([r.position_m[:2] for _, _, r in robots]
                             + [s.position_m for s, _ in subjects], dtype=np.float64)
        grounds = self.ground_height(ground_xy) if len(ground_xy) else np.zeros(0)
        targets = np.array([r.target_m for _, _, r in robots], dtype=np.float64).reshape(-1, 2)
        target_z = self.estimate_height(targets) + 0.1 if len(targets) else np.zeros(0)
        assign = np.zeros((len(order), 2, 3))
        for k, (i, rid, robot) in enumerate(robots):
            pos = np.asarray(robot.position_m, dtype=np.float64)
            frame = self.robot_frames[rid]
            half = 0.5 * float(robot.heading_rad)  # a rotation about +z as a unit quaternion
            _place(frame, pos, (math.cos(half), 0.0, 0.0, math.sin(half)))
            _place(self.footprints[rid], (pos[0], pos[1], float(grounds[k]) + 0.05))
            plan = np.asarray(robot.plan_m, dtype=np.float64).reshape(-1, 3)
            if len(plan):
                self.plans[rid].points = polyline_segments(plan)
            tx, ty, tz = float(targets[k, 0]), float(targets[k, 1]), float(target_z[k])
            _place(self.target_rings[rid], (tx, ty, tz))
            assign[i, 0] = pos
            assign[i, 1] = (tx, ty, tz)
        self.assignment_lines.points = assign
        self._update_candidates(record, mission)

        for j, (subject, handle) in enumerate(subjects):
            x, y = subject.position_m
            lift = 1.2 if subject.status == "carried" else self._marker_m(0.3)
            _place(handle, (x, y, float(grounds[len(robots) + j]) + lift))
            handle.color = colors.STATUS_RGB.get(subject.status, (255, 0, 255))
        self._update_labels(record)

        where = self.selected_position(record)
        self.selection_ring.visible = where is not None
        if where is not None:
            self.selection_ring.position = where
        if self.settings.follow:
            self._follow(record)

    # -- what the legend shows ---------------------------------------------------------------

    def legend_bars(self, mission: SceneSource) -> list[ColourBar]:
        """A colour bar per coloured layer now drawn, with the data's current range."""
        mode = self.settings.colour_mode
        lo, hi = self.colour_range(mode)
        bars: list[ColourBar] = []
        if mode == "belief" and self._belief is not None:
            d_lo, d_hi = colors.data_range(self._belief.layers["mean"])
            bars.append(ColourBar("belief", "Belief (terrain colour)", LAYER_UNITS["belief"],
                                  colors.HEAT, lo, hi, d_lo, d_hi,
                                  "belief GP mean that a subject is there, 0 - 1"))
        elif self._terrain is not None:
            layer = "slope" if mode == "slope" and "slope" in self._terrain.layers else "std"
            d_lo, d_hi = colors.data_range(self._terrain.layers[layer])
            if layer == "slope":
                bars.append(ColourBar("terrain_slope", "Terrain slope (terrain colour)",
                                      LAYER_UNITS["slope"], colors.VIRIDIS, lo, hi, d_lo, d_hi,
                                      "|grad| of the GP mean; saturates at the O_E2 limit"))
            else:
                bars.append(ColourBar("terrain_std", "Terrain std (terrain colour)",
                                      LAYER_UNITS["std"], colors.VIRIDIS, lo, hi, d_lo, d_hi,
                                      "terrain GP std; the prior sigma_f is the brightest"))
        rid, score = self._scores_shown
        if score is not None and len(score):
            s_lo, s_hi = score_range(score)
            d_lo, _ = colors.data_range(score)
            low = (f"; lowest {d_lo:.3g} (the bottom {SCORE_LOW_PERCENTILE:g} % share the "
                   "darkest colour)" if d_lo < s_lo else "")
            bars.append(ColourBar("candidate_scores", f"Candidate scores of {rid}",
                                  LAYER_UNITS["scores"], colors.ICE, s_lo, s_hi,
                                  note="colour and size of the candidate pucks; ring: each "
                                       f"robot's target{low}"))
        else:
            bars.append(ColourBar("candidate_scores", "Candidate scores", LAYER_UNITS["scores"],
                                  colors.ICE, 0.0, 1.0,
                                  note=f"no scores for {rid or 'any robot'} yet"))
        return bars

    def legend_keys(self) -> list[tuple[str, Sequence[tuple[str, tuple[int, int, int]]]]]:
        robots = [(r.id, self.robot_rgb[r.id]) for r in self.scenario.robots]
        return [("Subjects", list(colors.STATUS_RGB.items())), ("Robots", robots)]

    # -- lifecycle ---------------------------------------------------------------------------

    def node_names(self) -> list[str]:
        return [h.name for h in self._handles]

    def handles_under(self, prefix: str) -> list[Any]:
        """Handles whose node name starts with `prefix` (benchmarks hide layers with it)."""
        return [h for h in self._handles if str(h.name).startswith(prefix)]

    def remove(self) -> None:
        """Remove every node (used when another scenario is loaded)."""
        for handle in self._handles:
            # Children go with their parent; removing them again would only warn.
            if not handle._impl.removed:
                handle.remove()
        self._handles.clear()
