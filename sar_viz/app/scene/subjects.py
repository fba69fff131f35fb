"""The subjects layer: a sphere per subject, coloured by its status, and its label.

Nodes of subject `<id>`: `/subjects/<id>` (clickable) with `/subjects/<id>/label`. A carried
subject rides above its carriers at robot scale (`CARRIED_RADIUS_M`: the map-sized marker of a
100 m map would dwarf the robots carrying it); the others lie on the true ground, as markers
that grow with the map (`nodes.marker_size_m`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from sar_viz.app.scene import colors
from sar_viz.app.scene.labels import LABEL_FONT_SCALE, LabelItem
from sar_viz.app.scene.nodes import NodeGroup, marker_size_m, on_click_select, place
from sar_viz.app.scene.settings import SceneSettings, SceneSource
from sar_viz.app.scene.terrain import TerrainLayer
from sar_viz.config import Scenario
from sar_viz.record import StepRecord

CARRIED_LIFT_M = 1.2
"""A carried subject is drawn this far above the ground under it."""
CARRIED_RADIUS_M = 0.3
"""Radius of a carried subject's sphere at most [m]: smaller than its carriers (a biped stands
about 1 m tall), on any map size."""
LABEL_LIFT_M = 0.45
"""A subject's label sits this far over its sphere's centre."""
UNKNOWN_STATUS_RGB = (255, 0, 255)
"""Colour of a status `colors.STATUS_RGB` does not know (stands out on purpose)."""


@dataclass(frozen=True, eq=False)
class SubjectNodes:
    """The scene nodes of one subject."""

    sphere: viser.IcosphereHandle
    """`/subjects/<id>`: coloured by status (a click selects the subject)."""
    label: viser.LabelHandle
    """`/subjects/<id>/label`: id and status."""


class SubjectsLayer:
    """Every subject's nodes. Made by `build`."""

    def __init__(self, nodes: NodeGroup, subjects: dict[str, SubjectNodes],
                 terrain: TerrainLayer, map_scale_m: float) -> None:
        self.nodes = nodes
        self.subjects = subjects
        """Each subject's nodes by id, in the scenario's order."""
        self.terrain = terrain
        self.radius_m = marker_size_m(0.3, map_scale_m)
        """The spheres' radius (an uncarried subject's centre is this far above ground)."""
        self.carried_radius_m = min(self.radius_m, CARRIED_RADIUS_M)
        """A carried subject's sphere radius."""
        self.radius_shown: dict[str, float] = {sid: self.radius_m for sid in subjects}
        """The radius each sphere was last sent with."""
        self.label_xyz: dict[str, tuple[float, float, float]] = {}
        """Where each subject's label is anchored now [m] (over its sphere)."""

    @classmethod
    def build(cls, server: viser.ViserServer, scenario: Scenario, terrain: TerrainLayer,
              on_select: Callable[[str], None] | None) -> SubjectsLayer:
        nodes = NodeGroup(server)
        size_x, size_y = scenario.map.size_m
        map_scale_m = max(size_x, size_y)
        subjects: dict[str, SubjectNodes] = {}
        for subject in scenario.subjects:
            xy = subject.position_m or (size_x / 2.0, size_y / 2.0)
            sphere = nodes.add(nodes.api.add_icosphere(
                f"/subjects/{subject.id}", radius=marker_size_m(0.3, map_scale_m),
                color=colors.STATUS_RGB["unknown"], position=(xy[0], xy[1], 0.3)))
            on_click_select(sphere, on_select, f"subject:{subject.id}")
            label = nodes.add(nodes.api.add_label(
                f"/subjects/{subject.id}/label", f"{subject.id} unknown",
                position=(0.0, 0.0, LABEL_LIFT_M), anchor="bottom-center",
                font_screen_scale=LABEL_FONT_SCALE))
            subjects[subject.id] = SubjectNodes(sphere, label)
        return cls(nodes, subjects, terrain, map_scale_m)

    def update(self, record: StepRecord, mission: SceneSource, settings: SceneSettings) -> None:
        """Move and colour every subject as in `record`."""
        present = [(s, self.subjects[s.id]) for s in record.subjects if s.id in self.subjects]
        grounds = self.terrain.ground_height(
            np.array([s.position_m for s, _ in present], dtype=np.float64))
        for j, (subject, nodes) in enumerate(present):
            x, y = subject.position_m
            carried = subject.status == "carried"
            z = float(grounds[j]) + (CARRIED_LIFT_M if carried else self.radius_m)
            place(nodes.sphere, (x, y, z))
            radius = self.carried_radius_m if carried else self.radius_m
            if self.radius_shown.get(subject.id) != radius:
                nodes.sphere.radius = radius
                self.radius_shown[subject.id] = radius
            nodes.sphere.color = colors.STATUS_RGB.get(subject.status, UNKNOWN_STATUS_RGB)
            self.label_xyz[subject.id] = (x, y, z + LABEL_LIFT_M)

    def labels(self, record: StepRecord) -> list[LabelItem]:
        """The label of every subject in `record`, in the record's order."""
        return [LabelItem(self.subjects[s.id].label,
                          self.label_xyz.get(s.id, (*s.position_m, LABEL_LIFT_M)),
                          f"{s.id} {s.status}")
                for s in record.subjects if s.id in self.subjects]

    def remove(self) -> None:
        self.nodes.remove()
