"""The candidates layer: the candidate targets as pucks sized and coloured by one robot's scores.

All candidates are one batched mesh (one draw call), `/candidates/scores`, standing on the
terrain estimate. Whose scores it shows is `SceneSettings.score_robot`, or else the first
searching robot that has scores (the auction's S_total = w_b S_b + w_t S_t + w_d S_d, paper
Sec. VI-A).
"""

from __future__ import annotations

import math

import numpy as np
import viser

from sar_viz.app.scene import colors
from sar_viz.app.scene.geometry import SCORE_LOW_PERCENTILE, puck_mesh, score_range
from sar_viz.app.scene.legend import LAYER_UNITS, ColourBar
from sar_viz.app.scene.nodes import NodeGroup
from sar_viz.app.scene.settings import SceneSettings, SceneSource
from sar_viz.app.scene.terrain import TerrainLayer
from sar_viz.config import Scenario
from sar_viz.record import StepRecord

CANDIDATE_LIFT_M = 0.05
"""Candidate pucks sit this far above the terrain estimate (no z-fighting with the mesh)."""
UNSCORED_GREY = 150
"""Grey level of the pucks while no robot has scores."""


def puck_scales(score: np.ndarray | None, n: int, radius_m: float,
                height_m: float) -> np.ndarray:
    """(n, 3) scales of the n pucks: the radius grows with the score over `score_range`
    (the smallest at 0.3 of `radius_m`), the height is fixed."""
    if score is None or len(score) != n:
        t = np.zeros(n)
    else:
        lo, hi = score_range(score)
        t = np.clip((np.asarray(score, float) - lo) / (hi - lo if hi - lo > 1e-12 else 1.0),
                    0.0, 1.0)
        t = np.where(np.isfinite(t), t, 0.0)
    r = radius_m * (0.3 + 0.7 * t ** 1.5)
    return np.stack([r, r, np.full(n, height_m)], 1)


def standing_positions(xy: np.ndarray, terrain: TerrainLayer) -> np.ndarray:
    """(n, 3) positions of pucks at xy (n, 2) on the terrain estimate."""
    z = terrain.estimate_height(xy) + CANDIDATE_LIFT_M
    return np.concatenate([xy, z[:, None]], 1)


class CandidatesLayer:
    """The candidate pucks and the scores they show. Made by `build`."""

    def __init__(self, nodes: NodeGroup, scenario: Scenario, xy: np.ndarray,
                 marks: viser.BatchedMeshHandle, spacing_m: float, puck_radius_m: float,
                 puck_height_m: float) -> None:
        self.nodes = nodes
        self.scenario = scenario
        self.xy = xy
        """The candidates (T, 2) [m] (fixed for the mission)."""
        self.marks = marks
        self.spacing_m = spacing_m
        """Mean distance between neighbouring candidates [m]."""
        self.puck_radius_m = puck_radius_m
        """Radius of the best-scored candidate's puck."""
        self.puck_height_m = puck_height_m
        self.scores_shown: tuple[str | None, np.ndarray | None] = (None, None)
        """(robot, scores) the pucks show now (None: no scores)."""

    @classmethod
    def build(cls, server: viser.ViserServer, mission: SceneSource,
              terrain: TerrainLayer) -> CandidatesLayer:
        nodes = NodeGroup(server)
        scenario = mission.scenario
        size_x, size_y = scenario.map.size_m
        xy = np.asarray(mission.candidates(), dtype=np.float64).reshape(-1, 2)
        n = len(xy)
        spacing = math.sqrt(size_x * size_y / max(n, 1))
        radius = 0.2 * spacing
        height = 0.04 * max(size_x, size_y) / 20.0 + 0.04
        pv, pf = puck_mesh()
        marks = nodes.add(nodes.api.add_batched_meshes_simple(
            "/candidates/scores", pv, pf,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (max(n, 1), 1)),
            batched_positions=standing_positions(xy, terrain) if n else np.zeros((1, 3)),
            batched_scales=puck_scales(None, n, radius, height) if n else np.zeros((1, 3)),
            batched_colors=np.full((max(n, 1), 3), UNSCORED_GREY, np.uint8),
            cast_shadow=False, receive_shadow=False, lod="off", material="toon3",
            visible=n > 0))
        return cls(nodes, scenario, xy, marks, spacing, radius, height)

    @property
    def ring_radius_m(self) -> float:
        """Radius of the ring that marks a robot's target: under half the candidates' spacing
        (neighbouring targets' rings do not touch), at least 0.4 m."""
        return max(0.42 * self.spacing_m, 0.4)

    def stand_on(self, terrain: TerrainLayer) -> None:
        """Move the pucks onto the (changed) terrain estimate."""
        self.marks.batched_positions = standing_positions(self.xy, terrain)

    def score_robot(self, record: StepRecord, scores: dict[str, np.ndarray],
                    settings: SceneSettings) -> str | None:
        """The chosen robot, or (auto) the first searching robot that has scores."""
        order = [r.id for r in self.scenario.robots]
        wanted = settings.score_robot
        if wanted in order:
            return wanted
        searching = {r.id for r in record.robots if r.task == "SEARCH"}
        return next((rid for rid in order if rid in scores and rid in searching),
                    next((rid for rid in order if rid in scores), order[0] if order else None))

    def update(self, record: StepRecord, mission: SceneSource, settings: SceneSettings) -> None:
        """Size and colour the pucks by the score robot's scores (only when they changed)."""
        n = len(self.xy)
        if not n:
            return
        scores = mission.candidate_scores()
        rid = self.score_robot(record, scores, settings)
        score = scores.get(rid) if rid is not None else None
        if score is not None and len(score) != n:
            score = None
        shown_rid, shown = self.scores_shown
        if shown_rid == rid and ((shown is None and score is None) or (
                shown is not None and score is not None and np.array_equal(shown, score))):
            return
        self.scores_shown = (rid, None if score is None else np.array(score, dtype=float))
        self.marks.batched_scales = puck_scales(score, n, self.puck_radius_m, self.puck_height_m)
        if score is None:
            self.marks.batched_colors = np.full((n, 3), UNSCORED_GREY, np.uint8)
        else:
            self.marks.batched_colors = colors.ramp(np.asarray(score, float), colors.ICE,
                                                    *score_range(score))

    def legend_bar(self) -> ColourBar:
        """The colour bar of the scores shown (or of none yet)."""
        rid, score = self.scores_shown
        if score is not None and len(score):
            s_lo, s_hi = score_range(score)
            d_lo, _ = colors.data_range(score)
            low = (f"; lowest {d_lo:.3g} (the bottom {SCORE_LOW_PERCENTILE:g} % share the "
                   "darkest colour)" if d_lo < s_lo else "")
            return ColourBar("candidate_scores", f"Candidate scores of {rid}",
                             LAYER_UNITS["scores"], colors.ICE, s_lo, s_hi,
                             note="colour and size of the candidate pucks; ring: each "
                                  f"robot's target{low}")
        return ColourBar("candidate_scores", "Candidate scores", LAYER_UNITS["scores"],
                         colors.ICE, 0.0, 1.0, note=f"no scores for {rid or 'any robot'} yet")

    def remove(self) -> None:
        self.nodes.remove()
