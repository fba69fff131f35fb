"""The team of a generated scenario: where the robots start, where R is, and the formulas and
tasks this team can staff.

The robots start in a grid in one corner (chosen by the seed), 1.5 m apart as in the bundled
scenarios (bipeds first: any two bipeds are further apart than d_l - eps = 0.7 m), facing the
map's centre; R is 1 m inside the opposite corner, so every rescue crosses the map.

The specifications are the paper's where the team can staff them, and the part of them it can
staff otherwise (the loader refuses a formula whose tasks the team cannot fill):

| team | formulas | tasks |
|---|---|---|
| >= 2 bipeds, >= 1 quadrotor | S1, S2 alternately (the paper's) | the paper's four |
| >= 2 bipeds, no quadrotor | S2: the bipeds carry | SEARCH, RESCUE_BIPED (no mapping orbit) |
| < 2 bipeds, >= 1 quadrotor | Q: a quadrotor carries | SEARCH, RESCUE_QUAD |
| one biped | FIND: found is the end | SEARCH |
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sar_viz.config import DEFAULT_FORMULAS, RobotConfig, RobotKind, TaskConfig
from sar_viz.generate.options import GenerateOptions

__all__ = ["START_SPACING_M", "Layout", "Specification", "specification", "team_layout"]

START_SPACING_M = 1.5
"""Between neighbouring starts (the bundled scenarios')."""
START_INSET_M = 1.0
"""The first start's distance from both edges of its corner (the bundled scenarios')."""
RESCUE_INSET_M = 1.0
"""R's distance from both edges of the far corner (paper_default: R = (19, 19) on 20 m)."""
HEADING_DECIMALS = 4


@dataclass(frozen=True)
class Layout:
    robots: tuple[RobotConfig, ...]
    rescue_xy_m: tuple[float, float]
    corner: tuple[bool, bool]
    """Whether the start corner is at the far end of x, of y."""

    @property
    def start_centroid(self) -> tuple[float, float]:
        n = len(self.robots)
        return (sum(r.start[0] for r in self.robots) / n, sum(r.start[1] for r in self.robots) / n)


def team_layout(options: GenerateOptions, corner: tuple[bool, bool]) -> Layout:
    """The starts in a grid of ceil(sqrt(n)) columns at the corner, bipeds first; R opposite."""
    w, h = options.size_m
    n = options.bipeds + options.quadrotors
    columns = math.ceil(math.sqrt(n))
    far_x, far_y = corner

    def place(offset: float, far: bool, side: float) -> float:
        return round(side - offset if far else offset, 2)

    robots = []
    for i in range(n):
        kind: RobotKind = "biped" if i < options.bipeds else "quadrotor"
        index = i if kind == "biped" else i - options.bipeds
        x = place(START_INSET_M + START_SPACING_M * (i % columns), far_x, w)
        y = place(START_INSET_M + START_SPACING_M * (i // columns), far_y, h)
        heading = round(math.atan2(h / 2 - y, w / 2 - x), HEADING_DECIMALS)
        robots.append(RobotConfig(id=f"{'biped' if kind == 'biped' else 'quad'}_{index}",
                                  kind=kind, start=(x, y, heading)))
    rescue = (place(RESCUE_INSET_M, not far_x, w), place(RESCUE_INSET_M, not far_y, h))
    return Layout(robots=tuple(robots), rescue_xy_m=rescue, corner=corner)


@dataclass(frozen=True)
class Specification:
    """The formulas the subjects get (in turn), and the tasks and observation map they use
    (None: the loader's defaults, the paper's)."""

    cycle: tuple[str, ...]
    """Subject i gets formula cycle[i % len(cycle)]."""
    formulas: dict[str, str]
    tasks: tuple[TaskConfig, ...] | None
    observation_tasks: dict[str, tuple[str, ...]] | None
    wind_formulas: frozenset[str]
    """Formulas with a wind branch (wind zones over their subjects matter)."""
    why: str
    """One comment line for the file."""


_SEARCH = TaskConfig("SEARCH", "search", 1, None, ("biped", "quadrotor"))
_RESCUE_QUAD = TaskConfig("RESCUE_QUAD", "rescue", 1, 1, ("quadrotor",))
_RESCUE_BIPED = TaskConfig("RESCUE_BIPED", "rescue", 2, 2, ("biped",))
QUAD_FORMULA = "F(found & X rescued_quad)"
"""S1 without its wind branch: a quadrotor carries."""
FIND_FORMULA = "F(found)"
"""A team that cannot carry anyone: the subject is done once found."""


def specification(bipeds: int, quadrotors: int) -> Specification:
    """The paper's S1 / S2 where the team staffs them, else what it can staff (module doc)."""
    if bipeds >= 2 and quadrotors >= 1:
        return Specification(("S1", "S2"), dict(DEFAULT_FORMULAS), None, None,
                             frozenset({"S1"}), "the paper's S1 and S2 in turn, its tasks")
    if bipeds >= 2:
        return Specification(
            ("S2",), {"S2": DEFAULT_FORMULAS["S2"]}, (_SEARCH, _RESCUE_BIPED),
            {"found": ("SEARCH",), "rescued_biped": ("RESCUE_BIPED",)}, frozenset(),
            "no quadrotor: the bipeds carry every subject (S2), with no mapping orbit")
    if quadrotors >= 1:
        return Specification(
            ("Q",), {"Q": QUAD_FORMULA}, (_SEARCH, _RESCUE_QUAD),
            {"found": ("SEARCH",), "rescued_quad": ("RESCUE_QUAD",)}, frozenset(),
            "fewer than 2 bipeds: a quadrotor carries every subject (S1 without wind)")
    return Specification(("FIND",), {"FIND": FIND_FORMULA}, (_SEARCH,), {"found": ("SEARCH",)},
                         frozenset(), "one biped cannot carry: a subject is done once found")
