"""The consensus phase (paper Sec. V-A2): rounds over the conflicting pairs, each given the best
pair of targets free of conflicts (`sar_viz.planner.auction.pairs`), until none is left."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sar_viz.planner.auction.aliases import FloatArray, IntArray
from sar_viz.planner.auction.bids import Bids
from sar_viz.planner.auction.inputs import AssignmentProblem
from sar_viz.planner.auction.pairs import PairStats, best_pair, ranked_candidates
from sar_viz.planner.auction.segments import conflicting_pairs, segments_intersect

_CONFLICT_SAME_TARGET = "same_target"
_CONFLICT_CROSSING = "crossing"


@dataclass(frozen=True)
class ResolvedConflict:
    """One conflicting pair handled by the consensus phase."""

    round: int
    """Consensus round (1-based) in which the pair was resolved."""
    robots: tuple[str, str]
    """Ids of the two robots."""
    robot_indices: tuple[int, int]
    """Their rows in the result's arrays."""
    reason: str
    """`same_target` or `crossing` (segments intersect or touch)."""
    old_targets: tuple[int, int]
    """Candidate indices before the resolution."""
    new_targets: tuple[int, int]
    """Candidate indices after it."""
    score_before: float
    """S_total of robot a + robot b at the old targets."""
    score_after: float
    """...and at the new ones."""
    relaxed: bool
    """True when no pair was free of the other robots' segments too, so only the pair's own
    conflict was removed (the paper's rule); the other robots' conflicts are left to later
    rounds."""


def run_consensus(
    robot_xy: FloatArray,
    candidates: FloatArray,
    scores: FloatArray,
    targets_in: ArrayLike,
    max_rounds: int,
    ids: Sequence[str],
    pair_k: int,
    pair_k_max: int | None,
    stats: PairStats,
) -> tuple[IntArray, list[ResolvedConflict], list[tuple[int, int]], int, bool]:
    """`consensus` on arrays already in shape, its pair searches tallied in `stats`."""
    ranked = ranked_candidates(scores)
    counter = stats.conflict_tests if stats.conflict_tests is not None else [0]
    targets = np.array(targets_in, dtype=np.intp)
    resolved: list[ResolvedConflict] = []
    rounds_used = 0
    hit_limit = False
    while True:
        pairs = conflicting_pairs(robot_xy, candidates[targets], counter)
        if rounds_used == 0:
            stats.bid_conflicts = tuple(pairs)
        if not pairs:
            break
        if rounds_used >= max_rounds:
            hit_limit = True
            break
        rounds_used += 1
        changed = False
        for i, j in pairs:
            p, t = robot_xy, candidates[targets]
            if not segments_intersect(p[i], t[i], p[j], t[j]):
                continue  # cleared by an earlier resolution this round
            relaxed = False
            best = best_pair(i, j, robot_xy, candidates, ranked, targets, True,
                             pair_k, pair_k_max, stats)
            if best is None:
                relaxed = True
                best = best_pair(i, j, robot_xy, candidates, ranked, targets, False,
                                 pair_k, pair_k_max, stats)
            if best is None:
                continue
            old = (int(targets[i]), int(targets[j]))
            reason = _CONFLICT_SAME_TARGET if old[0] == old[1] else _CONFLICT_CROSSING
            targets[i], targets[j] = best
            changed = changed or best != old
            resolved.append(
                ResolvedConflict(
                    round=rounds_used,
                    robots=(ids[i], ids[j]),
                    robot_indices=(i, j),
                    reason=reason,
                    old_targets=old,
                    new_targets=(int(best[0]), int(best[1])),
                    score_before=float(scores[i, old[0]] + scores[j, old[1]]),
                    score_after=float(scores[i, best[0]] + scores[j, best[1]]),
                    relaxed=relaxed,
                )
            )
        if not changed:
            break  # what is left cannot be resolved
    unresolved = conflicting_pairs(robot_xy, candidates[targets], counter)
    return targets, resolved, unresolved, rounds_used, hit_limit


def consensus(
    robot_xy: ArrayLike,
    candidates: ArrayLike,
    scores: ArrayLike,
    targets: ArrayLike,
    max_rounds: int,
    robot_ids: Sequence[str] | None = None,
    *,
    pair_k: int = 16,
    pair_k_max: int | None = None,
) -> tuple[IntArray, list[ResolvedConflict], list[tuple[int, int]], int, bool]:
    """Consensus phase (paper Sec. V-A2) on initial `targets` -> (targets, resolved, unresolved
    index pairs, rounds_used, hit_round_limit). `scores` (R, T) holds -inf where a robot may not go.

    A round lists the conflicting pairs (i < j, lexicographic) of the current assignment and
    walks them in order, skipping pairs an earlier resolution already cleared. A pair gets the
    best pair of targets that is conflict-free with itself AND with every other robot's current
    segment (so a resolution never adds a conflict and a round usually ends conflict-free); if no
    such pair exists, the paper's rule (conflict-free with each other only) is used; if even that
    is impossible (e.g. two robots on the same spot, whose segments always touch) the pair stays
    unresolved. Rounds repeat until no conflict is left, a round changes nothing, or `max_rounds`.
    The pair search is that of `best_pair`: exact unless `pair_k_max` caps it.
    """
    p = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    ids = list(robot_ids) if robot_ids is not None else [str(k) for k in range(n)]
    return run_consensus(p, np.asarray(candidates, dtype=float).reshape(-1, 2),
                      np.asarray(scores, dtype=float), targets, max_rounds, ids, pair_k,
                      pair_k_max, PairStats())


@dataclass(frozen=True, eq=False)
class ConsensusOutcome:
    """The targets after the consensus phase, and how they were reached."""

    targets: IntArray
    """(R,) each robot's candidate."""
    resolved: tuple[ResolvedConflict, ...]
    """The conflicts resolved, in order."""
    unresolved: tuple[tuple[int, int], ...]
    """Row pairs still in conflict at the end."""
    rounds_used: int
    """Rounds that found at least one conflict."""
    hit_round_limit: bool
    """`max_rounds` rounds ran and conflicts were left."""
    stats: PairStats
    """Tallies of the pair searches and conflict tests."""
    bid_conflicts: tuple[tuple[int, int], ...] = ()
    """Row pairs whose bids conflict, before the consensus phase."""


def resolve_conflicts(problem: AssignmentProblem, bids: Bids) -> ConsensusOutcome:
    """The consensus phase on the auction's bids (`consensus`); with it switched off (or one
    robot) the bids stand and their conflicts are reported. The pair search is exact in the
    full mode and capped at `pair_k_max` in the bounded one."""
    p, cand, cfg = problem.robot_xy, problem.candidates, problem.cfg
    stats = PairStats(conflict_tests=[0])
    if cfg.conflict_resolution and problem.n_robots > 1:
        targets, resolved, unresolved, rounds, hit_limit = run_consensus(
            p, cand, bids.consensus_scores, bids.targets, cfg.max_rounds, problem.ids,
            problem.budget.pair_k, None if problem.full else problem.budget.pair_k_max, stats)
    else:
        targets = bids.targets.copy()
        resolved, rounds, hit_limit = [], 0, False
        unresolved = conflicting_pairs(p, cand[targets], stats.conflict_tests)
        stats.bid_conflicts = tuple(unresolved)
    return ConsensusOutcome(targets=targets, resolved=tuple(resolved),
                            unresolved=tuple(unresolved), rounds_used=rounds,
                            hit_round_limit=hit_limit, stats=stats,
                            bid_conflicts=stats.bid_conflicts)
