"""Frozen configuration dataclasses: everything a mission needs, validated once on load.

Defaults are SPEC.md's (the paper's Table I plus the values the paper leaves open). A scenario
file only overrides. `sar_viz.scenario` reads TOML into these; every other module receives them
already checked. Field names carry units (`_m`, `_s`, `_rad`, `_deg`, `_mps`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

RobotKind = Literal["biped", "quadrotor"]
ROBOT_KINDS: tuple[str, ...] = ("biped", "quadrotor")


@dataclass(frozen=True)
class MapConfig:
    size_m: tuple[float, float] = (20.0, 20.0)
    """Extent of the environment in x and y [m]; the map is [0, size_x] x [0, size_y]."""
    rescue_xy_m: tuple[float, float] = (19.0, 19.0)
    """Safe location R where subjects are delivered [m]."""


@dataclass(frozen=True)
class HillConfig:
    center_m: tuple[float, float]
    """Centre of a Gaussian hill [m]."""
    height_m: float
    """Peak height (negative for a depression) [m]."""
    width_m: float
    """Standard deviation of the Gaussian bump [m]."""


@dataclass(frozen=True)
class RidgeConfig:
    start_m: tuple[float, float]
    """One end of the ridge's spine [m]."""
    end_m: tuple[float, float]
    """Other end of the ridge's spine [m]."""
    height_m: float
    """Height of the ridge crest [m]."""
    width_m: float
    """Standard deviation of the ridge's cross-section [m]."""


@dataclass(frozen=True)
class TerrainConfig:
    """Ground-truth terrain: tilt + explicit hills/ridges + seeded random hills/ridges."""

    seed: int = 7
    """Seed of the procedural terrain (independent of the mission seed)."""
    base_m: float = 0.0
    """Constant elevation offset [m]."""
    tilt: tuple[float, float] = (0.02, 0.01)
    """Planar tilt: elevation gradient along x and y [m/m]."""
    hills: tuple[HillConfig, ...] = ()
    """Hills placed explicitly."""
    ridges: tuple[RidgeConfig, ...] = ()
    """Ridges placed explicitly."""
    n_random_hills: int = 8
    """Number of extra hills drawn from `seed`."""
    hill_height_m: tuple[float, float] = (-0.6, 1.0)
    """Range of random hill heights [m]."""
    hill_width_m: tuple[float, float] = (1.2, 3.0)
    """Range of random hill widths (Gaussian std) [m]."""
    n_random_ridges: int = 1
    """Number of extra ridges drawn from `seed`."""
    ridge_height_m: tuple[float, float] = (0.4, 0.8)
    """Range of random ridge heights [m]."""
    ridge_width_m: tuple[float, float] = (0.8, 1.5)
    """Range of random ridge widths [m]."""


@dataclass(frozen=True)
class RobotConfig:
    id: str
    """Unique robot id, e.g. `biped_0`."""
    kind: RobotKind
    """`biped` or `quadrotor`."""
    start: tuple[float, float, float]
    """Start pose (x [m], y [m], heading [rad])."""


@dataclass(frozen=True)
class SubjectConfig:
    id: str
    """Unique subject id, e.g. `S1`."""
    formula: str
    """Key into `formulas` naming this subject's scLTL specification."""
    position_m: tuple[float, float] | None = None
    """True position [m]; when absent it is drawn near belief point `near_belief`."""
    near_belief: int = 0
    """Index of the belief point near which the true position is drawn."""


@dataclass(frozen=True)
class BeliefPointConfig:
    position_m: tuple[float, float]
    """Centre of the initial belief [m]."""
    confidence_m: float
    """Confidence radius c [m] (SPEC: in [1, 3])."""


