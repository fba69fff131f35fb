"""The zones layer: the safe location R and the wind zones (fixed for a mission).

Nodes: `/rescue/ring`, `/rescue/pole`, `/rescue/label` at R (where rescued subjects are
delivered, paper Sec. VI); `/wind/zone_<k>` with `/wind/zone_<k>/label` for each wind zone
(O_E1: wind at a subject rules out its rescue by the quadrotor, paper Sec. VII-A).
"""

from __future__ import annotations

import numpy as np
import viser

from sar_viz.app.scene.geometry import circle_segments
from sar_viz.app.scene.labels import LABEL_FONT_SCALE, LabelItem
from sar_viz.app.scene.nodes import NodeGroup, marker_size_m
from sar_viz.app.scene.terrain import TerrainLayer
from sar_viz.config import Scenario

RESCUE_RGB = (40, 200, 80)
WIND_RGB = (90, 170, 255)
RESCUE_LABEL_M = 2.1
"""R's label sits this far over the ground (above its pole)."""
WIND_LABEL_M = 0.5
"""A wind zone's label sits this far over its ring."""


class ZonesLayer:
    """R and the wind zones, and their labels. Made by `build`; nothing moves per tick."""

    def __init__(self, nodes: NodeGroup, rescue_xyz: tuple[float, float, float],
                 rescue_label: viser.LabelHandle,
                 wind_labels: list[tuple[tuple[float, float, float], viser.LabelHandle]]
                 ) -> None:
        self.nodes = nodes
        self.rescue_xy = rescue_xyz[:2]
        """R [m]."""
        self.rescue_label_xyz = rescue_xyz
        """Where R's label is anchored [m]."""
        self.rescue_label = rescue_label
        self.wind_labels = wind_labels
        """(label anchor [m], label) of each wind zone."""

    @classmethod
    def build(cls, server: viser.ViserServer, scenario: Scenario,
              terrain: TerrainLayer) -> ZonesLayer:
        nodes = NodeGroup(server)
        sc = nodes.api
        map_scale_m = max(scenario.map.size_m)
        rx, ry = scenario.map.rescue_xy_m
        rz = float(terrain.ground_height(np.array([[rx, ry]]))[0])
        nodes.add(sc.add_line_segments("/rescue/ring",
                                       circle_segments(marker_size_m(1.0, map_scale_m)),
                                       RESCUE_RGB, thickness=0.08, position=(rx, ry, rz + 0.05)))
        nodes.add(sc.add_line_segments("/rescue/pole", np.array([[[0, 0, 0], [0, 0, 2.0]]]),
                                       RESCUE_RGB, thickness=0.06, position=(rx, ry, rz)))
        rescue_label = nodes.add(sc.add_label(
            "/rescue/label", "R (safe)", position=(rx, ry, rz + RESCUE_LABEL_M),
            anchor="bottom-center", font_screen_scale=LABEL_FONT_SCALE))
        wind_labels: list[tuple[tuple[float, float, float], viser.LabelHandle]] = []
        for k, zone in enumerate(scenario.environment.wind_zones):
            cx, cy = zone.center_m
            cz = float(terrain.ground_height(np.array([[cx, cy]]))[0])
            nodes.add(sc.add_line_segments(f"/wind/zone_{k}", circle_segments(zone.radius_m),
                                           WIND_RGB, thickness=0.06,
                                           position=(cx, cy, cz + 0.1)))
            wind_labels.append(((cx, cy, cz + 0.1 + WIND_LABEL_M), nodes.add(sc.add_label(
                f"/wind/zone_{k}/label", "wind (O_E1)", position=(0.0, 0.0, WIND_LABEL_M),
                anchor="bottom-center", font_screen_scale=LABEL_FONT_SCALE))))
        return cls(nodes, (rx, ry, rz + RESCUE_LABEL_M), rescue_label, wind_labels)

    def labels(self) -> list[LabelItem]:
        """R's label, then each wind zone's."""
        return ([LabelItem(self.rescue_label, self.rescue_label_xyz, "R (safe)")]
                + [LabelItem(label, xyz, "wind (O_E1)") for xyz, label in self.wind_labels])

    def remove(self) -> None:
        self.nodes.remove()
