"""`frontier`: the candidate with the best belief per metre of travel.

Frontier-based exploration (Yamauchi, "A frontier-based approach for autonomous exploration",
CIRA 1997) sends each robot to the boundary of what it knows; its information-gain variants
rank frontiers by expected gain over travel cost (e.g. González-Baños & Latombe, IJRR 2002).
Here the candidates are the frontier points and the gain is the belief UCB the paper's S_b
uses (mu_b + alpha_b sigma_b, Eq. 12): each due robot, in scenario order, takes

    argmax_t  max(UCB(t), 0) / (|t - p0| + DISTANCE_EPS_M)

over the candidates that are not retired and farther than `reach_m` (as the auction's), and
not already taken this step by an earlier due robot nor held by a robot that is not due. A
negative UCB (the GP mean undershooting) counts as no gain: dividing it by the distance would
rank the farthest candidate best. Ties (e.g. no gain anywhere) go to the nearest candidate, then
to the lowest index. No terrain, no kind weights: the robot's speed does not enter.
"""

from __future__ import annotations

import numpy as np

from sar_viz.planner.policies.baselines.eligibility import eligible_candidates
from sar_viz.planner.policies.protocol import (
    FloatArray,
    PolicySetup,
    SearchContext,
    SearchOutcome,
    SearchTarget,
)

DISTANCE_EPS_M = 1e-3
"""Added to the travel distance so the ratio stays finite at a candidate under the robot (only
reachable when every farther candidate is gone: `reach_m` excludes the near ones)."""


def gain_per_metre(ucb: FloatArray, distance_m: FloatArray) -> FloatArray:
    """max(UCB, 0) / (distance + DISTANCE_EPS_M), per candidate."""
    out: FloatArray = np.maximum(ucb, 0.0) / (distance_m + DISTANCE_EPS_M)
    return out


class FrontierSearch:
    """Frontier exploration (Yamauchi 1997): the best belief UCB per metre of travel."""

    def __init__(self, setup: PolicySetup) -> None:
        del setup  # reads nothing of the scenario: the context has all it needs

    def reset(self, seed: int) -> None:
        """Nothing is kept between calls."""

    def choose(self, context: SearchContext) -> SearchOutcome:
        due = context.due
        if not due:
            return SearchOutcome(())
        cand, cfg = context.candidates, context.assignment
        ucb = np.asarray(context.belief.ucb(cand, cfg.alpha_b), dtype=float).reshape(-1)
        taken = np.zeros(len(cand), dtype=bool)
        for s in context.searchers:
            if not s.due and s.target_index >= 0:
                taken[s.target_index] = True
        targets, scores = [], {}
        for s in due:
            d = cand - s.xy[None, :]
            dist = np.hypot(d[:, 0], d[:, 1])
            ratio = gain_per_metre(ucb, dist)
            allowed = eligible_candidates(cand, s.xy, context.retired, cfg.reach_m)
            if (allowed & ~taken).any():
                allowed &= ~taken
            pool = np.flatnonzero(allowed)
            # best ratio first, then nearest, then lowest index (lexsort: last key is primary)
            index = int(pool[np.lexsort((pool, dist[pool], -ratio[pool]))[0]])
            taken[index] = True
            targets.append(SearchTarget(
                robot_id=s.id, target_m=(float(cand[index, 0]), float(cand[index, 1])),
                candidate_index=index, total=float(ratio[index]), belief=float(ucb[index])))
            scores[s.id] = ratio
        return SearchOutcome(tuple(targets), scores)