@dataclass(frozen=True)
class BeliefConfig:
    """Initial belief B and the belief GP (paper Sec. III-C, SPEC section 4)."""

    points: tuple[BeliefPointConfig, ...] = ()
    """Explicit belief points; if empty, `n_random_points` are drawn from the mission seed."""
    n_random_points: int = 4
    """Number of belief points drawn when `points` is empty."""
    confidence_range_m: tuple[float, float] = (1.0, 3.0)
    """Range of drawn confidence radii [m]."""
    samples_per_point: int = 20
    """l: training samples drawn per belief point."""
    subject_draw_std_m: float = 0.5
    """Std of a true subject position around its belief point when drawn [m]."""
    lengthscale_m: float = 2.0
    """Belief GP RBF lengthscale [m]."""
    signal_std: float = 1.0
    """Belief GP sigma_f."""
    noise_std: float = 0.1
    """Belief GP observation noise std."""
    cell_m: float = 0.5
    """Data are kept one per grid cell of this size (newest wins) to bound cost [m]."""


@dataclass(frozen=True)
class TerrainGPConfig:
    """Terrain GP prior (paper Sec. III-B, SPEC section 2)."""

    n_initial_samples: int = 40
    """Size of the initial terrain data set T (random positions)."""
    lengthscale_m: float = 1.75
    """RBF lengthscale [m]."""
    signal_std_m: float = 0.45
    """sigma_f [m]."""
    noise_std_m: float = 0.02
    """Observation noise std [m]."""
    cell_m: float = 0.5
    """Data are kept one per grid cell of this size [m] (which one: `cell_policy`). 0.5 m bounds
    n at 1600 on 20 x 20 m (about 3.5 cells per lengthscale); 0.25 m reaches n ~ 4800 in a 1000-step
    mission, where O(n^2) work per tick is too slow (sar_viz/benchmarks/gp.py)."""
    cell_policy: Literal["first", "newest"] = "first"
    """Which sample a cell keeps: the first (no GP downdates; the terrain is static) or the
    newest (replacing costs a rank update of the Cholesky factor)."""
    slope_grid: int = 81
    """Points per axis of the mean-only slope grid the auction's ellipse samples read."""
    fit_hyperparameters: bool = False
    """Fit lengthscale / sigma_f by marginal likelihood on the initial data."""
    display_grid: int = 100
    """Resolution of the grid products (mean, std, slope) per axis."""


@dataclass(frozen=True)
class SensingConfig:
    """Sensors (SPEC section 2). The ranges are SPEC's; the sample counts and the quadrotors'
    mapping-only terrain sensing were calibrated so that `paper_default` shows the paper's
    terrain-std reduction (about 45 % in 200 steps; README "Sensing calibration")."""

    biped_terrain_radius_m: float = 1.5
    """Footprint radius of a biped's elevation sensing [m]."""
    quad_terrain_radius_m: float = 3.0
    """Footprint radius of a quadrotor's elevation sensing [m]."""
    terrain_noise_std_m: float = 0.02
    """Elevation measurement noise std [m]."""
    biped_terrain_samples: int = 3
    """Elevation samples per step per biped."""
    quad_terrain_samples: int = 6
    """Elevation samples per step per quadrotor (while it maps, see `quad_terrain_tasks`)."""
    biped_terrain_every_steps: int = 1
    """A biped adds its elevation samples to the map every this many steps (keyframe rate)."""
    quad_terrain_every_steps: int = 1
    """A quadrotor adds its elevation samples to the map every this many steps."""
    quad_terrain_tasks: tuple[str, ...] = ("MAPPING",)
    """If not empty, a quadrotor maps terrain only while on one of these tasks (paper Sec. V-C:
    the MAPPING task); while searching its downward sensor looks for subjects."""
    biped_detect_radius_m: float = 1.0
    """A biped detects a subject within this distance [m]."""
    quad_detect_radius_m: float = 2.0
    """A quadrotor detects a subject within this distance [m]."""
    no_subject_samples: int = 6
    """"No subject" samples per step per robot over its detection footprint."""


@dataclass(frozen=True)
class BipedConfig:
    com_height_m: float = 1.02
    """z_h: constant CoM height of the LIP (Digit) [m]."""
    gravity_mps2: float = 9.81
    """g [m/s^2]."""
    v_max_mps: float = 0.4
    """Maximum sagittal velocity [m/s]."""
    v_min_mps: float = -0.1
    """Minimum sagittal velocity [m/s]."""
    foot_min_m: float = -0.1
    """Lower bound of foot placement u_f relative to the CoM [m]."""
    foot_max_m: float = 0.4
    """Upper bound of foot placement u_f [m]."""
    dtheta_max_deg: float = 15.0
    """Maximum heading change per step [deg]."""
    capture_radius_m: float = 1.0
    """Pick-up / delivery radius measured from the subject [m]."""

    @property
    def beta(self) -> float:
        """beta = sqrt(g / z_h) [1/s] (paper Eq. 1)."""
        return math.sqrt(self.gravity_mps2 / self.com_height_m)


