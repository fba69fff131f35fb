"""Frozen configuration dataclasses: everything a mission needs, validated once on load.

Defaults are SPEC.md's (the paper's Table I plus the values the paper leaves open). A scenario
file only overrides. `sar_viz.scenario` reads TOML into these; every other module receives them
already checked. Field names carry units (`_m`, `_s`, `_rad`, `_deg`, `_mps`).

Each field's constraint is written beside it, as dataclass field metadata made by the small
helpers below (`positive`, `in_range`, `int_range`, `each_in`, `span`, `count`, `text`, ...):
`field(default=10, metadata=int_range(1, MAX_HORIZON))`. The loader reads the rule from the
field (`rule_of`) and checks every value against it; rules that relate several fields (a
position inside the map, d_l <= d_u, a lengthscale against the cell size) are the loader's
semantic checks. tests/test_scenario.py fails if a field that is not a switch, a choice or a
nested table has no rule, so a new field cannot silently lack one.

Upper bounds on values whose cost grows with them (the MAX_* constants) were chosen from what
still runs near real time (one tick per D = 0.4 s), measured with
`OPENBLAS_NUM_THREADS=1 python -m sar_viz.benchmarks.bounds` (docs/scenarios.md), and
admit the large scenarios the project plans (100 x 100 m to 200 x 200 m, 24 robots).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import Field, dataclass, field
from types import MappingProxyType
from typing import Any, Literal

RobotKind = Literal["biped", "quadrotor"]
ROBOT_KINDS: tuple[str, ...] = ("biped", "quadrotor")

# --------------------------------------------------------------------------------------------
# Bounds. Cost bounds first: each says what grows with the value and what was measured
# (2 shared cores, current whole-team MPC and global GPs; `python -m sar_viz.benchmarks.bounds`).
# --------------------------------------------------------------------------------------------

MAX_MAP_SIDE_M = 500.0
"""Map side. 200 x 200 m scenarios with room to spare. The data the GPs may hold grow with the
area (one sample per 0.5 m cell: 10^6 cells at 500 m), and so does the time robots need to
cover it; 1e308 overflowed the first distance computed."""
MIN_MAP_SIDE_M = 1.0
"""Smallest map side (a non-cost bound): the grids, cells and ellipses divide by it."""
MAX_COORD_M = 10.0 * MAX_MAP_SIDE_M
"""Coordinates that may lie outside the map (hill centres, ridge ends, robot starts before the
map check): far enough for any hill whose flank reaches the map, small enough that squares
and exponentials of distances stay finite."""
MAX_CRS_CHARS = 200
"""A CRS as text: an authority code (`EPSG:32616`) or a short PROJ string; WKT belongs in a
file, not a scenario key."""
MAX_EASTING_M = 1.0e8
"""Eastings and northings of a projected CRS (a UTM northing is below 1e7 m; false eastings and
northings of national grids stay well inside)."""
MAX_ROBOTS = 24
"""Team size: the largest team planned. The team MPC is one NLP over every robot and its solve
grows faster than the team: 24 robots (12 + 12, 200 x 200 m) tick at 0.55 to 1.3 s p50 (MPC
0.47 to 1.2 s), 32 at 2.2 s p50 and 18 s p99; 200 froze the tick. (A block-wise MPC would let
this bound rise.)"""
MAX_SUBJECTS = 24
"""Subjects: one automaton, allocation search and detection test each per tick (cheap), but
each calls for a rescue team: more subjects than the largest team only wait."""
MAX_HILLS = 1000
"""Explicit hills, and separately random hills. Every true-terrain evaluation (sensing, the
initial data, the GUI's wireframe of the ground truth) costs one exponential per hill and
point; paper_default's density over 200 x 200 m is 500 hills."""
MAX_RIDGES = 250
"""Explicit ridges, and separately random ridges (a ridge costs a segment projection per point,
about four hills)."""
MAX_BELIEF_POINTS = 64
"""Initial belief points (explicit or random): two per subject at the largest team."""
MAX_SAMPLES_PER_POINT = 100
"""l, belief training samples per point: 64 x 100 = 6400 initial belief data (cell-bounded)."""
MAX_INITIAL_SAMPLES = 2000
"""Initial terrain data T. Must admit 1000 (100 x 100 m at the paper's density of 40 per
400 m^2). The GP factorization is O(n^3) once and every later addition O(n^2): at n = 2000 it
builds in ~1 s; at n = 5000 it built in 7.6 s and adding one step's 40 samples took 1.3 s."""
MAX_DISPLAY_GRID = 256
"""Display grid points per axis: the terrain and belief meshes every browser receives (65 536
vertices, ~0.8 MB a refresh at 256) and their GP products, O(n nx ny) a refresh."""
MAX_SLOPE_GRID = 201
"""Slope grid points per axis, rebuilt once per terrain version for the auction: at n = 1600
data, 81 -> 41 ms, 201 -> 123 ms, 401 -> 367 ms (a tick is 400 ms)."""
MAX_WINDOW_CELLS = 41
"""Grid points per axis of an MPC terrain window: k^2 gradient evaluations per biped per tick
(41 x 41 measured at the same tick time as 11 x 11 on paper_default; the window polynomial's
degree stays 8)."""
MAX_HORIZON = 30
"""N. MPC solve time grows with it: paper_default ticks at 36-39 ms p50 (N = 10), 69-162 ms
(30; two runs on the shared machine) and 640 ms (50, IPOPT needs many more iterations);
100000 never finished building."""
MAX_CANDIDATES = 2500
"""T. The auction scores robots x T x M ellipse samples and the consensus compares T x T target
pairs per conflict: 2500 is what the 100 x 100 m scenario needs (2 m spacing) and already takes
~0.25 s per assignment with 12 robots (the first, all-conflicting one seconds); 1e8 froze."""
MAX_ELLIPSE_SAMPLES = 100
"""M. Slope lookups robots x T x M per assignment (paper: 15)."""
MAX_ROUNDS = 100
"""Consensus rounds per assignment; each resolves one conflicting pair at O(T^2) cost."""
MAX_IPOPT_ITER = 200
"""IPOPT iterations per tick. A hard tick costs up to this many iterations (~1-10 ms each,
2 to 24 robots) before the fallback plan takes over."""
MAX_PLANT_SUBSTEPS = 400
"""RK4 sub-steps of the quadrotor plant per D. The plant is traced once into a CasADi function
whose size grows with the count: 40 -> ~0.1 s, 400 -> 1.4 s, 1000 -> 3.4 s at the first step;
1e7 never finished. 400 is a 1 ms sub-step at D = 0.4 s."""
MAX_SENSOR_SAMPLES = 50
"""Terrain or "no subject" samples per robot per step. Each is a GP addition (O(n^2)); more
than a footprint has 0.5 m cells adds nothing (a 3 m footprint has ~110)."""
MAX_STEPS = 20000
"""mission.max_steps and the every-N-steps periods: a run's length, rows and plots grow with
it. 4 x the 5000 steps of the large 100 x 100 m scenario (2.2 simulated hours at D = 0.4 s)."""
MAX_WIND_ZONES = 64
"""Wind zones: every wind test (each subject, each step) checks each zone."""
MAX_AREAS = 64
"""Polygon areas of each kind (wind areas, no-go areas): every wind test checks each, and every
MPC tick looks for the nearest no-go edge of each biped's predicted steps (robots x N x the
areas' vertices)."""
MAX_RING_VERTICES = 10_000
"""Vertices of one ring of an area (its outline or a hole): a river traced at 1 m along 10 km."""
MAX_HOLES = 64
"""Holes of one area (islands in a lake)."""
MAX_AREA_VERTICES = 100_000
"""Vertices of all areas of a scenario together: each no-go test and each biped's nearest-edge
search per MPC step is linear in them (~1 ms at 100 000 for the 10 steps of a biped)."""
MAX_TASKS = 32
"""Robot tasks ([[tasks]]) and names per observation: each is searched at every allocation."""
MAX_FORMULAS = 64
MAX_MISSION_FORMULA_CHARS = 1000
"""`[mission] formula` (sar_viz.supervisor.scltl.MAX_FORMULA_CHARS, which config cannot import)."""
"""Named formulas; each is compiled on load (a few ms each for the paper's)."""
MAX_REGIONS = 32
"""Named regions ([[regions]]): every declared proposition over one is tested each step."""
MAX_REGION_VERTICES = 64
"""Vertices of a region's polygon: the point-in-polygon test costs one edge crossing test per
vertex and point, and the simplicity check on load is quadratic in them."""
MAX_ITEMS = 24
"""Items (`[[items]]`): one position and hand-over test each per step (cheap); as many as
subjects, one kit each."""
MAX_PROPOSITIONS = 12
"""Declared propositions ([[propositions]]): the mission automaton's letters are all subsets of
its atoms, and `sar_viz.supervisor.scltl.MAX_ATOMS` is 12."""
BELIEF_MARGIN_FRACTION = 0.1
"""Random belief points keep this fraction of the map size away from each edge."""
MAX_SEED = 2**31 - 1
"""Seeds: a range every layer (msgpack, JSON, numpy) carries exactly; the GUI's seed widget and
the CLI's `--seed` use it too."""
MAX_ID_CHARS = 64
"""Robot, subject, task and formula names."""
MAX_POLICY_NAME_CHARS = 40
"""A search or motion policy's name (`sar_viz.planner.policies.registry.POLICY_NAME`)."""
MAX_DESCRIPTION_CHARS = 300
MAX_PATH_CHARS = 1024
"""A raster's path (`terrain.raster`, `terrain_gp.prior_raster`): any real path is far shorter."""
MAX_RASTER_COORD = 1e8
"""`raster_origin` of an `.npy` raster, in the map's CRS: any projected CRS's eastings and
northings (UTM northings reach 1e7 m) with room to spare."""
MAX_RASTER_CELL_M = 1e5
"""`raster_cell_m` of an `.npy` raster [m]: a 100 km cell is coarser than any map could use."""
"""`description` and `name`: one line in `sar-viz scenarios` and the GUI."""
MAX_WEIGHT = 10.0
"""Score weights and UCB alphas; the GUI's sliders span [0, MAX_WEIGHT], so a scenario's value is
one the GUI can show. The paper's are <= 3."""
MAX_MPC_WEIGHT = 1e4
"""MPC cost weights (defaults 0.1 to 10); far beyond, IPOPT's scaling breaks down."""

# --------------------------------------------------------------------------------------------
# Rules: a field's constraint, attached as dataclass field metadata
# --------------------------------------------------------------------------------------------

RULE_KEY = "rule"
"""The key of a field's Rule in its dataclass metadata."""


@dataclass(frozen=True)
class Rule:
    """A constraint on one field's value.

    `problem(value)` is None when the value is acceptable, else the text that follows
    "expected" in the loader's message (`<file>: <key>: expected <problem>, got <value>`);
    `shown(value)` is how the message shows the value when it is not the value itself (an
    array of tables is shown by its length)."""

    problem: Callable[[Any], str | None]
    """None when the value is acceptable, else what was expected. Never called with None: an
    optional field left out (`n_max`, `position_m`) has nothing to check."""
    describe: str
    """The whole rule in words (documentation: the bounds table of docs/scenarios.md)."""
    shown: Callable[[Any], str] | None = None
    low: float | None = None
    """Smallest number (or number in an array) the rule admits, for range rules."""
    high: float | None = None
    """Largest number (or number in an array) the rule admits, for range rules."""


def _rule(problem: Callable[[Any], str | None], describe: str,
          shown: Callable[[Any], str] | None = None, low: float | None = None,
          high: float | None = None) -> Mapping[str, Any]:
    return MappingProxyType({RULE_KEY: Rule(problem, describe, shown, low, high)})


def _open_low(lo: float, lo_open: bool) -> float:
    """The smallest admitted value of a range whose lower end may be open."""
    return math.nextafter(lo, math.inf) if lo_open else lo


def _open_high(hi: float, hi_open: bool) -> float:
    return math.nextafter(hi, -math.inf) if hi_open else hi


def rule_of(f: Field[Any]) -> Rule | None:
    """The Rule declared on a dataclass field, if any."""
    rule = f.metadata.get(RULE_KEY)
    return rule if isinstance(rule, Rule) else None


def _lower_word(lo: float, lo_open: bool, integer: bool) -> str:
    kind = "integer" if integer else "number"
    if lo == 0 and lo_open or (integer and lo == 1 and not lo_open):
        return f"a positive {kind}"
    if lo == 0:
        return f"a non-negative {kind}"
    return ""


def _range_text(lo: float, hi: float, lo_open: bool, hi_open: bool, integer: bool) -> str:
    return (f"{'an integer' if integer else 'a number'} in {'(' if lo_open else '['}{lo:g}, "
            f"{hi:g}{')' if hi_open else ']'}")


def _bounds(lo: float, hi: float, lo_open: bool, hi_open: bool, integer: bool,
            says: str | None) -> Callable[[float], str | None]:
    """problem() of one number: the lower bound's familiar word ("a positive integer") when it
    is the lower bound that fails, else the whole range."""
    word = _lower_word(lo, lo_open, integer)
    full = says or _range_text(lo, hi, lo_open, hi_open, integer)
    below = says or word or full
    above = says or (f"{word} {'<' if hi_open else '<='} {hi:g}" if word else full)

    def problem(v: float) -> str | None:
        if v < lo or (lo_open and v == lo):
            return below
        if v > hi or (hi_open and v == hi):
            return above
        return None

    return problem


def in_range(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False,
             says: str | None = None) -> Mapping[str, Any]:
    """A number in [lo, hi] (open ends on request); `says` replaces the generated wording."""
    check = _bounds(lo, hi, lo_open, hi_open, False, says)
    return _rule(check, says or _range_text(lo, hi, lo_open, hi_open, False),
                 low=_open_low(lo, lo_open), high=_open_high(hi, hi_open))


def positive(hi: float) -> Mapping[str, Any]:
    """A number in (0, hi]."""
    return in_range(0.0, hi, lo_open=True)


def non_negative(hi: float) -> Mapping[str, Any]:
    """A number in [0, hi]."""
    return in_range(0.0, hi)


def int_range(lo: int, hi: int) -> Mapping[str, Any]:
    """An integer in [lo, hi]."""
    return _rule(_bounds(lo, hi, False, False, True, None),
                 _range_text(lo, hi, False, False, True), low=lo, high=hi)


def each_in(lo: float, hi: float, *, lo_open: bool = False) -> Mapping[str, Any]:
    """An array of numbers, each in [lo, hi] (or (lo, hi])."""
    word = _lower_word(lo, lo_open, False)
    text = (f"{word.replace('a ', '', 1)}s <= {hi:g}" if word
            else f"numbers in {'(' if lo_open else '['}{lo:g}, {hi:g}]")
    check = _bounds(lo, hi, lo_open, False, False, None)

    def problem(v: tuple[float, ...]) -> str | None:
        return text if any(check(x) for x in v) else None

    return _rule(problem, text, low=_open_low(lo, lo_open), high=hi)


def span(lo: float, hi: float, *, lo_open: bool = False) -> Mapping[str, Any]:
    """A range [low, high] with lo <= low <= high <= hi (or lo < low)."""
    text = f"a range [low, high] with {lo:g} {'<' if lo_open else '<='} low <= high <= {hi:g}"

    def problem(v: tuple[float, float]) -> str | None:
        low, high = v
        ok = (low > lo if lo_open else low >= lo) and low <= high <= hi
        return None if ok else text

    return _rule(problem, text, low=_open_low(lo, lo_open), high=hi)


def count(hi: int, noun: str, *, lo: int = 0) -> Mapping[str, Any]:
    """An array (or table) of at least lo and at most hi entries."""
    text = f"at most {hi} {noun}" if lo == 0 else f"{lo} to {hi} {noun}"

    def problem(v: tuple[Any, ...] | Mapping[str, Any]) -> str | None:
        return None if lo <= len(v) <= hi else text

    return _rule(problem, text, shown=lambda v: f"{len(v)}")


def text(max_chars: int, *, nonempty: bool = True) -> Mapping[str, Any]:
    """A string of at most max_chars characters (not empty unless told)."""
    what = f"a {'non-empty ' if nonempty else ''}string of at most {max_chars} characters"

    def problem(v: str) -> str | None:
        return what if (nonempty and not v.strip()) or len(v) > max_chars else None

    return _rule(problem, what)


def _pose_problem(v: tuple[float, float, float]) -> str | None:
    x, y, heading = v
    if max(abs(x), abs(y)) <= MAX_COORD_M and abs(heading) <= 2.0 * math.pi:
        return None
    return (f"a start [x, y, heading_rad] with |x|, |y| <= {MAX_COORD_M:g} and "
            f"|heading_rad| <= 2 pi")


_POSE = _rule(_pose_problem, "x, y inside the map; |heading_rad| <= 2 pi",
              low=-MAX_COORD_M, high=MAX_COORD_M)
_XY = each_in(-MAX_COORD_M, MAX_COORD_M)


def _lonlat_problem(v: tuple[float, ...]) -> str | None:
    return None if (len(v) >= 2 and -180.0 <= v[0] <= 180.0 and -90.0 <= v[1] <= 90.0) else (
        "lon in [-180, 180] and lat in [-90, 90] (degrees, lon first)")


_LONLAT = _rule(_lonlat_problem, "lon in [-180, 180], lat in [-90, 90]", low=-180.0, high=180.0)
_NAMES = count(MAX_TASKS, "task names")


def _formulas_problem(v: Mapping[str, str]) -> str | None:
    if len(v) > MAX_FORMULAS:
        return f"at most {MAX_FORMULAS} formulas"
    if any(len(name) > MAX_ID_CHARS for name in v):
        return f"formula names of at most {MAX_ID_CHARS} characters"
    return None


def _observation_tasks_problem(v: Mapping[str, tuple[str, ...]]) -> str | None:
    return None if all(len(names) <= MAX_TASKS for names in v.values()) else (
        f"at most {MAX_TASKS} task names per observation")


@dataclass(frozen=True)
class MapConfig:
    size_m: tuple[float, float] = field(
        default=(20.0, 20.0), metadata=each_in(MIN_MAP_SIDE_M, MAX_MAP_SIDE_M)
    )
    """Extent of the environment in x and y [m]; the map is [0, size_x] x [0, size_y]."""
    rescue_xy_m: tuple[float, float] = field(default=(19.0, 19.0), metadata=_XY)
    """Safe location R where subjects are delivered [m]."""
    crs: str | None = field(default=None, metadata=text(MAX_CRS_CHARS))
    """Geo-reference: a projected CRS in metres (`"EPSG:32616"`, UTM 16N) whose window the map
    is, x east and y north (`sar_viz.geo.frame`). None: a local map (no lon/lat anywhere)."""
    origin: tuple[float, float] | None = field(default=None, metadata=each_in(-MAX_EASTING_M,
                                                                              MAX_EASTING_M))
    """Easting and northing of the map's (0, 0) corner in `crs` [m]."""
    origin_lonlat: tuple[float, float] | None = field(default=None, metadata=_LONLAT)
    """The map's (0, 0) corner as (lon, lat) in degrees, WGS84 (instead of `origin`)."""


@dataclass(frozen=True)
class HillConfig:
    center_m: tuple[float, float] = field(metadata=_XY)
    """Centre of a Gaussian hill [m]."""
    height_m: float = field(metadata=in_range(-50.0, 50.0))
    """Peak height (negative for a depression) [m]."""
    width_m: float = field(metadata=in_range(0.05, 100.0))
    """Standard deviation of the Gaussian bump [m]."""


@dataclass(frozen=True)
class RidgeConfig:
    start_m: tuple[float, float] = field(metadata=_XY)
    """One end of the ridge's spine [m]."""
    end_m: tuple[float, float] = field(metadata=_XY)
    """Other end of the ridge's spine [m]."""
    height_m: float = field(metadata=in_range(-50.0, 50.0))
    """Height of the ridge crest [m]."""
    width_m: float = field(metadata=in_range(0.05, 100.0))
    """Standard deviation of the ridge's cross-section [m]."""


@dataclass(frozen=True)
class TerrainConfig:
    """Ground-truth terrain: tilt + explicit hills/ridges + seeded random hills/ridges."""

    seed: int = field(default=7, metadata=int_range(0, MAX_SEED))
    """Seed of the procedural terrain (independent of the mission seed)."""
    base_m: float = field(default=0.0, metadata=in_range(-1e4, 1e4))
    """Constant elevation offset [m]."""
    tilt: tuple[float, float] = field(default=(0.02, 0.01), metadata=each_in(-1.0, 1.0))
    """Planar tilt: elevation gradient along x and y [m/m]."""
    hills: tuple[HillConfig, ...] = field(default=(), metadata=count(MAX_HILLS, "hills"))
    """Hills placed explicitly."""
    ridges: tuple[RidgeConfig, ...] = field(default=(), metadata=count(MAX_RIDGES, "ridges"))
    """Ridges placed explicitly."""
    n_random_hills: int = field(default=8, metadata=int_range(0, MAX_HILLS))
    """Number of extra hills drawn from `seed`."""
    hill_height_m: tuple[float, float] = field(default=(-0.6, 1.0), metadata=span(-50.0, 50.0))
    """Range of random hill heights [m]."""
    hill_width_m: tuple[float, float] = field(default=(1.2, 3.0), metadata=span(0.05, 100.0))
    """Range of random hill widths (Gaussian std) [m]."""
    n_random_ridges: int = field(default=1, metadata=int_range(0, MAX_RIDGES))
    """Number of extra ridges drawn from `seed`."""
    ridge_height_m: tuple[float, float] = field(default=(0.4, 0.8), metadata=span(-50.0, 50.0))
    """Range of random ridge heights [m]."""
    ridge_width_m: tuple[float, float] = field(default=(0.8, 1.5), metadata=span(0.05, 100.0))
    """Range of random ridge widths [m]."""
    raster: str | None = field(default=None, metadata=text(MAX_PATH_CHARS))
    """An elevation raster (GeoTIFF, `.npy`, `.npz`) as the ground truth, bilinear between its
    cell centres; the tilt, hills and ridges above are added on top of it (detail below its
    resolution; with a raster `tilt` defaults to [0, 0]). A path relative to the scenario file
    (docs/terrain_rasters.md)."""
    raster_cell_m: float | None = field(default=None, metadata=positive(MAX_RASTER_CELL_M))
    """Cell size of an `.npy` raster, in the map's CRS units (metres) [m]."""
    raster_origin: tuple[float, float] | None = field(
        default=None, metadata=each_in(-MAX_RASTER_COORD, MAX_RASTER_COORD))
    """North-west corner (x, y) of an `.npy` raster's cell (0, 0) in the map's CRS (easting,
    northing; map metres when the map has no CRS); row 0 is the north edge."""


@dataclass(frozen=True)
class RobotConfig:
    id: str = field(metadata=text(MAX_ID_CHARS))
    """Unique robot id, e.g. `biped_0`."""
    kind: RobotKind
    """`biped` or `quadrotor`."""
    start: tuple[float, float, float] = field(metadata=_POSE)
    """Start pose (x [m], y [m], heading [rad])."""


@dataclass(frozen=True)
class SubjectConfig:
    id: str = field(metadata=text(MAX_ID_CHARS))
    """Unique subject id, e.g. `S1`."""
    formula: str = field(metadata=text(MAX_ID_CHARS))
    """Key into `formulas` naming this subject's scLTL specification."""
    position_m: tuple[float, float] | None = field(default=None, metadata=_XY)
    """True position [m]; when absent it is drawn near belief point `near_belief`."""
    near_belief: int = field(default=0, metadata=int_range(0, MAX_BELIEF_POINTS - 1))
    """Index of the belief point near which the true position is drawn."""


@dataclass(frozen=True)
class BeliefPointConfig:
    position_m: tuple[float, float] = field(metadata=_XY)
    """Centre of the initial belief [m]."""
    confidence_m: float = field(metadata=in_range(0.1, 100.0))
    """Confidence radius c [m] (SPEC: in [1, 3])."""
    weight: float = field(default=1.0, metadata=in_range(0.0, 1.0, lo_open=True))
    """Peak of this point's initial belief: its training targets are weight x
    exp(-|s - p|^2 / 2c^2) (docs/zones.md). 1 (the paper's): every point equally likely."""


@dataclass(frozen=True)
class BeliefConfig:
    """Initial belief B and the belief GP (paper Sec. III-C, SPEC section 4)."""

    points: tuple[BeliefPointConfig, ...] = field(
        default=(), metadata=count(MAX_BELIEF_POINTS, "belief points")
    )
    """Explicit belief points; if empty, `n_random_points` are drawn from the mission seed."""
    n_random_points: int = field(default=4, metadata=int_range(1, MAX_BELIEF_POINTS))
    """Number of belief points drawn when `points` is empty."""
    confidence_range_m: tuple[float, float] = field(default=(1.0, 3.0), metadata=span(0.1, 100.0))
    """Range of drawn confidence radii [m]."""
    samples_per_point: int = field(default=20, metadata=int_range(1, MAX_SAMPLES_PER_POINT))
    """l: training samples drawn per belief point."""
    subject_draw_std_m: float = field(default=0.5, metadata=non_negative(100.0))
    """Std of a true subject position around its belief point when drawn [m]."""
    lengthscale_m: float = field(default=2.0, metadata=in_range(0.01, 1000.0))
    """Belief GP RBF lengthscale [m]."""
    signal_std: float = field(default=0.3, metadata=in_range(0.01, 100.0))
    """Belief GP sigma_f: the spread of a belief in [0, 1]. The training targets
    exp(-|s - p|^2 / 2c^2) of samples s ~ N(p, c^2 I) are uniform on (0, 1) (exp(-E), E ~ Exp(1)),
    whose std is 1/sqrt(12) ~ 0.29; with sigma_f = 1 the UCB's std term (alpha_b = 3) outweighed
    the belief itself (docs/fidelity.md)."""
    noise_std: float = field(default=0.1, metadata=in_range(1e-3, 10.0))
    """Belief GP observation noise std."""
    cell_m: float = field(default=0.5, metadata=in_range(0.1, 10.0))
    """Data are kept one per grid cell of this size (newest wins) to bound cost [m]."""
    min_start_distance_m: float = field(default=8.0, metadata=non_negative(MAX_COORD_M))
    """Belief points and subjects (drawn or given) keep at least this distance from every
    robot's start, so that every mission searches: the fastest robot (1.5 m/s) covers 6 m in 10
    steps of 0.4 s and detects within 2 m, so with 8 m nothing is found in the first 10 steps."""


@dataclass(frozen=True)
class TerrainGPConfig:
    """Terrain GP prior (paper Sec. III-B, SPEC section 2)."""

    n_initial_samples: int = field(default=40, metadata=int_range(1, MAX_INITIAL_SAMPLES))
    """Size of the initial terrain data set T (random positions)."""
    lengthscale_m: float = field(default=1.75, metadata=in_range(0.01, 1000.0))
    """RBF lengthscale [m]."""
    signal_std_m: float = field(default=0.45, metadata=in_range(0.01, 100.0))
    """sigma_f [m]."""
    noise_std_m: float = field(default=0.02, metadata=in_range(1e-3, 10.0))
    """Observation noise std [m]."""
    cell_m: float = field(default=0.5, metadata=in_range(0.1, 10.0))
    """Data are kept one per grid cell of this size [m] (which one: `cell_policy`). 0.5 m bounds
    n at 1600 on 20 x 20 m (about 3.5 cells per lengthscale); 0.25 m reaches n ~ 4800 in a 1000-step
    mission, where O(n^2) work per tick is too slow (sar_viz/benchmarks/gp.py)."""
    cell_policy: Literal["first", "newest"] = "first"
    """Which sample a cell keeps: the first (no GP downdates; the terrain is static) or the
    newest (replacing costs a rank update of the Cholesky factor)."""
    slope_grid: int = field(default=81, metadata=int_range(2, MAX_SLOPE_GRID))
    """Points per axis of the mean-only slope grid the auction's ellipse samples read."""
    fit_hyperparameters: bool = False
    """Fit lengthscale / sigma_f by marginal likelihood on the initial data."""
    display_grid: int = field(default=100, metadata=int_range(2, MAX_DISPLAY_GRID))
    """Resolution of the grid products (mean, std, slope) per axis."""
    prior_raster: str | None = field(default=None, metadata=text(MAX_PATH_CHARS))
    """A prior elevation model (a coarse public DEM: GeoTIFF, `.npy`, `.npz`): the GP models
    the residual from it instead of the terrain about a constant mean, and every read of the
    estimate (mean, slopes, gradients) is prior + residual. A path relative to the scenario
    file; any resolution (docs/terrain_rasters.md)."""
    prior_raster_cell_m: float | None = field(default=None,
                                              metadata=positive(MAX_RASTER_CELL_M))
    """Cell size of an `.npy` prior raster [m] (as `terrain.raster_cell_m`)."""
    prior_raster_origin: tuple[float, float] | None = field(
        default=None, metadata=each_in(-MAX_RASTER_COORD, MAX_RASTER_COORD))
    """North-west corner of an `.npy` prior raster (as `terrain.raster_origin`)."""


@dataclass(frozen=True)
class SensingConfig:
    """Sensors (SPEC section 2): each robot's range sensor sees a disk of the ground whose radius
    follows from the sensor's height and field of view; a detection sensor sees subjects within
    a radius. Nothing here was tuned to reproduce a figure (docs/fidelity.md)."""

    biped_sensor_height_m: float = field(default=1.3, metadata=positive(10.0))
    """Height of a biped's range sensor above the ground (Digit's head sensors) [m]."""
    biped_sensor_half_fov_deg: float = field(default=49.0, metadata=in_range(1.0, 80.0))
    """Half-angle of the biped's downward sensing cone: its footprint radius is
    height * tan(half angle), 1.5 m (SPEC section 2) [deg]."""
    quad_sensor_half_fov_deg: float = field(default=45.0, metadata=in_range(1.0, 80.0))
    """Half-angle of a quadrotor's downward sensing cone: its footprint radius is its height
    above the ground * tan(half angle), 3 m at the 3 m cruise altitude (SPEC section 2) [deg]."""
    terrain_noise_std_m: float = field(default=0.02, metadata=non_negative(10.0))
    """Elevation measurement noise std [m]."""
    biped_terrain_samples: int = field(default=3, metadata=int_range(1, MAX_SENSOR_SAMPLES))
    """Range returns kept per step per biped, uniform over its footprint (the paper's Fig. 2
    draws a handful of range-sensor rays per robot)."""
    quad_terrain_samples: int = field(default=6, metadata=int_range(1, MAX_SENSOR_SAMPLES))
    """Range returns kept per step per quadrotor, uniform over its footprint."""
    biped_terrain_every_steps: int = field(default=1, metadata=int_range(1, MAX_STEPS))
    """A biped adds its elevation samples to the map every this many steps (keyframe rate)."""
    quad_terrain_every_steps: int = field(default=1, metadata=int_range(1, MAX_STEPS))
    """A quadrotor adds its elevation samples to the map every this many steps."""
    quad_terrain_tasks: tuple[str, ...] = field(default=(), metadata=_NAMES)
    """If not empty, a quadrotor maps terrain only while on one of these tasks. Empty (the
    default, the paper's Sec. V-C): every robot updates the terrain GP while it searches, and
    the mapping quadrotor while it orbits the carriers."""
    biped_detect_radius_m: float = field(default=1.0, metadata=positive(100.0))
    """A biped detects a subject within this distance [m]."""
    quad_detect_radius_m: float = field(default=2.0, metadata=positive(100.0))
    """A quadrotor detects a subject within this distance [m]."""
    no_subject_samples: int = field(default=6, metadata=int_range(1, MAX_SENSOR_SAMPLES))
    """"No subject" samples per step per robot over its detection footprint."""


@dataclass(frozen=True)
class BipedConfig:
    com_height_m: float = field(default=1.02, metadata=in_range(0.3, 3.0))
    """z_h: constant CoM height of the LIP (Digit) [m]."""
    gravity_mps2: float = field(default=9.81, metadata=in_range(1.0, 30.0))
    """g [m/s^2]."""
    v_max_mps: float = field(default=0.4, metadata=positive(5.0))
    """Maximum sagittal velocity [m/s]."""
    v_min_mps: float = field(default=-0.1, metadata=in_range(-5.0, 5.0))
    """Minimum sagittal velocity [m/s]."""
    foot_min_m: float = field(default=-0.1, metadata=in_range(-2.0, 2.0))
    """Lower bound of foot placement u_f relative to the CoM [m]."""
    foot_max_m: float = field(default=0.4, metadata=in_range(-2.0, 2.0))
    """Upper bound of foot placement u_f [m]."""
    dtheta_max_deg: float = field(
        default=15.0, metadata=in_range(0.0, 180.0, lo_open=True, says="a number in (0, 180]")
    )
    """Maximum heading change per step [deg]."""
    capture_radius_m: float = field(default=1.0, metadata=positive(50.0))
    """Pick-up / delivery radius measured from the subject [m]."""

    @property
    def beta(self) -> float:
        """beta = sqrt(g / z_h) [1/s] (paper Eq. 1)."""
        return math.sqrt(self.gravity_mps2 / self.com_height_m)


@dataclass(frozen=True)
class QuadrotorConfig:
    """10-D near-hover quadrotor (FaSTrack, SPEC section 2)."""

    v_max_mps: float = field(default=1.5, metadata=positive(30.0))
    """Maximum horizontal speed [m/s]."""
    d0: float = field(default=10.0, metadata=positive(100.0))
    """Attitude stiffness."""
    d1: float = field(default=8.0, metadata=positive(100.0))
    """Attitude damping."""
    n0: float = field(default=10.0, metadata=in_range(0.1, 100.0))
    """Attitude input gain."""
    k_thrust: float = field(default=0.91, metadata=in_range(0.1, 10.0))
    """kT: thrust gain."""
    gravity_mps2: float = field(default=9.81, metadata=in_range(1.0, 30.0))
    """g [m/s^2]."""
    tilt_max_rad: float = field(
        default=0.35,
        metadata=in_range(
            0.0, math.pi / 2, lo_open=True, hi_open=True, says="a number in (0, pi/2)"
        ),
    )
    """Bound on pitch/roll commands |a_x|, |a_y| [rad]."""
    cruise_altitude_m: float = field(default=3.0, metadata=positive(100.0))
    """Cruise height above the terrain estimate [m]."""
    capture_radius_m: float = field(default=0.5, metadata=positive(50.0))
    """Pick-up / delivery radius [m]."""
    plant_substeps: int = field(default=40, metadata=int_range(1, MAX_PLANT_SUBSTEPS))
    """Sub-steps per D when integrating the nonlinear plant."""


@dataclass(frozen=True)
class MPCConfig:
    horizon: int = field(default=10, metadata=int_range(1, MAX_HORIZON))
    """N: number of steps in the horizon."""
    step_s: float = field(default=0.4, metadata=in_range(0.05, 2.0))
    """D: duration of one walking step and of one tick [s]."""
    d_lower_m: float = field(default=0.9, metadata=positive(50.0))
    """d_l: lower bound on biped-pair distance [m]."""
    d_upper_m: float = field(default=2.0, metadata=positive(50.0))
    """d_u: upper bound on biped-pair distance while carrying [m]."""
    eps_m: float = field(default=0.2, metadata=non_negative(50.0))
    """epsilon: tolerance on the distance band [m]."""
    target_weight: float = field(default=1.0, metadata=non_negative(MAX_MPC_WEIGHT))
    """Weight of the squared distance-to-target cost."""
    input_weight: float = field(default=0.1, metadata=non_negative(MAX_MPC_WEIGHT))
    """Weight of the input regularization."""
    slope_weight: float = field(default=10.0, metadata=non_negative(MAX_MPC_WEIGHT))
    """Weight of the squared lateral slope of each biped step (paper Sec. VI)."""
    heading_weight: float = field(default=0.2, metadata=non_negative(MAX_MPC_WEIGHT))
    """Weight of facing the target, |target - position|^2 (1 - cos(heading error)) a step (not
    in the paper; see `sar_viz.planner.mpc.team`)."""
    slope_cost: bool = True
    """Slope minimization on/off (the paper's ablation)."""
    window_half_m: float = field(default=2.5, metadata=positive(50.0))
    """Half-width of the local terrain window passed to the MPC per biped [m]."""
    window_cells: int = field(default=11, metadata=int_range(2, MAX_WINDOW_CELLS))
    """Grid points per axis of that local window."""
    max_iter: int = field(default=30, metadata=int_range(1, MAX_IPOPT_ITER))
    """Solver iteration cap per tick."""
    solver: Literal["fatrop", "ipopt"] = "fatrop"
    """NLP solver of the MPC blocks: FATROP exploits their stage-wise structure (about twice
    as fast as IPOPT here, same plans within 0.03 % of a converged solve; docs/speed.md),
    except on blocks of `ipopt_from_bipeds` bipeds or more."""
    ipopt_from_bipeds: int = field(default=7, metadata=int_range(1, MAX_ROBOTS + 1))
    """With `solver = "fatrop"`, a block of at least this many bipeds (bipeds standing close
    together: a large team's start) solves with IPOPT. FATROP factors each stage densely, and
    a stage of k bipeds holds k(k - 1) / 2 band slacks, so its iterations grow about as k^6
    (ten bipeds: 7.5 ms an iteration, against 1.2 at six); IPOPT's sparse factorization and
    its warm-started multipliers solve ten bipeds' blocks in a fifth of FATROP's time at the
    median and half at the worst (docs/speed.md). `MAX_ROBOTS + 1`: never."""


@dataclass(frozen=True)
class KindWeights:
    w_b: float = field(metadata=non_negative(MAX_WEIGHT))
    """Weight of the belief score S_b."""
    w_t: float = field(metadata=non_negative(MAX_WEIGHT))
    """Weight of the traversability score S_t."""
    w_d: float = field(metadata=non_negative(MAX_WEIGHT))
    """Weight of the time score S_d."""


@dataclass(frozen=True)
class AssignmentConfig:
    """Consensus-based auction (paper Sec. V-A)."""

    n_candidates: int = field(default=100, metadata=int_range(1, MAX_CANDIDATES))
    """T: candidate targets on a uniform grid."""
    n_ellipse_samples: int = field(default=15, metadata=int_range(1, MAX_ELLIPSE_SAMPLES))
    """M: samples inside the robot-candidate ellipse."""
    ellipse_width_ratio: float = field(
        default=0.5,
        metadata=in_range(0.0, 1.0, lo_open=True, hi_open=True, says="a number in (0, 1)"),
    )
    """Minor axis / major axis of the sampling ellipse."""
    alpha_b: float = field(default=3.0, metadata=non_negative(MAX_WEIGHT))
    """UCB weight of the belief std."""
    alpha_t: float = field(default=1.0, metadata=non_negative(MAX_WEIGHT))
    """Weight of the slope std in S_t."""
    biped: KindWeights = KindWeights(w_b=3.0, w_t=1.0, w_d=1.0)
    """Weights of bipeds."""
    quadrotor: KindWeights = KindWeights(w_b=3.0, w_t=0.0, w_d=0.5)
    """Weights of quadrotors."""
    conflict_resolution: bool = True
    """Consensus phase on/off (ablation)."""
    consensus: Literal["due_only", "paper"] = "due_only"
    """Which robots of a conflicting pair the consensus phase may re-assign. `paper` (Sec. V-A2
    as written): both, each over all its targets, whether or not it was due for a new target.
    `due_only`: a robot that is not due keeps its target, so only the due one of a pair moves
    (docs/fidelity.md#the-consensus-rule)."""
    traversability: bool = True
    """Traversability score on/off (ablation)."""
    max_rounds: int = field(default=20, metadata=int_range(1, MAX_ROUNDS))
    """Bound on consensus rounds."""
    reach_m: float = field(default=0.5, metadata=positive(100.0))
    """A robot gets a new target when it comes this close to its target [m]."""
    retarget_every_steps: int = field(default=10, metadata=int_range(1, MAX_STEPS))
    """...or every this many steps."""
    retire_reached: bool = True
    """A candidate some robot has come within `reach_m` of is no longer a search target, until
    every candidate has been reached (then all return). Not in the paper: without it the time
    score, which with Table I's weights spans ~10x the belief score, makes a robot whose
    surroundings are explored shuttle between two neighbouring candidates for ever
    (docs/fidelity.md)."""


@dataclass(frozen=True)
class TaskConfig:
    """A robot task (n_min, n_max, NAME, ROBOTS) (paper Def. IV.3)."""

    name: str = field(metadata=text(MAX_ID_CHARS))
    """Task id, e.g. `RESCUE_QUAD`."""
    behaviour: Literal["search", "rescue", "mapping", "goto", "hold", "carry"]
    """What the robots assigned to it do (`goto` / `hold` / `carry`: docs/missions.md)."""
    n_min: int = field(metadata=int_range(0, MAX_ROBOTS))
    """Minimum number of robots."""
    n_max: int | None = field(metadata=int_range(1, MAX_ROBOTS))
    """Maximum number of robots; None means unbounded."""
    robots: tuple[RobotKind, ...] = field(metadata=count(len(ROBOT_KINDS), "robot kinds", lo=1))
    """Eligible robot kinds."""
    region: str | None = field(default=None, metadata=text(MAX_ID_CHARS))
    """`goto` / `hold`: the name of the [[regions]] entry its robots go to (and stay in);
    `carry`: the region the item is delivered to (or give `to_subject`); `search`: the region
    its robots' search targets are limited to."""
    duration_s: float | None = field(default=None, metadata=positive(1.0e6))
    """`hold`: how long its robots stay inside the region [s]; each robot_in / visited
    proposition it makes true must ask for that dwell (`dwell_s`)."""
    makes_true: tuple[str, ...] = field(default=(), metadata=count(MAX_PROPOSITIONS,
                                                                   "proposition names"))
    """Declared propositions this task's completion makes true: a mission automaton that needs
    one calls for this task (unless `observation_tasks` names the tasks for it)."""
    item: str | None = field(default=None, metadata=text(MAX_ID_CHARS))
    """`carry`: the id of the [[items]] entry its robots pick up and deliver."""
    to_subject: str | None = field(default=None, metadata=text(MAX_ID_CHARS))
    """`carry`: the id of the subject the item is delivered to (once found), instead of a
    `region`."""


def _default_tasks() -> tuple[TaskConfig, ...]:
    return (
        TaskConfig("SEARCH", "search", 1, None, ("biped", "quadrotor")),
        TaskConfig("RESCUE_QUAD", "rescue", 1, 1, ("quadrotor",)),
        TaskConfig("RESCUE_BIPED", "rescue", 2, 2, ("biped",)),
        TaskConfig("MAPPING", "mapping", 1, 1, ("quadrotor",)),
    )


@dataclass(frozen=True)
class RegionConfig:
    """A named region of the map: a disc (`center_m`, `radius_m`) or a simple polygon
    (`polygon_m`), used by declared propositions and goto / hold tasks (docs/missions.md)."""

    name: str = field(metadata=text(MAX_ID_CHARS))
    """Region id, e.g. `A` or `Z`."""
    center_m: tuple[float, float] | None = field(default=None, metadata=_XY)
    """Disc centre [m] (with `radius_m`)."""
    radius_m: float | None = field(default=None, metadata=positive(MAX_COORD_M))
    """Disc radius [m]."""
    polygon_m: tuple[tuple[float, float], ...] | None = field(
        default=None, metadata=count(MAX_REGION_VERTICES, "vertices", lo=3))
    """Polygon vertices, a list of (x, y) pairs in metres, in order, not closed (the last
    vertex joins the first)."""


@dataclass(frozen=True)
class ItemConfig:
    """A thing robots carry (a first-aid kit), starting at a region's anchor or at a point.
    The team knows where its own items are (docs/missions.md)."""

    id: str = field(metadata=text(MAX_ID_CHARS))
    """Item id, e.g. `kit_a`."""
    region: str | None = field(default=None, metadata=text(MAX_ID_CHARS))
    """Where it starts: the anchor of this [[regions]] entry (or give `position_m`)."""
    position_m: tuple[float, float] | None = field(default=None, metadata=_XY)
    """Where it starts: a point of the map [m]."""


EVERY_SUBJECT = "every"
"""A subject proposition's `subject` meaning every subject of the scenario (docs/missions.md)."""


@dataclass(frozen=True)
class PropositionConfig:
    """A declared proposition: a predicate the supervisor evaluates each step from what the team
    knows (robot positions, the terrain estimate), never from hidden ground truth."""

    name: str = field(metadata=text(MAX_ID_CHARS))
    """The atom's name in formulas, e.g. `at_A`."""
    predicate: Literal["robot_in", "visited", "mapped", "item_carried", "item_delivered",
                       "subject_found", "subject_carried", "subject_delivered",
                       "delivered_to_subject", "env_at"]
    """`robot_in`: a robot of `kind` (or the robot `robot`) is inside `region` now; `visited`:
    one has been (latched); `mapped`: the terrain estimate's std is below `std_m` at every grid
    point of `region`; `item_carried` / `item_delivered`: `item` is carried now / has been
    delivered by its carry task; `subject_found` / `subject_carried` / `subject_delivered`:
    `subject` (or every subject) is found / carried / delivered to R; `delivered_to_subject`:
    an item (`item`, or any) has been delivered to `subject`; `env_at`: the environment
    observation `observation` holds at `region`, as the team senses it (docs/missions.md)."""
    region: str | None = field(default=None, metadata=text(MAX_ID_CHARS))
    """robot_in / visited / mapped / env_at: name of a [[regions]] entry."""
    kind: RobotKind | None = None
    """robot_in / visited: the robot kind (or give `robot`)."""
    robot: str | None = field(default=None, metadata=text(MAX_ID_CHARS))
    """robot_in / visited: one robot's id (instead of `kind`)."""
    dwell_s: float = field(default=0.0, metadata=non_negative(1.0e6))
    """robot_in / visited: the robot must have stayed inside this long without leaving [s]."""
    std_m: float | None = field(default=None, metadata=positive(100.0))
    """mapped: the terrain std level [m]."""
    item: str | None = field(default=None, metadata=text(MAX_ID_CHARS))
    """item_carried / item_delivered (and optionally delivered_to_subject): an [[items]] id."""
    subject: str | None = field(default=None, metadata=text(MAX_ID_CHARS))
    """subject_* / delivered_to_subject: a subject id, or `every` (subject_* only)."""
    observation: Literal["wind", "untraversable"] | None = None
    """env_at: the environment observation (the paper's O_E1 `wind`, O_E2 `untraversable`)."""


def _default_observation_tasks() -> dict[str, tuple[str, ...]]:
    return {
        "found": ("SEARCH",),
        "rescued_quad": ("RESCUE_QUAD",),
        "rescued_biped": ("RESCUE_BIPED", "MAPPING"),
    }


@dataclass(frozen=True)
class WindZoneConfig:
    center_m: tuple[float, float] = field(metadata=_XY)
    """Centre of a circular wind zone [m]."""
    radius_m: float = field(metadata=positive(MAX_COORD_M))
    """Radius [m]."""


def _ring_problem(v: tuple[tuple[float, float], ...]) -> str | None:
    if not 3 <= len(v) <= MAX_RING_VERTICES:
        return f"a ring of 3 to {MAX_RING_VERTICES} [x, y] vertices"
    if any(not (abs(x) <= MAX_COORD_M and abs(y) <= MAX_COORD_M) for x, y in v):
        return f"[x, y] vertices with |x|, |y| <= {MAX_COORD_M:g}"
    return None


def _holes_problem(v: tuple[tuple[tuple[float, float], ...], ...]) -> str | None:
    if len(v) > MAX_HOLES:
        return f"at most {MAX_HOLES} holes"
    return next((f"holes each {p}" for p in map(_ring_problem, v) if p is not None), None)


_RING = _rule(_ring_problem, f"3 to {MAX_RING_VERTICES} [x, y] vertices, |x|, |y| <= "
              f"{MAX_COORD_M:g}", shown=lambda v: f"{len(v)} vertices",
              low=-MAX_COORD_M, high=MAX_COORD_M)
_HOLES = _rule(_holes_problem, f"at most {MAX_HOLES} rings", shown=lambda v: f"{len(v)} holes",
               low=-MAX_COORD_M, high=MAX_COORD_M)


@dataclass(frozen=True)
class AreaConfig:
    """A polygon in map metres: its outline and optional holes (docs/zones.md). Written in a
    scenario file directly, or read by the loader from `[geo] features` (GeoJSON)."""

    exterior_m: tuple[tuple[float, float], ...] = field(metadata=_RING)
    """Outline, [x, y] vertices in order (closing the ring is optional) [m]."""
    holes_m: tuple[tuple[tuple[float, float], ...], ...] = field(default=(), metadata=_HOLES)
    """Rings cut out of it (an island in a river) [m]."""


@dataclass(frozen=True)
class EnvironmentConfig:
    wind_zones: tuple[WindZoneConfig, ...] = field(
        default=(), metadata=count(MAX_WIND_ZONES, "wind zones")
    )
    """Subjects inside a zone observe `wind` (O_E1)."""
    wind_areas: tuple[AreaConfig, ...] = field(default=(), metadata=count(MAX_AREAS, "areas"))
    """Polygon wind zones: subjects inside one observe `wind` too (docs/zones.md)."""
    no_go_areas: tuple[AreaConfig, ...] = field(default=(), metadata=count(MAX_AREAS, "areas"))
    """Polygons bipeds must not enter (a river, a cliff band): a constraint of their MPC, no
    search target inside, and `untraversable` (O_E2) for a subject inside (docs/zones.md). Prior
    knowledge the team is given."""
    slope_limit: float = field(default=0.6, metadata=positive(100.0))
    """|slope| of the terrain estimate above which a subject's area is untraversable (O_E2)."""
    untraversable_radius_m: float = field(default=1.0, metadata=positive(50.0))
    """Radius around a subject inspected for O_E2 [m]."""


@dataclass(frozen=True)
class GeoConfig:
    """Files of real places a scenario names (docs/zones.md)."""

    features: str | None = field(default=None, metadata=text(MAX_DESCRIPTION_CHARS))
    """A GeoJSON file (relative to the scenario file) of wind zones, belief points and no-go
    areas. The loader reads it into `environment.wind_zones` / `wind_areas` / `no_go_areas` and
    `belief.points` (map metres) and leaves this None: a loaded scenario holds its features, so
    its TOML (a run's copy) stands alone."""
    features_crs: Literal["lonlat", "map"] = "lonlat"
    """The file's coordinates: `lonlat` (RFC 7946's WGS84 lon, lat; needs `[map] crs`) or `map`
    (the map's own metres, x east, y north from its (0, 0) corner)."""


@dataclass(frozen=True)
class PlannerConfig:
    """Which search and motion policies plan (`sar-viz policies` lists them)."""

    search: str = field(default="auction", metadata=text(MAX_POLICY_NAME_CHARS))
    """The search policy: `auction` (the paper's consensus-based auction, Sec. V-A), a
    baseline, or a plugin's name."""
    motion: str = field(default="mpc", metadata=text(MAX_POLICY_NAME_CHARS))
    """The motion policy: `mpc` (the paper's terrain-aware team MPC, Sec. VI), `direct`, or a
    plugin's name."""


@dataclass(frozen=True)
class MissionConfig:
    max_steps: int = field(default=1000, metadata=int_range(1, MAX_STEPS))
    """Step limit."""
    mapping_orbit_radius_m: float = field(default=3.0, metadata=positive(100.0))
    """r: radius of the mapping quadrotor's orbit around the carrying bipeds [m]."""
    formula: str = field(default="", metadata=text(MAX_MISSION_FORMULA_CHARS, nonempty=False))
    """A mission-wide scLTL formula over the declared [[propositions]] (empty: none). The
    mission is complete once it and every subject's formula accept (docs/missions.md)."""


DEFAULT_FORMULAS: dict[str, str] = {
    "S1": "F(found & ((!wind & X rescued_quad) | (wind & !untraversable & X rescued_biped)))",
    "S2": "F(found & !untraversable & X rescued_biped)",
}

ROBOT_OBSERVATIONS: tuple[str, ...] = ("found", "rescued_quad", "rescued_biped")
"""The paper's robot-centric atoms O_R1..O_R3, as the default `subject_propositions` name them."""
ENVIRONMENT_OBSERVATIONS: tuple[str, ...] = ("wind", "untraversable")
"""The paper's environment-centric atoms O_E1, O_E2 (also the observations `env_at` senses)."""


@dataclass(frozen=True)
class SubjectPropositionConfig:
    """An atom of the subjects' own formulas (`[[subject_propositions]]`), which holds for the
    subject whose automaton reads it. The paper's five atoms (Sec. IV-A) are these declarations,
    and the default when a scenario declares none (`PAPER_SUBJECT_PROPOSITIONS`)."""

    name: str = field(metadata=text(MAX_ID_CHARS))
    """The atom's name in `formulas`, e.g. `found`."""
    predicate: Literal["subject_found", "subject_delivered", "env_at"]
    """`subject_found`: a robot found the subject (O_R1; true from that report on);
    `subject_delivered`: a robot of `kind` delivered it to R (O_R2 by a quadrotor, O_R3 by
    bipeds: the letter of the delivery); `env_at`: the environment observation `observation`
    holds at the subject (O_E1 wind, O_E2 untraversable), as the supervisor senses it at a
    found subject (SPEC section 6)."""
    kind: RobotKind | None = None
    """subject_delivered: the robot kind that delivers."""
    observation: Literal["wind", "untraversable"] | None = None
    """env_at: the environment observation."""


PAPER_SUBJECT_PROPOSITIONS: tuple[SubjectPropositionConfig, ...] = (
    SubjectPropositionConfig("found", "subject_found"),
    SubjectPropositionConfig("rescued_quad", "subject_delivered", kind="quadrotor"),
    SubjectPropositionConfig("rescued_biped", "subject_delivered", kind="biped"),
    SubjectPropositionConfig("wind", "env_at", observation="wind"),
    SubjectPropositionConfig("untraversable", "env_at", observation="untraversable"),
)
"""The paper's five atoms as declarations: what every bundled search-and-rescue scenario
declares, and what a scenario without `[[subject_propositions]]` gets."""


@dataclass(frozen=True)
class Scenario:
    name: str = field(metadata=text(MAX_DESCRIPTION_CHARS))
    """Scenario name (file stem)."""
    description: str = field(metadata=text(MAX_DESCRIPTION_CHARS, nonempty=False))
    """One line shown by `sar-viz scenarios`."""
    robots: tuple[RobotConfig, ...] = field(metadata=count(MAX_ROBOTS, "robots"))
    """The team."""
    subjects: tuple[SubjectConfig, ...] = field(metadata=count(MAX_SUBJECTS, "subjects"))
    """Subjects to rescue."""
    seed: int = field(default=0, metadata=int_range(0, MAX_SEED))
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
    planner: PlannerConfig = PlannerConfig()
    geo: GeoConfig = GeoConfig()
    tasks: tuple[TaskConfig, ...] = field(
        default_factory=_default_tasks, metadata=count(MAX_TASKS, "tasks")
    )
    """Robot tasks."""
    observation_tasks: dict[str, tuple[str, ...]] = field(
        default_factory=_default_observation_tasks,
        metadata=_rule(_observation_tasks_problem, f"at most {MAX_TASKS} names per observation"),
    )
    """Robot-centric observation -> names of the tasks it calls for."""
    formulas: dict[str, str] = field(
        default_factory=lambda: dict(DEFAULT_FORMULAS),
        metadata=_rule(_formulas_problem, f"at most {MAX_FORMULAS} formulas, each compiles"),
    )
    """Named scLTL formulas over the observations."""
    regions: tuple[RegionConfig, ...] = field(default=(), metadata=count(MAX_REGIONS, "regions"))
    """Named regions (discs or polygons) for propositions and goto / hold tasks."""
    propositions: tuple[PropositionConfig, ...] = field(
        default=(), metadata=count(MAX_PROPOSITIONS, "propositions"))
    """Declared propositions, the atoms of `mission.formula` (docs/missions.md)."""
    subject_propositions: tuple[SubjectPropositionConfig, ...] = field(
        default=PAPER_SUBJECT_PROPOSITIONS, metadata=count(MAX_PROPOSITIONS,
                                                           "subject propositions"))
    """The atoms of the subjects' `formulas`, each evaluated at the subject whose automaton
    reads it: the paper's five unless the scenario declares its own (docs/missions.md)."""
    items: tuple[ItemConfig, ...] = field(default=(), metadata=count(MAX_ITEMS, "items"))
    """Things carry tasks pick up and deliver (docs/missions.md)."""

    def robots_of(self, kind: str) -> tuple[RobotConfig, ...]:
        return tuple(r for r in self.robots if r.kind == kind)
