"""`greedy`: each due robot takes its own best candidate by the paper's score, no consensus.

Greedy (myopic) assignment -- every agent maximizes its own utility with no coordination -- is
the standard lower reference for market-based multi-robot task allocation (Gerkey & Mataric,
"A formal analysis and taxonomy of task allocation in multi-robot systems", IJRR 2004). The
score is the paper's S = w_b S_b + w_t S_t + w_d S_d (Eq. 12-15), computed by the auction's
own code with its eligibility (reach, retired candidates) and bounded mode: this is the paper's
auction with the consensus phase removed (`conflict_resolution = false`), for the due robots
only. Two robots may take the same candidate, or cross.
"""

from __future__ import annotations

from sar_viz.planner.policies.baselines.scored import score_robots
from sar_viz.planner.policies.protocol import (
    PolicySetup,
    SearchContext,
    SearchOutcome,
)


class GreedySearch:
    """Each due robot takes its best-scoring candidate (the paper's S, Eq. 15); no consensus."""

    def __init__(self, setup: PolicySetup) -> None:
        self.map_cfg = setup.scenario.map
        self.step_s = setup.scenario.mpc.step_s

    def reset(self, seed: int) -> None:
        """Nothing is kept between calls."""

    def choose(self, context: SearchContext) -> SearchOutcome:
        due = context.due
        if not due:
            return SearchOutcome(())
        scored = score_robots(context, due, self.map_cfg, self.step_s)
        targets = tuple(scored.target(row, int(index))
                        for row, index in enumerate(scored.bids.targets))
        return SearchOutcome(targets, {s.id: scored.scores.total[row]
                                       for row, s in enumerate(due)})