@dataclass(frozen=True)
class QuadrotorConfig:
    """10-D near-hover quadrotor (FaSTrack, SPEC section 2)."""

    v_max_mps: float = 1.5
    """Maximum horizontal speed [m/s]."""
    d0: float = 10.0
    """Attitude stiffness."""
    d1: float = 8.0
    """Attitude damping."""
    n0: float = 10.0
    """Attitude input gain."""
    k_thrust: float = 0.91
    """kT: thrust gain."""
    gravity_mps2: float = 9.81
    """g [m/s^2]."""
    tilt_max_rad: float = 0.35
    """Bound on pitch/roll commands |a_x|, |a_y| [rad]."""
    cruise_altitude_m: float = 3.0
    """Cruise height above the terrain estimate [m]."""
    capture_radius_m: float = 0.5
    """Pick-up / delivery radius [m]."""
    plant_substeps: int = 40
    """Sub-steps per D when integrating the nonlinear plant."""


@dataclass(frozen=True)
class MPCConfig:
    horizon: int = 10
    """N: number of steps in the horizon."""
    step_s: float = 0.4
    """D: duration of one walking step and of one tick [s]."""
    d_lower_m: float = 0.9
    """d_l: lower bound on biped-pair distance [m]."""
    d_upper_m: float = 2.0
    """d_u: upper bound on biped-pair distance while carrying [m]."""
    eps_m: float = 0.2
    """epsilon: tolerance on the distance band [m]."""
    target_weight: float = 1.0
    """Weight of the squared distance-to-target cost."""
    input_weight: float = 0.1
    """Weight of the input regularization."""
    slope_weight: float = 10.0
    """Weight of the squared lateral slope of each biped step (paper Sec. VI)."""
    heading_weight: float = 0.2
    """Weight of facing the target, |target - position|^2 (1 - cos(heading error)) a step (not
    in the paper; see `sar_viz.mpc`)."""
    slope_cost: bool = True
    """Slope minimization on/off (the paper's ablation)."""
    window_half_m: float = 2.5
    """Half-width of the local terrain window passed to the MPC per biped [m]."""
    window_cells: int = 11
    """Grid points per axis of that local window."""
    max_iter: int = 30
    """IPOPT iteration cap per tick."""


@dataclass(frozen=True)
class KindWeights:
    w_b: float
    """Weight of the belief score S_b."""
    w_t: float
    """Weight of the traversability score S_t."""
    w_d: float
    """Weight of the time score S_d."""


@dataclass(frozen=True)
class AssignmentConfig:
    """Consensus-based auction (paper Sec. V-A)."""

    n_candidates: int = 100
    """T: candidate targets on a uniform grid."""
    n_ellipse_samples: int = 15
    """M: samples inside the robot-candidate ellipse."""
    ellipse_width_ratio: float = 0.5
    """Minor axis / major axis of the sampling ellipse."""
    alpha_b: float = 3.0
    """UCB weight of the belief std."""
    alpha_t: float = 1.0
    """Weight of the slope std in S_t."""
    biped: KindWeights = KindWeights(w_b=3.0, w_t=1.0, w_d=1.0)
    """Weights of bipeds."""
    quadrotor: KindWeights = KindWeights(w_b=3.0, w_t=0.0, w_d=0.5)
    """Weights of quadrotors."""
    conflict_resolution: bool = True
    """Consensus phase on/off (ablation)."""
    traversability: bool = True
    """Traversability score on/off (ablation)."""
    max_rounds: int = 20
    """Bound on consensus rounds."""
    reach_m: float = 0.5
    """A robot gets a new target when it comes this close to its target [m]."""
    retarget_every_steps: int = 10
    """...or every this many steps."""


