"""The cameras: the opening view that frames the whole map, and following a robot.

`framing_camera`, `project_to_ndc` and `follow_distance_m` are pure numpy (the first two
unit-tested against an OpenGL reference); `SceneCamera` applies them to viser's initial camera
and to connected browsers. Following a robot first brings each browser's camera to
`follow_distance_m` from it (a robot on a 100 m map is a speck from the opening view), along
the browser's own viewing direction; after that it only translates the camera, so the user's
own orbit and zoom stay.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import viser

from sar_viz.app.scene.labels import LabelView, xyz_of
from sar_viz.config import Scenario
from sar_viz.kinds import profile
from sar_viz.record import GridView, StepRecord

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
FOLLOW_VIEW_FOOTPRINTS = 3.0
"""Following a robot shows the ground within this many sensing-footprint radii of it (the
footprint, the MPC plan and the targets nearby)."""
FOLLOW_MIN_VIEW_M = 4.0
"""...and at least this far around it [m]."""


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


def follow_distance_m(footprint_radius_m: float, map_scale_m: float, fov_rad: float) -> float:
    """Camera distance for following a robot: the ground within `FOLLOW_VIEW_FOOTPRINTS`
    footprint radii (at least `FOLLOW_MIN_VIEW_M`, at most half the map) spans the view's
    half-height."""
    radius = max(FOLLOW_VIEW_FOOTPRINTS * footprint_radius_m, FOLLOW_MIN_VIEW_M)
    radius = min(radius, max(0.5 * map_scale_m, 1.0))
    return radius / math.tan(0.5 * fov_rad)


def label_view_of(camera: viser.CameraHandle) -> LabelView:
    """The view a browser's camera shows (raises AssertionError before it has reported)."""
    return LabelView(xyz_of(camera.position), xyz_of(camera.look_at), float(camera.fov),
                     float(camera.image_width), float(camera.image_height))


class SceneCamera:
    """The cameras of one mission's scene: viser's initial camera (what new browsers and
    "Reset view" start from), each connected browser's framing, and following a robot.

    Args:
        server: The viser server.
        scenario: The mission's scenario (map size, robot kinds).
        truth: The true terrain (its height range is framed).
    """

    def __init__(self, server: viser.ViserServer, scenario: Scenario, truth: GridView) -> None:
        self.server = server
        self.scenario = scenario
        z = truth.layers["elevation"]
        self.height_range_m = ((float(np.nanmin(z)), float(np.nanmax(z))) if z.size
                               else (0.0, 0.0))
        """(lowest, highest) true ground of the map [m] (the truth does not change)."""
        self.zoomed_to: dict[int, str] = {}
        """Robot each browser's camera was brought close to (by client id) since Follow chose
        it: the zoom happens once, then the camera only follows."""

    def opening_label_view(self) -> LabelView:
        """The opening view in the nominal canvas (labels' layout before any browser says
        what it shows)."""
        position, look_at = self.opening_camera()
        return LabelView(xyz_of(position), xyz_of(look_at), math.radians(OPENING_FOV_DEG),
                         *NOMINAL_VIEWPORT_PX)

    def opening_camera(self, viewport_px: tuple[float, float] = NOMINAL_VIEWPORT_PX,
                       fov_rad: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(position, look_at) of the opening view of this map in a canvas of `viewport_px`
        (see `framing_camera`): the terrain and the robots flying over it all in view."""
        z_lo, z_hi = self.height_range_m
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

    def follow(self, record: StepRecord, robot_id: str) -> None:
        """Bring the robot to the centre of every browser's view; the first time for this
        robot (per browser), also to `follow_distance_m` from it."""
        robot = next((r for r in record.robots if r.id == robot_id), None)
        if robot is None:
            return
        target = np.asarray(robot.position_m, dtype=np.float64)
        footprint = profile(robot.kind).sensing(self.scenario).footprint_radius_m()
        for cid, client in self.server.get_clients().items():
            try:
                cam = client.camera
                position = np.asarray(cam.position, dtype=np.float64)
                look_at = np.asarray(cam.look_at, dtype=np.float64)
                if self.zoomed_to.get(cid) != robot_id:
                    back = position - look_at
                    norm = float(np.linalg.norm(back))
                    back = back / norm if norm > 1e-9 else np.array([0.0, -0.6, 0.8])
                    distance = follow_distance_m(footprint, max(self.scenario.map.size_m),
                                                 float(cam.fov))
                    # position first (it carries look_at along), then look_at: the camera
                    # keeps the browser's viewing direction, at the new distance.
                    cam.position = target + distance * back
                    cam.look_at = target
                    self.zoomed_to[cid] = robot_id
                    continue
                offset = target - look_at
                if float(np.linalg.norm(offset)) > 1e-3:
                    # Translating the position moves look_at with it: the user's angle and
                    # zoom stay, the robot comes to the centre.
                    cam.position = position + offset
            except (AssertionError, ValueError):
                continue

    def stop_following(self) -> None:
        """Follow is off: choosing a robot again brings the cameras close to it again."""
        if self.zoomed_to:
            self.zoomed_to.clear()
