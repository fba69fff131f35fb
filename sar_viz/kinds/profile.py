"""What a robot kind is, as the mission core sees it: one `KindProfile` per kind.

Everything that differs between bipeds and quadrotors outside the MPC's NLP is a field here, so
the roles (simulator, planner, supervisor) and the viewers ask the profile instead of branching
on the kind's name. The rows live in one module per kind (`biped.py`, `quadrotor.py`) and the
table in `sar_viz.kinds`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sar_viz.config import AssignmentConfig, KindWeights, Scenario
from sar_viz.enums import RobotKind

FloatArray = NDArray[np.float64]
TerrainGradient = Callable[[FloatArray], FloatArray]
"""Exact gradient of the TRUE terrain at points (k, 2) -> (k, 2): only the simulator has one."""


@dataclass(frozen=True)
class KindSensing:
    """A kind's sensors, read from the scenario's `[sensing]` section (SPEC section 2).

    The range sensor looks down in a cone: it sees a disk of the ground of radius
    height * tan(half angle) (docs/fidelity.md)."""

    sensor_height_m: float
    """Height of the range sensor above the ground: fixed (biped), or nominal (a quadrotor
    at its cruise altitude; its footprint follows its actual height) [m]."""
    half_fov_rad: float
    """Half-angle of the downward sensing cone [rad]."""
    height_follows_state: bool
    """The footprint follows the robot's actual height above the ground (it flies)."""
    terrain_samples: int
    """Elevation samples per sensing step."""
    terrain_every_steps: int
    """Elevation samples are added every this many steps (keyframes)."""
    terrain_tasks: tuple[str, ...]
    """If not empty, elevation is sensed only while on one of these tasks."""
    detect_radius_m: float
    """A subject within this distance is detected [m]."""

    def footprint_radius_m(self, height_above_ground_m: float | None = None) -> float:
        """Radius of the ground disk the range sensor sees [m]; at the nominal height unless
        the kind's footprint follows its actual height and one is given."""
        h = self.sensor_height_m
        if self.height_follows_state and height_above_ground_m is not None:
            h = height_above_ground_m
        return max(float(h), 0.0) * math.tan(self.half_fov_rad)


@dataclass(frozen=True)
class KindProfile:
    """One robot kind: dynamics, sensing, limits, score weights and looks, keyed by `kind`."""

    kind: RobotKind
    state_dim: int
    """Length of the state vector (biped 5, quadrotor 10; see `sar_viz.kinds.dynamics`)."""
    input_dim: int
    """Length of the input vector."""
    walks_on_terrain: bool
    """Its steps follow the ground: the MPC gets a slope window and the lateral slope under it
    is measured (paper Sec. VI, Fig. 5b)."""
    v_max_mps: Callable[[Scenario], float]
    """Top speed (the time score's v_max, paper Sec. V-A) [m/s]."""
    capture_radius_m: Callable[[Scenario], float]
    """Pick-up / delivery radius [m] (SPEC section 2)."""
    weights: Callable[[AssignmentConfig], KindWeights]
    """The kind's score weights w_b, w_t, w_d (paper Table I)."""
    sensing: Callable[[Scenario], KindSensing]
    initial_state: Callable[[Scenario, tuple[float, float, float], float], FloatArray]
    """(scenario, start (x, y, heading), true ground height there) -> state."""
    plant_step: Callable[[Scenario, FloatArray, FloatArray, TerrainGradient], FloatArray]
    """(scenario, state, input, true terrain gradient) -> next state: the simulated robot."""
    heading_rad: Callable[[FloatArray], float]
    """Heading (or direction of travel) of a state [rad]."""
    body_height_m: Callable[[Scenario], float]
    """Height of the state's position above the ground at rest [m] (CoM / cruise altitude)."""
    mesh: str
    """Name of the viewer's mesh for this kind (`sar_viz.app.scene.meshes`)."""
    label_height_m: float
    """Height of a viewer's label above the robot's position [m]."""
    prepare: Callable[[Scenario], None] = lambda scenario: None
    """One-off work a simulator does for this kind when it is built rather than in the first
    step (the quadrotor's plant function is traced here: 85 ms, once per process)."""
