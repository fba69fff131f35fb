"""The expanding-square search (IAMSAR Manual Vol. II, search patterns) as a sar_viz plugin.

Each searching robot flies or walks the square spiral of the manual around a *datum*, the most
likely point of the belief map when the robot starts its pattern: legs of one track spacing,
one spacing, two, two, three, three, ... turning 90 degrees after each leg. The track spacing
is twice the robot's detection radius, so neighbouring tracks' sensor swaths touch. Robots
start their squares in different directions (a quarter turn apart, by their order in the team),
so two robots sent to the same datum do not fly the same track. A robot whose square has grown
past the map starts a new one around the belief's current best point.

It reads only what a search policy is given (`SearchContext`): the belief, the candidates,
the robots' states. It keeps, per robot, its datum and how many legs it has flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sar_viz.planner.policies import PolicySetup, SearchContext, SearchOutcome, SearchTarget


@dataclass
class _Pattern:
    datum: tuple[float, float]
    leg: int
    """Legs flown so far (the next waypoint ends leg `leg + 1`)."""
    direction: int
    """The first leg's direction, in quarter turns from east."""


def square_waypoint(datum: tuple[float, float], legs: int, spacing_m: float,
                    direction: int) -> tuple[float, float]:
    """Where the expanding square around `datum` is after `legs` legs: leg k (1-based) is
    ceil(k / 2) spacings long and turns a quarter to the left of the one before."""
    x, y = datum
    for k in range(1, legs + 1):
        length = math.ceil(k / 2) * spacing_m
        heading = (direction + k - 1) % 4
        dx, dy = ((1, 0), (0, 1), (-1, 0), (0, -1))[heading]
        x, y = x + dx * length, y + dy * length
    return x, y


class ExpandingSquare:
    """IAMSAR expanding-square search around the belief's most likely point (a plugin)."""

    def __init__(self, setup: PolicySetup) -> None:
        sc = setup.scenario
        self.size_m = sc.map.size_m
        self.spacing_m = {"biped": 2.0 * sc.sensing.biped_detect_radius_m,
                          "quadrotor": 2.0 * sc.sensing.quad_detect_radius_m}
        self.order = {r.id: i for i, r in enumerate(sc.robots)}
        self.patterns: dict[str, _Pattern] = {}

    def reset(self, seed: int) -> None:
        self.patterns = {}

    def choose(self, context: SearchContext) -> SearchOutcome:
        ucb = context.belief.ucb(context.candidates, context.assignment.alpha_b)
        best = context.candidates[int(np.argmax(ucb))]
        datum = (float(best[0]), float(best[1]))
        sx, sy = self.size_m
        targets = []
        for robot in context.due:
            spacing = self.spacing_m[robot.kind]
            pattern = self.patterns.get(robot.id)
            # A square whose last leg is longer than the map's diagonal covers nothing new.
            if pattern is None or math.ceil((pattern.leg + 1) / 2) * spacing > math.hypot(sx, sy):
                pattern = _Pattern(datum, -1, self.order[robot.id] % 4)  # first: the datum
                self.patterns[robot.id] = pattern
            pattern.leg += 1
            x, y = square_waypoint(pattern.datum, pattern.leg, spacing, pattern.direction)
            targets.append(SearchTarget(robot.id, (min(max(x, 0.0), sx), min(max(y, 0.0), sy))))
        return SearchOutcome(tuple(targets), {s.id: ucb for s in context.searchers})
