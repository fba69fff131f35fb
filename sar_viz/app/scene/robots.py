"""The robots layer: each robot's body, label, sensing footprint, MPC plan and target.

Nodes of robot `<id>`: `/robots/<id>` (a frame at the robot's pose) with `/robots/<id>/body`
(its kind's mesh, clickable) and `/robots/<id>/label`; `/footprints/<id>` (the sensing
footprint's ring on the ground); `/plans/<id>` (the MPC's planned positions, paper Sec. IV);
`/candidates/chosen/<id>` (a ring in the robot's colour on its current target, the chosen
candidate when searching). `/assignments` joins every robot to its target, one segment each.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser
import viser.transforms as vtf

from sar_viz.app.scene import colors
from sar_viz.app.scene.geometry import circle_segments, glb_bytes, polyline_segments
from sar_viz.app.scene.labels import LABEL_FONT_SCALE, LabelItem
from sar_viz.app.scene.meshes import mesh_for
from sar_viz.app.scene.nodes import NodeGroup, on_click_select, place
from sar_viz.app.scene.settings import SceneSettings, SceneSource
from sar_viz.app.scene.terrain import TerrainLayer
from sar_viz.config import Scenario
from sar_viz.kinds import profile
from sar_viz.record import StepRecord

FOOTPRINT_LIFT_M = 0.05
"""The footprint ring floats this far over the true ground (no z-fighting)."""
TARGET_LIFT_M = 0.1
"""The target ring floats this far over the terrain estimate."""


@dataclass(frozen=True, eq=False)
class RobotNodes:
    """The scene nodes of one robot."""

    frame: viser.FrameHandle
    """`/robots/<id>`: at the robot's position, turned to its heading."""
    body: viser.GlbHandle
    """`/robots/<id>/body`: the kind's mesh (a click selects the robot)."""
    label: viser.LabelHandle
    """`/robots/<id>/label`."""
    footprint: viser.LineSegmentsHandle
    """`/footprints/<id>`: the sensing footprint on the ground."""
    plan: viser.LineSegmentsHandle
    """`/plans/<id>`: the MPC's planned positions over the horizon."""
    target_ring: viser.LineSegmentsHandle
    """`/candidates/chosen/<id>`: a ring on the robot's current target."""
    rgb: tuple[int, int, int]
    """The robot's colour (footprint, plan, target ring, assignment line)."""
    label_height_m: float
    """The label's height over the robot's position [m]."""


