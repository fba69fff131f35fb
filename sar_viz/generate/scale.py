"""The settings that grow with the area and the team, as large_area scaled paper_default.

- Candidate targets T: paper_default's 100 per 400 m^2 (a 2 m grid), at most the loader's 2500
  (large_area's 100 x 100 m has exactly 2500; a larger map gets a coarser grid).
- Initial terrain data: the paper's 40 samples per 400 m^2, at most the loader's 2000.
- The step limit: a search sweep of the whole area, then two crossings of the map (to the
  subject and back to R) per rescue a team does one after another, at the carriers' speed; at
  least the paper's 1000 steps, at most the loader's 20 000. A robot sweeps 2 x its detection
  radius x its step length a step (12 robots of large_area: ~16 m^2); the carriers are the
  biped pairs (a quadrotor where there are fewer than 2 bipeds), and a team does
  ceil(subjects / carrier teams) rescues in turn. paper_default: 74 + 2 x 2 x 177 -> 1000;
  large_area's map, team and subjects: 613 + 2 x 2 x 884 -> 4200 (large_area has 4000).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sar_viz.config import (
    MAX_CANDIDATES,
    MAX_INITIAL_SAMPLES,
    MAX_STEPS,
    BipedConfig,
    MPCConfig,
    QuadrotorConfig,
    SensingConfig,
)
from sar_viz.generate.options import GenerateOptions
from sar_viz.generate.terrain import REFERENCE_AREA_M2

__all__ = ["Scaled", "scaled_settings"]

CANDIDATES_PER_REFERENCE = 100
INITIAL_SAMPLES_PER_REFERENCE = 40
MIN_CANDIDATES = 25
MIN_INITIAL_SAMPLES = 20
"""A small map keeps a usable candidate grid and prior (`tiny`: 36 and 20 on 100 m^2)."""
MIN_STEPS = 1000
"""The paper's step limit (Table I's mission)."""
STEP_ROUNDING = 100


@dataclass(frozen=True)
class Scaled:
    n_candidates: int
    n_initial_samples: int
    max_steps: int
    search_steps: float
    crossing_steps: float
    rescues_in_turn: int


def scaled_settings(options: GenerateOptions) -> Scaled:
    """T, the initial data and the step limit for these options (module docstring)."""
    w, h = options.size_m
    area = w * h
    ratio = area / REFERENCE_AREA_M2
    biped, quad, sensing = BipedConfig(), QuadrotorConfig(), SensingConfig()
    step_s = MPCConfig().step_s
    biped_step_m = biped.v_max_mps * step_s
    quad_step_m = quad.v_max_mps * step_s
    sweep_m2 = (options.bipeds * 2 * sensing.biped_detect_radius_m * biped_step_m
                + options.quadrotors * 2 * sensing.quad_detect_radius_m * quad_step_m)
    search = area / sweep_m2
    diagonal = math.hypot(w, h)
    if options.bipeds >= 2:
        teams, crossing = options.bipeds // 2, diagonal / biped_step_m
    elif options.quadrotors >= 1:
        teams, crossing = options.quadrotors, diagonal / quad_step_m
    else:
        teams, crossing = 0, diagonal / biped_step_m
    in_turn = math.ceil(options.subjects / teams) if teams else 0
    steps = search + 2 * in_turn * crossing
    max_steps = min(MAX_STEPS, max(MIN_STEPS, STEP_ROUNDING * math.ceil(steps / STEP_ROUNDING)))
    return Scaled(
        n_candidates=min(MAX_CANDIDATES, max(MIN_CANDIDATES,
                                             round(CANDIDATES_PER_REFERENCE * ratio))),
        n_initial_samples=min(MAX_INITIAL_SAMPLES, max(MIN_INITIAL_SAMPLES,
                                                       round(INITIAL_SAMPLES_PER_REFERENCE
                                                             * ratio))),
        max_steps=max_steps, search_steps=search, crossing_steps=crossing,
        rescues_in_turn=in_turn)
