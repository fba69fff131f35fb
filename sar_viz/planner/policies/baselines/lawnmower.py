"""`lawnmower`: boustrophedon coverage, one strip of the map per searcher.

The classic coverage pattern (Choset, "Coverage of known spaces: the boustrophedon cellular
decomposition", Autonomous Robots 2000; Galceran & Carreras, "A survey on coverage path
planning for robotics", RAS 2013): back-and-forth lanes spaced so the sensor footprints of
neighbouring lanes touch. For a team the map is cut into one strip per searcher, with widths
proportional to what each robot sweeps per second (footprint diameter x v_max), the usual
capability-weighted area partition for heterogeneous teams (Maza & Ollero, "Multiple UAV
cooperative searching operation using polygon area decomposition and efficient coverage
algorithms", DARS 2007).

Choices where those are silent:
- Strips cut the map's longer side (x on a square map); lanes run across the strip, along
  the other axis, from border to border (a lane ends short of the border by as much as keeps
  the strip's corners inside a footprint: every point of the strip is within a footprint
  radius of its lane path).
- A strip of width w holds n = ceil(w / 2r) lanes at the centres of n equal bands (spacing
  w / n <= 2r, the footprint radius r from the kind's sensing at its nominal height).
- Strips go to the searchers in the order of their positions along the cut (ties by id):
  at reset the scenario's team at its starts, later the searchers where they are when the set
  of searchers changes (a robot left to rescue, or came back). A robot starts its strip at the
  lane end nearest to it, the first time it asks; after the last lane it sweeps back.
- A due robot's target is the next waypoint (a lane end) once it is within `reach_m` of the
  current one, else the current one again (it is due because it held the target
  `retarget_every_steps`). Waypoints are points, not candidates (`candidate_index = -1`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sar_viz.config import Scenario
from sar_viz.kinds import profile
from sar_viz.planner.policies.protocol import (
    FloatArray,
    PolicySetup,
    SearchContext,
    SearchOutcome,
    SearchTarget,
)


@dataclass(frozen=True)
class Strip:
    """One searcher's part of the map: [lo, hi] along the cut axis, the whole other axis."""

    robot_id: str
    lo_m: float
    hi_m: float
    paths: tuple[FloatArray, ...]
    """The four boustrophedon paths through the strip's lanes, (K, 2) waypoints [m] each, one
    per starting corner."""


def sweep_rate(kind: str, scenario: Scenario) -> float:
    """Area a robot of this kind sweeps per second: footprint diameter x v_max [m^2/s]."""
    p = profile(kind)
    return 2.0 * p.sensing(scenario).footprint_radius_m() * p.v_max_mps(scenario)


def cut_axis(size_m: Sequence[float]) -> int:
    """The axis the strips cut: the map's longer one (x on a square map)."""
    return 0 if size_m[0] >= size_m[1] else 1


def strip_paths(lo_m: float, hi_m: float, length_m: float, radius_m: float,
                axis: int) -> tuple[FloatArray, ...]:
    """The boustrophedon waypoints of the strip [lo, hi] x [0, length] (in the cut axis' frame,
    returned as map (x, y)): the four paths, one starting at each corner."""
    width = hi_m - lo_m
    n = max(1, math.ceil(width / (2.0 * radius_m) - 1e-9))
    half_band = width / (2.0 * n)
    lanes = lo_m + half_band * (2.0 * np.arange(n) + 1.0)
    # A lane ends `inset` short of the border: the strip's corner, half_band across, is then
    # exactly a footprint radius from the lane's end.
    inset = min(math.sqrt(max(radius_m**2 - half_band**2, 0.0)), 0.5 * length_m)
    ends = (inset, length_m - inset)
    paths = []
    for lane_order in (lanes, lanes[::-1]):
        for first in (0, 1):
            pts = []
            for k, u in enumerate(lane_order):
                a, b = (ends[first], ends[1 - first]) if k % 2 == 0 else (
                    ends[1 - first], ends[first])
                pts += [(u, a), (u, b)]
            uv = np.array(pts, dtype=float)
            paths.append(uv if axis == 0 else uv[:, ::-1].copy())
    return tuple(paths)


def split_strips(size_m: Sequence[float], robots: Sequence[tuple[str, str, FloatArray]],
                 scenario: Scenario) -> dict[str, Strip]:
    """One strip per robot (id, kind, xy), widths proportional to the robots' sweep rates, in
    the order of their positions along the cut (ties by id)."""
    axis = cut_axis(size_m)
    span, length = float(size_m[axis]), float(size_m[1 - axis])
    ordered = sorted(robots, key=lambda r: (float(r[2][axis]), r[0]))
    rates = np.array([sweep_rate(kind, scenario) for _, kind, _ in ordered])
    edges = np.concatenate([[0.0], np.cumsum(rates) / rates.sum() * span])
    edges[-1] = span
    strips = {}
    for k, (rid, kind, _) in enumerate(ordered):
        radius = profile(kind).sensing(scenario).footprint_radius_m()
        lo, hi = float(edges[k]), float(edges[k + 1])
        strips[rid] = Strip(rid, lo, hi, strip_paths(lo, hi, length, radius, axis))
    return strips


@dataclass
class Sweep:
    """A robot's progress along its strip."""

    strip: Strip
    tour: FloatArray | None = None
    """Its waypoints there and back, (K, 2), cyclic (None: not started)."""
    index: int = 0


class LawnmowerSearch:
    """Boustrophedon coverage (Choset 2000): one strip per searcher, lanes a footprint apart."""

    def __init__(self, setup: PolicySetup) -> None:
        self.scenario = setup.scenario
        self.size_m = setup.scenario.map.size_m
        self.sweeps: dict[str, Sweep] = {}

    def reset(self, seed: int) -> None:
        """Strips for the scenario's team at its starts (every robot searches at first)."""
        self._split([(r.id, r.kind, np.array(r.start[:2], dtype=float))
                     for r in self.scenario.robots])

    def _split(self, robots: Sequence[tuple[str, str, FloatArray]]) -> None:
        strips = split_strips(self.size_m, robots, self.scenario) if robots else {}
        self.sweeps = {rid: Sweep(strip) for rid, strip in strips.items()}

    def choose(self, context: SearchContext) -> SearchOutcome:
        if {s.id for s in context.searchers} != set(self.sweeps):
            self._split([(s.id, s.kind, s.xy) for s in context.searchers])
        reach = context.assignment.reach_m
        targets = []
        for s in context.due:
            xy = self._next_waypoint(self.sweeps[s.id], s.xy, reach)
            targets.append(SearchTarget(robot_id=s.id, target_m=xy))
        return SearchOutcome(tuple(targets))

    @staticmethod
    def _next_waypoint(sweep: Sweep, xy: FloatArray, reach_m: float) -> tuple[float, float]:
        if sweep.tour is None:
            paths = sweep.strip.paths
            start = int(np.argmin([np.hypot(*(p[0] - xy)) for p in paths]))
            path = paths[start]
            sweep.tour = np.vstack([path, path[-2:0:-1]])  # there and back
            sweep.index = 0
        tour = sweep.tour
        for _ in range(len(tour)):  # past every waypoint already within reach
            if float(np.hypot(*(tour[sweep.index] - xy))) >= reach_m:
                break
            sweep.index = (sweep.index + 1) % len(tour)
        point = tour[sweep.index]
        return (float(point[0]), float(point[1]))