class RobotsLayer:
    """Every robot's nodes, in the scenario's order. Made by `build`."""

    def __init__(self, nodes: NodeGroup, robots: dict[str, RobotNodes],
                 assignment_lines: viser.LineSegmentsHandle, terrain: TerrainLayer) -> None:
        self.nodes = nodes
        self.robots = robots
        """Each robot's nodes by id, in the scenario's order."""
        self.assignment_lines = assignment_lines
        """`/assignments`: segment i joins robot i (scenario order) to its target."""
        self.terrain = terrain
        """What the robots' marks stand on."""
        self._legend_marks: list[tuple[str, str]] | None = None

    @classmethod
    def build(cls, server: viser.ViserServer, scenario: Scenario, terrain: TerrainLayer,
              target_ring_radius_m: float,
              on_select: Callable[[str], None] | None) -> RobotsLayer:
        nodes = NodeGroup(server)
        sc = nodes.api
        headings = np.array([r.start[2] for r in scenario.robots], dtype=np.float64)
        rotations = vtf.SO3.from_z_radians(headings).wxyz if len(headings) else np.zeros((0, 4))
        robots: dict[str, RobotNodes] = {}
        for i, robot in enumerate(scenario.robots):
            rgb = colors.robot_rgb(i)
            x, y, _ = robot.start
            ground = float(terrain.ground_height(np.array([[x, y]]))[0])
            kind = profile(robot.kind)
            z0 = ground + kind.body_height_m(scenario)
            frame = nodes.add(sc.add_frame(f"/robots/{robot.id}", show_axes=False,
                                           position=(x, y, z0), wxyz=rotations[i]))
            body = nodes.add(sc.add_glb(f"/robots/{robot.id}/body",
                                        glb_data=glb_bytes(mesh_for(kind.mesh, scenario)),
                                        cast_shadow=False, receive_shadow=False))
            on_click_select(body, on_select, f"robot:{robot.id}")
            label = nodes.add(sc.add_label(
                f"/robots/{robot.id}/label", robot.id, position=(0.0, 0.0, kind.label_height_m),
                anchor="bottom-center", font_screen_scale=LABEL_FONT_SCALE))
            radius = kind.sensing(scenario).footprint_radius_m()
            footprint = nodes.add(sc.add_line_segments(
                f"/footprints/{robot.id}", circle_segments(radius), rgb, thickness=0.04,
                position=(x, y, ground + FOOTPRINT_LIFT_M)))
            n_plan = scenario.mpc.horizon + 1
            plan = nodes.add(sc.add_line_segments(
                f"/plans/{robot.id}", polyline_segments(np.tile([[x, y, z0]], (n_plan, 1))),
                rgb, thickness=0.06))
            target_ring = nodes.add(sc.add_line_segments(
                f"/candidates/chosen/{robot.id}", circle_segments(target_ring_radius_m, 32), rgb,
                thickness=0.1, position=(x, y, ground + TARGET_LIFT_M)))
            robots[robot.id] = RobotNodes(frame, body, label, footprint, plan, target_ring, rgb,
                                          kind.label_height_m)

        start_pts = np.array([[r.start[0], r.start[1], 0.0] for r in scenario.robots])
        segment_rgb = np.repeat(np.array([n.rgb for n in robots.values()], np.uint8)
                                .reshape(-1, 1, 3), 2, axis=1)
        assignment_lines = nodes.add(sc.add_line_segments(
            "/assignments", np.stack([start_pts, start_pts], 1), segment_rgb, thickness=0.03))
        return cls(nodes, robots, assignment_lines, terrain)

    def update(self, record: StepRecord, mission: SceneSource, settings: SceneSettings) -> None:
        """Move every robot's nodes to `record`'s state."""
        by_id = {r.id: r for r in record.robots}
        present = [(i, by_id[rid], nodes) for i, (rid, nodes) in enumerate(self.robots.items())
                   if rid in by_id]
        # the step's heights in one lookup per grid, not one per node (per-node lookups were
        # a third of the scene's cost on large_area's 12 robots)
        xy = np.array([r.position_m[:2] for _, r, _ in present], dtype=np.float64)
        grounds = self.terrain.ground_height(xy)
        targets = np.array([r.target_m for _, r, _ in present], dtype=np.float64).reshape(-1, 2)
        target_z = self.terrain.estimate_height(targets) + TARGET_LIFT_M
        # viser's rotation about +z, one call for the whole team (a call per robot was slow)
        headings = np.array([r.heading_rad for _, r, _ in present], dtype=np.float64)
        rotations = vtf.SO3.from_z_radians(headings).wxyz.tolist() if present else []
        assign = np.zeros((len(self.robots), 2, 3), np.float32)  # what viser sends
        for k, (i, robot, nodes) in enumerate(present):
            pos = np.asarray(robot.position_m, dtype=np.float64)
            w, qx, qy, qz = rotations[k]
            place(nodes.frame, pos, (w, qx, qy, qz))
            place(nodes.footprint, (pos[0], pos[1], float(grounds[k]) + FOOTPRINT_LIFT_M))
            plan = np.asarray(robot.plan_m, dtype=np.float64).reshape(-1, 3)
            if len(plan):
                nodes.plan.points = polyline_segments(plan)
            tx, ty, tz = float(targets[k, 0]), float(targets[k, 1]), float(target_z[k])
            place(nodes.target_ring, (tx, ty, tz))
            assign[i, 0] = pos
            assign[i, 1] = (tx, ty, tz)
        self.assignment_lines.points = assign

    def labels(self, record: StepRecord) -> list[LabelItem]:
        """The label of every robot in `record`, in the scenario's order."""
        by_id = {r.id: r for r in record.robots}
        return [LabelItem(nodes.label, (robot.position_m[0], robot.position_m[1],
                                        robot.position_m[2] + nodes.label_height_m), rid)
                for rid, nodes in self.robots.items() if (robot := by_id.get(rid)) is not None]

    def legend_key(self) -> list[tuple[str, tuple[int, int, int]]]:
        """(robot id, colour) of every robot."""
        return [(rid, nodes.rgb) for rid, nodes in self.robots.items()]

    def legend_marks(self, scenario: Scenario) -> list[tuple[str, str]]:
        """(mark, what it shows) of the marks drawn in each robot's colour (`legend.
        MARK_GLYPHS`), with the footprint radius of each kind on the team."""
        if self._legend_marks is not None:
            return self._legend_marks
        kinds = dict.fromkeys(r.kind for r in scenario.robots)
        radii = ", ".join(f"{kind} {profile(kind).sensing(scenario).footprint_radius_m():.1f} m"
                          for kind in kinds)
        self._legend_marks = [
            ("footprint", f"sensing footprint: the ground its range sensor sees ({radii})"),
            ("plan", f"MPC plan: its next {scenario.mpc.horizon} planned positions"),
            ("target", "its current target (when searching: the chosen candidate)"),
            ("assignment", "robot to its target"),
        ]
        return self._legend_marks

    def remove(self) -> None:
        self.nodes.remove()
