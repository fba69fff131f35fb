"""`generate_scenario(options) -> TOML text` and `generated_scenario(options) -> Scenario`.

The draws come from one `numpy.random.SeedSequence(options.seed)` split into independent
streams (the start corner, the terrain, the belief and subjects, the wind), so `--wind` adds
zones to the same map, team and subjects, and equal options give equal text. Nothing here
touches a file: `sar-viz generate` writes the text through `sar_viz.runs.files`.
"""

from __future__ import annotations

import numpy as np

from sar_viz.config import BeliefConfig, EnvironmentConfig, MapConfig, Scenario, WindZoneConfig
from sar_viz.generate.options import GenerateError, GenerateOptions
from sar_viz.generate.placement import NoRoom, StartKeepOut, TrueSlope, place_belief, place_wind
from sar_viz.generate.plan import ScenarioPlan
from sar_viz.generate.scale import scaled_settings
from sar_viz.generate.team import specification, team_layout
from sar_viz.generate.terrain import terrain_config
from sar_viz.generate.writer import scenario_text
from sar_viz.scenario import scenario_from_text
from sar_viz.simulator.world import ProceduralTerrain

__all__ = ["generate_scenario", "generated_scenario", "plan_scenario"]


def plan_scenario(options: GenerateOptions) -> ScenarioPlan:
    """Every value of the scenario, drawn from `options.seed`. Raises GenerateError naming
    `--size` when the map has no room for the subjects clear of the team's starts."""
    corner_seq, terrain_seq, belief_seq, wind_seq = np.random.SeedSequence(options.seed).spawn(4)
    corner_rng = np.random.default_rng(corner_seq)
    corner = (bool(corner_rng.integers(2)), bool(corner_rng.integers(2)))
    layout = team_layout(options, corner)
    belief_cfg, environment = BeliefConfig(), EnvironmentConfig()
    starts = np.array([r.start[:2] for r in layout.robots], dtype=float)
    try:
        keep_out = StartKeepOut(options.size_m, starts, belief_cfg.min_start_distance_m)
    except NoRoom:
        w, h = options.size_m
        raise GenerateError(
            "size_m", f"expected a map with room for the subjects: no point inside its 10 % "
            f"margins is belief.min_start_distance_m = {belief_cfg.min_start_distance_m:g} m from "
            f"every start of the {len(starts)} robots in its corner, got {w:g}x{h:g}") from None
    terrain = terrain_config(options.size_m, options.roughness, layout.start_centroid,
                             layout.rescue_xy_m, np.random.default_rng(terrain_seq))
    truth = ProceduralTerrain(terrain, MapConfig(size_m=options.size_m,
                                                 rescue_xy_m=layout.rescue_xy_m))
    belief = place_belief(options.subjects, keep_out, TrueSlope(truth), belief_cfg, environment,
                          np.random.default_rng(belief_seq))
    spec = specification(options.bipeds, options.quadrotors)
    formulas = tuple(spec.cycle[i % len(spec.cycle)] for i in range(options.subjects))
    zones: tuple[WindZoneConfig, ...] = ()
    covered: tuple[int, ...] = ()
    if options.wind:
        zones, covered = place_wind(belief.subject_xy,
                                    [f in spec.wind_formulas for f in formulas],
                                    options.size_m, np.random.default_rng(wind_seq))
    return ScenarioPlan(options=options, layout=layout, terrain=terrain, specification=spec,
                        belief=belief, subject_formulas=formulas, wind_zones=zones,
                        under_wind=covered, scaled=scaled_settings(options),
                        description=_description(options, formulas, covered))


def _description(options: GenerateOptions, formulas: tuple[str, ...],
                 covered: tuple[int, ...]) -> str:
    w, h = options.size_m
    counts = ", ".join(f"{formulas.count(name)} {name}" for name in dict.fromkeys(formulas))
    wind = f", wind over {len(covered)}" if covered else ""
    return (f"Generated {w:g}x{h:g} m, {options.bipeds} bipeds + {options.quadrotors} "
            f"quadrotors, {options.subjects} subjects ({counts}), roughness "
            f"{options.roughness:g}{wind}, seed {options.seed}")


def generate_scenario(options: GenerateOptions) -> str:
    """The TOML text of the scenario these options describe (a pure function: equal options,
    equal text). It loads with `sar_viz.scenario.scenario_from_text` and passes every check of
    `sar-viz check`."""
    return scenario_text(plan_scenario(options))


def generated_scenario(options: GenerateOptions, name: str | None = None) -> Scenario:
    """The checked `Scenario` of these options, made in memory (no file): the text of
    `generate_scenario` through the loader. `name` defaults to `options.default_name()`."""
    name = name or options.default_name()
    return scenario_from_text(generate_scenario(options), source=f"<generated {name}>",
                              default_name=name)
