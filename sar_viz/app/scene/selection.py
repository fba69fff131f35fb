"""The selection ring: `/selection/ring` on the ground under the clicked robot or subject."""

from __future__ import annotations

import numpy as np
import viser

from sar_viz.app.scene.geometry import circle_segments
from sar_viz.app.scene.nodes import NodeGroup, marker_size_m
from sar_viz.app.scene.settings import SceneSettings, SceneSource
from sar_viz.app.scene.terrain import TerrainLayer
from sar_viz.config import Scenario
from sar_viz.record import StepRecord

SELECTION_RGB = (255, 212, 59)
RING_LIFT_M = 0.08
"""The ring floats this far over the true ground."""


class SelectionLayer:
    """The ring that marks `SceneSettings.selected`. Made by `build`."""

    def __init__(self, nodes: NodeGroup, ring: viser.LineSegmentsHandle,
                 terrain: TerrainLayer) -> None:
        self.nodes = nodes
        self.ring = ring
        self.terrain = terrain

    @classmethod
    def build(cls, server: viser.ViserServer, scenario: Scenario,
              terrain: TerrainLayer) -> SelectionLayer:
        nodes = NodeGroup(server)
        ring = nodes.add(nodes.api.add_line_segments(
            "/selection/ring", circle_segments(marker_size_m(0.75, max(scenario.map.size_m))),
            SELECTION_RGB, thickness=0.12, visible=False))
        return cls(nodes, ring, terrain)

    def selected_position(self, record: StepRecord,
                          settings: SceneSettings) -> tuple[float, float, float] | None:
        """Ground point under the selected object, or None."""
        kind, _, oid = (settings.selected or "").partition(":")
        xy: tuple[float, float] | None = None
        if kind == "robot":
            robot = next((r for r in record.robots if r.id == oid), None)
            xy = None if robot is None else (robot.position_m[0], robot.position_m[1])
        elif kind == "subject":
            subject = next((s for s in record.subjects if s.id == oid), None)
            xy = None if subject is None else subject.position_m
        if xy is None:
            return None
        z = float(self.terrain.ground_height(np.array([xy]))[0])
        return (float(xy[0]), float(xy[1]), z + RING_LIFT_M)

    def update(self, record: StepRecord, mission: SceneSource, settings: SceneSettings) -> None:
        """Show the ring under the selected object (hide it when there is none)."""
        where = self.selected_position(record, settings)
        self.ring.visible = where is not None
        if where is not None:
            self.ring.position = where

    def remove(self) -> None:
        self.nodes.remove()
