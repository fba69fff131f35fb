"""`assign`: the search assignment of paper Sec. V-A in four calls -- score the candidates
(auction phase, Eq. 12-15), bid, resolve the conflicts (consensus phase), report."""

from __future__ import annotations

import time

import numpy as np

from sar_viz.planner.auction.aliases import FloatArray
from sar_viz.planner.auction.bids import Bids, bid
from sar_viz.planner.auction.bounded import bounded_sets, score_bounded_sets
from sar_viz.planner.auction.budget import AssignmentWork
from sar_viz.planner.auction.conflicts import ConsensusOutcome, resolve_conflicts
from sar_viz.planner.auction.ellipse import unit_disk_samples
from sar_viz.planner.auction.inputs import AssignmentInputs, AssignmentProblem
from sar_viz.planner.auction.result import AssignmentResult
from sar_viz.planner.auction.scores import AuctionScores, score_every_candidate


def assign(inputs: AssignmentInputs, rng: np.random.Generator) -> AssignmentResult:
    """Auction + consensus for the searching robots (paper Sec. V-A, SPEC section 5).

    `rng`: exactly one `unit_disk_samples(rng, cfg.n_ellipse_samples)` draw is taken from it,
    the only randomness of the call. Raises ValueError for inputs that do not fit together
    (see `AssignmentProblem.of`).
    """
    t_start = time.perf_counter()
    problem = AssignmentProblem.of(inputs)
    unit_disk = unit_disk_samples(rng, problem.cfg.n_ellipse_samples)
    # Auction phase (Sec. V-A1): score terms (Eq. 12-15), then each robot's bid.
    scores = score(problem, unit_disk)
    bids = bid(problem, scores)
    t_scored = time.perf_counter()
    # Consensus phase (Sec. V-A2): conflicting pairs get the best conflict-free targets.
    outcome = resolve_conflicts(problem, bids)
    t_end = time.perf_counter()
    return _result(problem, scores, bids, outcome, t_scored - t_start, t_end - t_scored)


def score(problem: AssignmentProblem, unit_disk: FloatArray) -> AuctionScores:
    """The auction phase's scores (paper Eq. 12-15): every candidate in the full mode, each
    robot's bounded set otherwise (`sar_viz.planner.auction.bounded`)."""
    if problem.full:
        return score_every_candidate(problem, unit_disk)
    return score_bounded_sets(problem, bounded_sets(problem), unit_disk)


def _result(
    problem: AssignmentProblem,
    scores: AuctionScores,
    bids: Bids,
    outcome: ConsensusOutcome,
    scoring_s: float,
    consensus_s: float,
) -> AssignmentResult:
    ids, targets, stats = problem.ids, outcome.targets, outcome.stats
    rr = np.arange(problem.n_robots)
    work = AssignmentWork(
        mode="full" if problem.full else "bounded",
        scored_per_robot=tuple(int(v) for v in scores.scored.sum(axis=1)),
        slope_points=scores.slope_points,
        ucb_points=int(problem.ucb.read.sum()),
        pair_searches=stats.searches,
        pair_tests=stats.tests,
        pair_k_largest=stats.k_largest,
        pair_capped=stats.capped,
        conflict_tests=stats.conflict_tests[0] if stats.conflict_tests else 0,
        scoring_s=scoring_s,
        consensus_s=consensus_s,
    )
    return AssignmentResult(
        robot_ids=ids,
        robot_kinds=problem.kinds,
        candidates=problem.candidates,
        target_index=targets,
        target_xy=problem.candidates[targets],
        auction_target_index=bids.targets,
        total=scores.total[rr, targets],
        belief=scores.belief[rr, targets],
        traversability=scores.traversability[rr, targets],
        time=scores.time[rr, targets],
        weights=problem.effective_weights,
        total_scores=scores.total,
        belief_scores=scores.belief,
        traversability_scores=scores.traversability,
        time_scores=scores.time,
        eligible=bids.eligible,
        conflicts=outcome.resolved,
        unresolved=tuple((ids[i], ids[j]) for i, j in outcome.unresolved),
        rounds_used=outcome.rounds_used,
        hit_round_limit=outcome.hit_round_limit,
        conflict_free=not outcome.unresolved,
        scored=scores.scored,
        work=work,
        bid_conflicts=outcome.bid_conflicts,
    )
