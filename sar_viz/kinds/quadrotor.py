"""The quadrotor row of the kind table: the 10-D near-hover model (FaSTrack, SPEC section 2)."""

from __future__ import annotations

import math

import numpy as np

from sar_viz.config import Scenario
from sar_viz.enums import RobotKind
from sar_viz.kinds import dynamics as models
from sar_viz.kinds.profile import FloatArray, KindProfile, KindSensing, TerrainGradient

HEADING_MIN_SPEED_MPS = 0.05
"""Below this horizontal speed a quadrotor's direction of travel is undefined: heading 0."""


def _sensing(s: Scenario) -> KindSensing:
    c = s.sensing
    return KindSensing(s.quadrotor.cruise_altitude_m, math.radians(c.quad_sensor_half_fov_deg),
                       True, c.quad_terrain_samples, c.quad_terrain_every_steps,
                       c.quad_terrain_tasks, c.quad_detect_radius_m)


def _initial_state(s: Scenario, start: tuple[float, float, float], ground_m: float) -> FloatArray:
    state = np.zeros(models.QUAD_NX)
    state[:3] = (start[0], start[1], ground_m + s.quadrotor.cruise_altitude_m)
    return state


def _plant_step(s: Scenario, state: FloatArray, u: FloatArray,
                terrain_gradient: TerrainGradient) -> FloatArray:
    """The nonlinear model integrated with fine sub-steps under the held input (it flies: the
    terrain does not enter)."""
    return np.asarray(models.quad_step_plant(state, u, s.quadrotor, s.mpc.step_s), dtype=float)


def _heading(state: FloatArray) -> float:
    vx, vy = float(state[3]), float(state[4])
    return math.atan2(vy, vx) if math.hypot(vx, vy) > HEADING_MIN_SPEED_MPS else 0.0


PROFILE = KindProfile(
    kind=RobotKind.QUADROTOR,
    state_dim=models.QUAD_NX,
    input_dim=models.QUAD_NU,
    walks_on_terrain=False,
    v_max_mps=lambda s: s.quadrotor.v_max_mps,
    capture_radius_m=lambda s: s.quadrotor.capture_radius_m,
    weights=lambda a: a.quadrotor,
    sensing=_sensing,
    initial_state=_initial_state,
    plant_step=_plant_step,
    heading_rad=_heading,
    body_height_m=lambda s: s.quadrotor.cruise_altitude_m,
    mesh="quadrotor",
    label_height_m=0.4,
    prepare=lambda s: models.prepare_quad_plant(s.quadrotor, s.mpc.step_s),
)
