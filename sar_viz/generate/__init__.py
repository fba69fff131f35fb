"""Procedural scenarios (`sar-viz generate`): a map, team, terrain, subjects and wind drawn from
a seed, written as a scenario file that `sar-viz check` passes.

`generate_scenario(GenerateOptions(...))` is the file's text, `generated_scenario(...)` the
checked `Scenario` made in memory (a benchmark suite's generated entries). The modules, in the
order a scenario is made: `options` (what is asked, checked), `team` (starts, R, the formulas
the team can staff), `terrain` (the ground truth, scaled), `placement` (belief points, subjects,
wind zones), `scale` (the settings that grow with the area), `plan`, `writer` (the TOML text),
`generator` (the entry points). docs/scenarios.md ("Generated scenarios") has the choices.
"""

from sar_viz.generate.generator import generate_scenario, generated_scenario, plan_scenario
from sar_viz.generate.options import (
    DEFAULT_ROUGHNESS,
    MAX_ROUGHNESS,
    MIN_SIDE_M,
    GenerateError,
    GenerateOptions,
    options_from_flags,
    options_from_table,
    parse_size,
)

__all__ = [
    "DEFAULT_ROUGHNESS",
    "MAX_ROUGHNESS",
    "MIN_SIDE_M",
    "GenerateError",
    "GenerateOptions",
    "generate_scenario",
    "generated_scenario",
    "options_from_flags",
    "options_from_table",
    "parse_size",
    "plan_scenario",
]
