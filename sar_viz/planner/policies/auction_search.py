"""`auction`: the paper's consensus-based auction (Sec. V-A), the default search policy.

Every searcher scores the candidates (Eq. 12-15) and bids on its best; conflicting pairs are
re-assigned by the consensus phase (`sar_viz.planner.auction`). Robots that are not due keep
their targets: each is the only candidate it may take, so the consensus plans around it.
"""

from __future__ import annotations

from sar_viz.planner import auction
from sar_viz.planner.policies.protocol import (
    PolicySetup,
    SearchContext,
    SearchOutcome,
    SearchTarget,
)


class AuctionSearch:
    """The paper's consensus-based auction (Sec. V-A): score, bid, resolve conflicts."""

    def __init__(self, setup: PolicySetup) -> None:
        self.map_cfg = setup.scenario.map
        self.step_s = setup.scenario.mpc.step_s

    def reset(self, seed: int) -> None:
        """Nothing is kept between calls."""

    def choose(self, context: SearchContext) -> SearchOutcome:
        cfg, searchers, candidates = context.assignment, context.searchers, context.candidates
        belief = context.belief
        result = auction.assign(auction.AssignmentInputs(
            robot_ids=[s.id for s in searchers],
            robot_xy=[s.xy for s in searchers],
            robot_kinds=[s.kind for s in searchers],
            candidates=candidates,
            # only where the auction needs it (bounded mode scores a bounded set per robot)
            belief_ucb=lambda idx: belief.ucb(candidates[idx], cfg.alpha_b),
            slope_magnitude=context.terrain.slope_magnitude_lookup,
            cfg=cfg,
            v_max_by_kind=context.v_max_mps,
            map_cfg=self.map_cfg,
            step_s=self.step_s,
            retired=context.retired if cfg.retire_reached else None,
            keep={s.id: s.target_index for s in searchers if not s.due},
        ), context.rng)
        targets = tuple(
            SearchTarget(
                robot_id=s.id,
                target_m=(float(result.target_xy[i][0]), float(result.target_xy[i][1])),
                candidate_index=int(result.target_index[i]),
                total=float(result.total[i]),
                belief=float(result.belief[i]),
                traversability=float(result.traversability[i]),
                time=float(result.time[i]),
            )
            for i, s in enumerate(searchers) if s.due)
        return SearchOutcome(targets, {s.id: result.total_scores[i]
                                       for i, s in enumerate(searchers)})
