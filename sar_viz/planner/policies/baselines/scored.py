"""The paper's auction phase (Eq. 12-15) for a set of robots, as the score-based baselines
(`greedy`, `hungarian`) share it: the auction's own scores, eligibility and bounded mode, so a
baseline differs from the auction only in how it turns the scores into targets."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sar_viz.config import MapConfig
from sar_viz.planner.auction import AssignmentInputs, unit_disk_samples
from sar_viz.planner.auction.assignment import score
from sar_viz.planner.auction.bids import Bids, bid
from sar_viz.planner.auction.inputs import AssignmentProblem
from sar_viz.planner.auction.scores import AuctionScores
from sar_viz.planner.policies.protocol import FloatArray, SearchContext, Searcher, SearchTarget


@dataclass(frozen=True, eq=False)
class ScoredRobots:
    """The auction phase's result for `robots` (rows follow them)."""

    robots: tuple[Searcher, ...]
    candidates: FloatArray
    """(T, 2) the candidates [m]."""
    scores: AuctionScores
    """S_b, S_t, S_d and S_total, (R, T) each (NaN where the bounded mode did not score)."""
    bids: Bids
    """Which candidates each robot may take (scored, farther than `reach_m`, not retired --
    each rule dropped for a robot it would leave with nothing), and its own best bid."""

    def target(self, row: int, index: int) -> SearchTarget:
        """Robot `row` goes to candidate `index`, with the score terms there."""
        s, c = self.scores, self.candidates[index]
        return SearchTarget(
            robot_id=self.robots[row].id, target_m=(float(c[0]), float(c[1])),
            candidate_index=int(index), total=float(s.total[row, index]),
            belief=float(s.belief[row, index]),
            traversability=float(s.traversability[row, index]),
            time=float(s.time[row, index]))


def score_robots(context: SearchContext, robots: Sequence[Searcher], map_cfg: MapConfig,
                 step_s: float) -> ScoredRobots:
    """Score every candidate for `robots` as the auction does (one unit-disk draw from
    `context.rng`, as one `auction.assign` call takes)."""
    cfg, candidates, belief = context.assignment, context.candidates, context.belief
    problem = AssignmentProblem.of(AssignmentInputs(
        robot_ids=[s.id for s in robots],
        robot_xy=np.array([s.xy for s in robots], dtype=float).reshape(-1, 2),
        robot_kinds=[s.kind for s in robots],
        candidates=candidates,
        belief_ucb=lambda idx: belief.ucb(candidates[idx], cfg.alpha_b),
        slope_magnitude=context.terrain.slope_magnitude_lookup,
        cfg=cfg,
        v_max_by_kind=context.v_max_mps,
        map_cfg=map_cfg,
        step_s=step_s,
        retired=context.retired if cfg.retire_reached else None,
    ))
    scores = score(problem, unit_disk_samples(context.rng, cfg.n_ellipse_samples))
    return ScoredRobots(tuple(robots), problem.candidates, scores, bid(problem, scores))
