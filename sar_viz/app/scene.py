"""Mission state -> viser scene nodes.

Every node is created once in `MissionScene.__init__` under a fixed name (`/robots/<id>`,
`/plans/<id>`, `/terrain/estimate`, ...); a tick only assigns properties of the existing handles
(`.position`, `.wxyz`, `.points`, `.colors`, `.glb_data`, ...). The caller wraps `update` in
`server.atomic()` so one tick's changes reach each browser together.

The terrain and belief grids are the expensive part (a GLB mesh and a few thousand points): they
are refreshed only when the grid's `version` changed, and at most `grid_refresh_hz` times a
second, so a fast-running mission never floods the websocket with meshes.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import trimesh
import viser

from sar_viz.app import colors
from sar_viz.app.meshes import mesh_for
from sar_viz.config import Scenario
from sar_viz.record import GridView, StepRecord

MAX_MESH_CELLS = 80
"""The terrain mesh is subsampled to at most this many vertices per axis (bounds GLB size)."""
MAX_BELIEF_POINTS_PER_AXIS = 50
"""The belief heatmap is subsampled to at most this many points per axis."""
DRAPE_OFFSET_M = 0.06
"""Height of the belief heatmap above the terrain estimate, so it is not z-fighting [m]."""
CIRCLE_SEGMENTS = 48


class MissionLike(Protocol):
    """What the scene needs from a mission (the lead's `sar_viz.mission.Mission` has it all)."""

    scenario: Scenario

    def terrain_grid(self) -> GridView: ...
    def belief_grid(self) -> GridView: ...
    def truth_grid(self) -> GridView: ...
    def candidates(self) -> np.ndarray: ...
    def candidate_scores(self) -> dict[str, np.ndarray]: ...


@dataclass
class SceneSettings:
    """Display choices set from the GUI (read by the tick thread only)."""

    terrain_colour: str = "std"
    """Colour the terrain estimate by `std` or `slope`."""
    show_truth: bool = True
    """Show the true terrain as a faint wireframe."""
    show_belief: bool = True
    """Show the belief heatmap."""
    score_robot: str | None = None
    """Whose candidate scores colour the candidate targets (None: the first robot)."""
    grid_refresh_hz: float = 2.0
    """Upper bound on terrain / belief refreshes per second."""


# ---------------------------------------------------------------------------------------------
# Small geometry helpers (pure numpy, unit-tested through the scene).


def yaw_wxyz(heading_rad: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by `heading_rad` about +z."""
    half = 0.5 * float(heading_rad)
    return np.array([np.cos(half), 0.0, 0.0, np.sin(half)])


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
    return top * (1 - ty) + bottom * ty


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


def coloured_glb(vertices: np.ndarray, faces: np.ndarray, rgb: np.ndarray) -> bytes:
    """A vertex-coloured mesh as GLB bytes (viser's simple meshes have one colour only)."""
    rgba = np.concatenate([rgb.reshape(-1, 3), np.full((len(vertices), 1), 255, np.uint8)], 1)
    mesh = trimesh.Trimesh(vertices, faces, vertex_colors=rgba, process=False)
    with io.BytesIO() as buf:
        mesh.export(buf, file_type="glb")
        return buf.getvalue()


def _glb(mesh: trimesh.Trimesh) -> bytes:
    with io.BytesIO() as buf:
        mesh.export(buf, file_type="glb")
        return buf.getvalue()


# ---------------------------------------------------------------------------------------------


class MissionScene:
    """All scene nodes of one mission; `update(record)` moves them, never creates new ones."""

    def __init__(self, server: viser.ViserServer, mission: MissionLike,
                 settings: SceneSettings | None = None) -> None:
        self.server = server
        self.settings = settings or SceneSettings()
        self.scenario: Scenario = mission.scenario
        self._handles: list[Any] = []
        self._terrain_version = -1
        self._belief_version = -1
        self._terrain_colour_shown = ""
        self._last_grid_refresh_s = -np.inf
        self._terrain: GridView | None = None
        self._truth: GridView | None = None
        self._targets: dict[str, tuple[float, float]] = {}
        self._candidates = np.zeros((0, 2))
        self._candidate_z = np.zeros(0)
        self._build(mission)

    # -- construction ------------------------------------------------------------------------

    def _add(self, handle: Any) -> Any:
        self._handles.append(handle)
        return handle

    def _build(self, mission: MissionLike) -> None:
        sc = self.scene_api = self.server.scene
        scenario = self.scenario
        size_x, size_y = scenario.map.size_m

        self._truth = mission.truth_grid()
        self._terrain = mission.terrain_grid()
        tx, ty, tz = self._truth_subsampled()
        verts, faces = grid_mesh(tx, ty, tz)
        self.truth_mesh = self._add(sc.add_mesh_simple(
            "/terrain/truth", verts, faces, color=(200, 200, 210), wireframe=True,
            opacity=0.25, visible=self.settings.show_truth))
        self.terrain_mesh = self._add(sc.add_glb(
            "/terrain/estimate", glb_data=self._terrain_glb(self._terrain),
            cast_shadow=False, receive_shadow=False))
        self._terrain_version = self._terrain.version
        self._terrain_colour_shown = self.settings.terrain_colour

        boundary = np.array([[0, 0, 0], [size_x, 0, 0], [size_x, size_y, 0], [0, size_y, 0],
                             [0, 0, 0]], dtype=np.float64)
        self._add(sc.add_line_segments("/map/boundary", polyline_segments(boundary),
                                       (120, 120, 120), thickness=0.04))

        belief = mission.belief_grid()
        bxy, bstride = self._belief_xy(belief)
        self._belief_stride = bstride
        self.belief_cloud = self._add(sc.add_point_cloud(
            "/belief/heatmap", self._drape(bxy), self._belief_rgb(belief),
            # Dots smaller than the grid spacing: the terrain's colouring shows between them.
            point_size=0.3 * self._belief_spacing_m(belief),
            point_shape="circle", point_shading="flat", visible=self.settings.show_belief))
        self._belief_version = belief.version

        self._candidates = np.asarray(mission.candidates(), dtype=np.float64).reshape(-1, 2)
        self._candidate_z = self._drape(self._candidates)[:, 2] + 0.1
        self.candidate_cloud = self._add(sc.add_point_cloud(
            "/candidates/scores", self._candidate_points(),
            np.full((len(self._candidates), 3), 160, np.uint8),
            point_size=0.0125 * min(size_x, size_y),
            point_shape="square", point_shading="flat"))

        n_robots = len(scenario.robots)
        self.robot_frames: dict[str, Any] = {}
        self.footprints: dict[str, Any] = {}
        self.plans: dict[str, Any] = {}
        self.robot_labels: dict[str, Any] = {}
        self.robot_rgb: dict[str, tuple[int, int, int]] = {}
        for i, robot in enumerate(scenario.robots):
            rgb = colors.robot_rgb(i)
            self.robot_rgb[robot.id] = rgb
            x, y, heading = robot.start
            ground = float(self.ground_height(np.array([[x, y]]))[0])
            z0 = ground + (scenario.biped.com_height_m if robot.kind == "biped"
                           else scenario.quadrotor.cruise_altitude_m)
            frame = self._add(sc.add_frame(f"/robots/{robot.id}", show_axes=False,
                                           position=(x, y, z0), wxyz=yaw_wxyz(heading)))
            mesh = mesh_for(robot.kind, scenario.biped.com_height_m)
            self._add(sc.add_glb(f"/robots/{robot.id}/body", glb_data=_glb(mesh),
                                  cast_shadow=False, receive_shadow=False))
            self.robot_labels[robot.id] = self._add(sc.add_label(
                f"/robots/{robot.id}/label", robot.id,
                position=(0.0, 0.0, 0.9 if robot.kind == "biped" else 0.35),
                anchor="bottom-center"))
            self.robot_frames[robot.id] = frame
            radius = (scenario.sensing.biped_terrain_radius_m if robot.kind == "biped"
                      else scenario.sensing.quad_terrain_radius_m)
            self.footprints[robot.id] = self._add(sc.add_line_segments(
                f"/footprints/{robot.id}", circle_segments(radius), rgb, thickness=0.04,
                position=(x, y, ground + 0.05)))
            n_plan = scenario.mpc.horizon + 1
            self.plans[robot.id] = self._add(sc.add_line_segments(
                f"/plans/{robot.id}", polyline_segments(np.tile([[x, y, z0]], (n_plan, 1))),
                rgb, thickness=0.06))
            self._targets[robot.id] = (x, y)

        start_pts = np.array([[r.start[0], r.start[1], 0.0] for r in scenario.robots])
        self.assignment_lines = self._add(sc.add_line_segments(
            "/assignments", np.stack([start_pts, start_pts], 1),
            self._robot_segment_rgb(), thickness=0.03))
        self.chosen_targets = self._add(sc.add_point_cloud(
            "/candidates/chosen", start_pts + np.array([0.0, 0.0, 0.3]),
            np.array([self.robot_rgb[r.id] for r in scenario.robots], np.uint8).reshape(-1, 3),
            point_size=0.03 * min(size_x, size_y), point_shape="diamond",
            point_shading="flat"))
        assert n_robots == len(self.robot_frames)

        self.subjects: dict[str, Any] = {}
        self.subject_labels: dict[str, Any] = {}
        for subject in scenario.subjects:
            xy = subject.position_m or (size_x / 2.0, size_y / 2.0)
            self.subjects[subject.id] = self._add(sc.add_icosphere(
                f"/subjects/{subject.id}", radius=0.3, color=colors.STATUS_RGB["unknown"],
                position=(xy[0], xy[1], 0.3)))
            self.subject_labels[subject.id] = self._add(sc.add_label(
                f"/subjects/{subject.id}/label", f"{subject.id}: unknown",
                position=(0.0, 0.0, 0.45), anchor="bottom-center"))

        rx, ry = scenario.map.rescue_xy_m
        rz = float(self.ground_height(np.array([[rx, ry]]))[0])
        self._add(sc.add_line_segments("/rescue/ring", circle_segments(1.0), (40, 200, 80),
                                       thickness=0.08, position=(rx, ry, rz + 0.05)))
        self._add(sc.add_line_segments("/rescue/pole", np.array([[[0, 0, 0], [0, 0, 2.0]]]),
                                       (40, 200, 80), thickness=0.06, position=(rx, ry, rz)))
        self._add(sc.add_label("/rescue/label", "R (safe)", position=(rx, ry, rz + 2.1),
                               anchor="bottom-center"))
        for k, zone in enumerate(scenario.environment.wind_zones):
            cx, cy = zone.center_m
            cz = float(self.ground_height(np.array([[cx, cy]]))[0])
            self._add(sc.add_line_segments(f"/wind/zone_{k}", circle_segments(zone.radius_m),
                                           (90, 170, 255), thickness=0.06,
                                           position=(cx, cy, cz + 0.1)))
            self._add(sc.add_label(f"/wind/zone_{k}/label", "wind (O_E1)",
                                   position=(0.0, 0.0, 0.5), anchor="bottom-center"))

    # -- grid products -----------------------------------------------------------------------

    def _truth_subsampled(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        assert self._truth is not None
        g = self._truth
        z = g.layers["elevation"]
        s = max(_stride(len(g.xs), 40), _stride(len(g.ys), 40))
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

    def _terrain_glb(self, grid: GridView) -> bytes:
        s = max(_stride(len(grid.xs), MAX_MESH_CELLS), _stride(len(grid.ys), MAX_MESH_CELLS))
        xs, ys = grid.xs[::s], grid.ys[::s]
        mean = grid.layers["mean"][::s, ::s]
        if self.settings.terrain_colour == "slope" and "slope" in grid.layers:
            # Fixed range: at the O_E2 slope limit the colour saturates (paper Sec. IV, O_E2).
            rgb = colors.viridis(grid.layers["slope"][::s, ::s], 0.0,
                                 self.scenario.environment.slope_limit)
        else:
            # Fixed range [0, sigma_f]: the prior std is the brightest colour, so colours are
            # comparable across ticks (the paper's Fig. 5 shows the std shrinking).
            rgb = colors.viridis(grid.layers["std"][::s, ::s], 0.0,
                                 self.scenario.terrain_gp.signal_std_m)
        verts, faces = grid_mesh(xs, ys, mean)
        return coloured_glb(verts, faces, rgb)

    def _belief_xy(self, grid: GridView) -> tuple[np.ndarray, int]:
        s = max(_stride(len(grid.xs), MAX_BELIEF_POINTS_PER_AXIS),
                _stride(len(grid.ys), MAX_BELIEF_POINTS_PER_AXIS))
        gx, gy = np.meshgrid(grid.xs[::s], grid.ys[::s])
        return np.stack([gx.ravel(), gy.ravel()], 1), s

    def _belief_spacing_m(self, grid: GridView) -> float:
        s = self._belief_stride
        dx = float(grid.xs[s] - grid.xs[0]) if len(grid.xs) > s else 1.0
        dy = float(grid.ys[s] - grid.ys[0]) if len(grid.ys) > s else 1.0
        return max(min(abs(dx), abs(dy)), 0.05)

    def _belief_rgb(self, grid: GridView) -> np.ndarray:
        s = self._belief_stride
        return colors.heat(grid.layers["mean"][::s, ::s].ravel(), 0.0, 1.0)

    def _drape(self, xy: np.ndarray) -> np.ndarray:
        z = self.estimate_height(xy) + DRAPE_OFFSET_M
        return np.concatenate([np.asarray(xy, dtype=np.float64).reshape(-1, 2), z[:, None]], 1)

    def _candidate_points(self) -> np.ndarray:
        return np.concatenate([self._candidates, self._candidate_z[:, None]], 1)

    def _robot_segment_rgb(self) -> np.ndarray:
        rgb = np.array([self.robot_rgb[r.id] for r in self.scenario.robots], np.uint8)
        return np.repeat(rgb.reshape(-1, 1, 3), 2, axis=1)

    def refresh_grids(self, mission: MissionLike, record: StepRecord | None,
                      now_s: float | None = None, force: bool = False) -> bool:
        """Re-send terrain / belief when their version changed, at most `grid_refresh_hz`.

        Returns True when anything was re-sent.
        """
        now_s = time.monotonic() if now_s is None else now_s
        period_s = 1.0 / max(self.settings.grid_refresh_hz, 1e-3)
        if not force and now_s - self._last_grid_refresh_s < period_s:
            return False
        sent = False
        colour_changed = self._terrain_colour_shown != self.settings.terrain_colour
        terrain_may_change = force or colour_changed or record is None or record.terrain_changed
        if terrain_may_change or self._terrain_version < 0:
            terrain = mission.terrain_grid()
            if force or colour_changed or terrain.version != self._terrain_version:
                self._terrain = terrain
                self.terrain_mesh.glb_data = self._terrain_glb(terrain)
                self._terrain_version = terrain.version
                self._terrain_colour_shown = self.settings.terrain_colour
                # Things draped over the estimate follow it.
                self._candidate_z = self._drape(self._candidates)[:, 2] + 0.1
                self.candidate_cloud.points = self._candidate_points()
                sent = True
        if self.settings.show_belief:
            belief = mission.belief_grid()
            if force or sent or belief.version != self._belief_version:
                bxy, _ = self._belief_xy(belief)
                self.belief_cloud.points = self._drape(bxy)
                self.belief_cloud.colors = self._belief_rgb(belief)
                self._belief_version = belief.version
                sent = True
        if sent:
            self._last_grid_refresh_s = now_s
        return sent

    # -- per tick ----------------------------------------------------------------------------

    def update(self, record: StepRecord, mission: MissionLike, now_s: float | None = None) -> None:
        """Move every node to `record`'s state (call inside `server.atomic()`)."""
        self.truth_mesh.visible = self.settings.show_truth
        self.belief_cloud.visible = self.settings.show_belief
        self.refresh_grids(mission, record, now_s)

        order = [r.id for r in self.scenario.robots]
        by_id = {r.id: r for r in record.robots}
        for choice in record.targets:
            self._targets[choice.robot_id] = choice.target_m
        assign = np.zeros((len(order), 2, 3))
        chosen = np.zeros((len(order), 3))
        for i, rid in enumerate(order):
            robot = by_id.get(rid)
            if robot is None:
                continue
            pos = np.asarray(robot.position_m, dtype=np.float64)
            frame = self.robot_frames[rid]
            frame.position = pos
            frame.wxyz = yaw_wxyz(robot.heading_rad)
            ground = float(self.ground_height(pos[None, :2])[0])
            self.footprints[rid].position = (pos[0], pos[1], ground + 0.05)
            plan = np.asarray(robot.plan_m, dtype=np.float64).reshape(-1, 3)
            if len(plan):
                self.plans[rid].points = polyline_segments(plan)
            target = np.asarray(robot.target_m, dtype=np.float64)
            tz = float(self.ground_height(target[None, :])[0]) + 0.3
            assign[i, 0] = pos
            assign[i, 1] = (target[0], target[1], tz)
            chosen[i] = (target[0], target[1], tz)
            text = rid if robot.carrying is None else f"{rid} (carrying {robot.carrying})"
            self.robot_labels[rid].text = text
        self.assignment_lines.points = assign
        self.chosen_targets.points = chosen

        scores = mission.candidate_scores()
        rid = self.settings.score_robot or (order[0] if order else None)
        score = scores.get(rid) if rid is not None else None
        if score is not None and len(score) == len(self._candidates):
            self.candidate_cloud.colors = colors.viridis(np.asarray(score, dtype=np.float64))

        for subject in record.subjects:
            handle = self.subjects.get(subject.id)
            if handle is None:
                continue
            x, y = subject.position_m
            ground = float(self.ground_height(np.array([[x, y]]))[0])
            lift = 1.2 if subject.status == "carried" else 0.3
            handle.position = (x, y, ground + lift)
            handle.color = colors.STATUS_RGB.get(subject.status, (255, 0, 255))
            self.subject_labels[subject.id].text = f"{subject.id}: {subject.status}"

    # -- lifecycle ---------------------------------------------------------------------------

    def node_names(self) -> list[str]:
        return [h.name for h in self._handles]

    def remove(self) -> None:
        """Remove every node (used when another scenario is loaded)."""
        for handle in self._handles:
            # Children go with their parent; removing them again would only warn.
            if not handle._impl.removed:
                handle.remove()
        self._handles.clear()
