"""`random`: a uniformly random candidate for each due robot.

The null baseline of search and coverage studies (random search / random waypoint): what any
informed policy must beat. Each due robot, in scenario order, draws one candidate uniformly
among those that are not retired and farther than `reach_m` (the auction's rule, each dropped
when it would leave nothing), with one `integers` draw from the mission's generator
(`context.rng`): a mission is reproducible by its seed. Two robots may draw the same one.
"""

from __future__ import annotations

import numpy as np

from sar_viz.planner.policies.baselines.eligibility import eligible_candidates
from sar_viz.planner.policies.protocol import (
    PolicySetup,
    SearchContext,
    SearchOutcome,
    SearchTarget,
)


class RandomSearch:
    """A uniformly random non-retired candidate per due robot (the null baseline)."""

    def __init__(self, setup: PolicySetup) -> None:
        del setup  # reads nothing of the scenario

    def reset(self, seed: int) -> None:
        """Nothing is kept: the draws come from the mission's generator."""

    def choose(self, context: SearchContext) -> SearchOutcome:
        cand, cfg = context.candidates, context.assignment
        targets = []
        for s in context.due:
            pool = np.flatnonzero(eligible_candidates(cand, s.xy, context.retired, cfg.reach_m))
            index = int(pool[context.rng.integers(pool.size)])
            targets.append(SearchTarget(
                robot_id=s.id, target_m=(float(cand[index, 0]), float(cand[index, 1])),
                candidate_index=index))
        return SearchOutcome(tuple(targets))