@dataclass(frozen=True)
class TaskConfig:
    """A robot task (n_min, n_max, NAME, ROBOTS) (paper Def. IV.3)."""

    name: str
    """Task id, e.g. `RESCUE_QUAD`."""
    behaviour: Literal["search", "rescue", "mapping"]
    """What the robots assigned to it do."""
    n_min: int
    """Minimum number of robots."""
    n_max: int | None
    """Maximum number of robots; None means unbounded."""
    robots: tuple[RobotKind, ...]
    """Eligible robot kinds."""


def _default_tasks() -> tuple[TaskConfig, ...]:
    return (
        TaskConfig("SEARCH", "search", 1, None, ("biped", "quadrotor")),
        TaskConfig("RESCUE_QUAD", "rescue", 1, 1, ("quadrotor",)),
        TaskConfig("RESCUE_BIPED", "rescue", 2, 2, ("biped",)),
        TaskConfig("MAPPING", "mapping", 1, 1, ("quadrotor",)),
    )


def _default_observation_tasks() -> dict[str, tuple[str, ...]]:
    return {
        "found": ("SEARCH",),
        "rescued_quad": ("RESCUE_QUAD",),
        "rescued_biped": ("RESCUE_BIPED", "MAPPING"),
    }


@dataclass(frozen=True)
class WindZoneConfig:
    center_m: tuple[float, float]
    """Centre of a circular wind zone [m]."""
    radius_m: float
    """Radius [m]."""


@dataclass(frozen=True)
class EnvironmentConfig:
    wind_zones: tuple[WindZoneConfig, ...] = ()
    """Subjects inside a zone observe `wind` (O_E1)."""
    slope_limit: float = 0.6
    """|slope| of the terrain estimate above which a subject's area is untraversable (O_E2)."""
    untraversable_radius_m: float = 1.0
    """Radius around a subject inspected for O_E2 [m]."""


@dataclass(frozen=True)
class MissionConfig:
    max_steps: int = 1000
    """Step limit."""
    mapping_orbit_radius_m: float = 3.0
    """r: radius of the mapping quadrotor's orbit around the carrying bipeds [m]."""


DEFAULT_FORMULAS: dict[str, str] = {
    "S1": "F(found & ((!wind & X rescued_quad) | (wind & !untraversable & X rescued_biped)))",
    "S2": "F(found & !untraversable & X rescued_biped)",
}

ROBOT_OBSERVATIONS: tuple[str, ...] = ("found", "rescued_quad", "rescued_biped")
ENVIRONMENT_OBSERVATIONS: tuple[str, ...] = ("wind", "untraversable")


@dataclass(frozen=True)
class Scenario:
    name: str
    """Scenario name (file stem)."""
    description: str
    """One line shown by `sar-viz scenarios`."""
    robots: tuple[RobotConfig, ...]
    """The team."""
    subjects: tuple[SubjectConfig, ...]
    """Subjects to rescue."""
    seed: int = 0
    """Default mission seed."""
    source: str = "<defaults>"
    """File this scenario was read from."""
    map: MapConfig = MapConfig()
    terrain: TerrainConfig = TerrainConfig()
    belief: BeliefConfig = BeliefConfig()
    terrain_gp: TerrainGPConfig = TerrainGPConfig()
    sensing: SensingConfig = SensingConfig()
    biped: BipedConfig = BipedConfig()
    quadrotor: QuadrotorConfig = QuadrotorConfig()
    mpc: MPCConfig = MPCConfig()
    assignment: AssignmentConfig = AssignmentConfig()
    environment: EnvironmentConfig = EnvironmentConfig()
    mission: MissionConfig = MissionConfig()
    tasks: tuple[TaskConfig, ...] = field(default_factory=_default_tasks)
    """Robot tasks."""
    observation_tasks: dict[str, tuple[str, ...]] = field(
        default_factory=_default_observation_tasks
    )
    """Robot-centric observation -> names of the tasks it calls for."""
    formulas: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_FORMULAS))
    """Named scLTL formulas over the observations."""

    def robots_of(self, kind: str) -> tuple[RobotConfig, ...]:
        return tuple(r for r in self.robots if r.kind == kind)
