"""The estimator role: what the team believes about the terrain and the subjects' whereabouts.

Two GP maps (paper Sec. III): the terrain map learns elevation from the range sensors' samples,
the belief map learns where subjects may be from the initial belief B and the "no subject"
reports. Nothing here sees the ground truth: only `Measurements` come in.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from sar_viz.config import BeliefPointConfig, Scenario
from sar_viz.estimator.belief_process import BeliefProcess, RemoteBeliefMap
from sar_viz.estimator.maps import BeliefMap, PriorElevation, TerrainMap
from sar_viz.geo.surface import load_map_surface
from sar_viz.messages import Measurements
from sar_viz.record import GridView, Metrics

METRICS_GRID = 40
"""Metrics (average belief / terrain std) are averaged over a 40 x 40 grid of cell centres each
step: the display grid (100 x 100) is only computed when a viewer asks for it."""

FloatArray = NDArray[np.float64]


def prior_elevation(scenario: Scenario) -> PriorElevation | None:
    """The terrain GP's prior elevation model: `terrain_gp.prior_raster` placed on the map (a
    public DEM: prior knowledge the team may use, unlike the true terrain), or None."""
    gp = scenario.terrain_gp
    if gp.prior_raster is None:
        return None
    cell = None if gp.prior_raster_cell_m is None else (gp.prior_raster_cell_m,) * 2
    return load_map_surface(gp.prior_raster, scenario.map, cell=cell,
                            origin=gp.prior_raster_origin, check_resolution=False)


class Estimator:
    """The terrain and belief maps of one mission."""

    def __init__(self, scenario: Scenario, initial_terrain: tuple[FloatArray, FloatArray],
                 belief_points: Sequence[BeliefPointConfig], rng: np.random.Generator,
                 belief_host: BeliefProcess | None = None) -> None:
        """`initial_terrain` is the a-priori data T (paper Sec. II), `belief_points` the initial
        belief B; `rng` draws the belief GP's training samples around B (paper Sec. III-C).
        With `belief_host`, a large map's belief lives in that helper process (the same
        results: `sar_viz.estimator.belief_process`; a small map's stays here).

        The scenario's three sections the estimator uses (`terrain_gp`, `belief`, `map`) are
        read here, once, and each map is handed its own: nothing below sees the `Scenario`."""
        map_cfg = scenario.map
        self.terrain_map = TerrainMap(scenario.terrain_gp, map_cfg,
                                      prior=prior_elevation(scenario))
        self.terrain_map.initialize(*initial_terrain)
        self.belief_map: BeliefMap | RemoteBeliefMap
        if belief_host is not None:
            self.belief_map = belief_host.belief_map(scenario.belief, map_cfg, belief_points, rng)
        else:
            self.belief_map = BeliefMap(scenario.belief, map_cfg, belief_points, rng)
        sx, sy = map_cfg.size_m
        self._metrics_xs = (np.arange(METRICS_GRID) + 0.5) * sx / METRICS_GRID
        self._metrics_ys = (np.arange(METRICS_GRID) + 0.5) * sy / METRICS_GRID

    def update(self, y: Measurements) -> bool:
        """Add one step's measurements; True when the terrain estimate changed."""
        version = self.terrain_map.version
        # the belief first: a belief map in a helper process learns while this one learns the
        # terrain (the two maps are independent: the order changes no result)
        self.belief_map.add_no_subject(y.clear_xy)
        self.terrain_map.add_samples(y.terrain_xy, y.terrain_z)
        return self.terrain_map.version != version

    def metrics(self) -> Metrics:
        """Map-wide averages over a fixed grid of cell centres (the paper's Fig. 5a, d)."""
        return Metrics(
            avg_belief=self.belief_map.average_mean(self._metrics_xs, self._metrics_ys),
            avg_terrain_std=self.terrain_map.average_std(self._metrics_xs, self._metrics_ys),
            n_terrain_points=self.terrain_map.n,
            n_belief_points=self.belief_map.n,
        )

    def terrain_grid(self) -> GridView:
        g = self.terrain_map.grid()
        return GridView(g.xs, g.ys, {"mean": g.mean, "std": g.std, "slope": g.slope_mag},
                        self.terrain_map.version)

    def belief_grid(self) -> GridView:
        g = self.belief_map.grid()
        return GridView(g.xs, g.ys, {"mean": g.mean, "std": g.std}, self.belief_map.version)
