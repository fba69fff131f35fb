"""What `assign` returns: per robot its target and score terms, and the whole (R, T) score
matrices for display (`AssignmentResult`)."""

from __future__ import annotations

from dataclasses import dataclass

from sar_viz.config import KindWeights
from sar_viz.planner.auction.aliases import BoolArray, FloatArray, IntArray
from sar_viz.planner.auction.budget import AssignmentWork
from sar_viz.planner.auction.conflicts import ResolvedConflict
from sar_viz.record import ConflictCounts


@dataclass(frozen=True, eq=False)
class RobotAssignment:
    """One robot's target and the score terms there (raw, unweighted; see `weights`)."""

    robot_id: str
    """Robot id."""
    kind: str
    """`biped` or `quadrotor`."""
    target_index: int
    """Chosen candidate."""
    target_xy: tuple[float, float]
    """Its position [m]."""
    total: float
    """S_total there."""
    belief: float
    """S_b there (unweighted)."""
    traversability: float
    """S_t there (unweighted)."""
    time: float
    """S_d there (unweighted)."""
    weights: KindWeights
    """Weights used."""


@dataclass(frozen=True, eq=False)
class AssignmentResult:
    """Output of `assign`. Rows follow `robot_ids`; columns follow `candidates`. In the bounded
    mode the (R, T) score matrices hold NaN at the candidates a robot did not score (`scored`)."""

    robot_ids: tuple[str, ...]
    """Searching robots, in the order given."""
    robot_kinds: tuple[str, ...]
    """Their kinds."""
    candidates: FloatArray
    """(T, 2) candidate targets [m]."""
    target_index: IntArray
    """(R,) chosen candidate per robot, after consensus."""
    target_xy: FloatArray
    """(R, 2) chosen target per robot [m]."""
    auction_target_index: IntArray
    """(R,) each robot's own best bid before the consensus phase."""
    total: FloatArray
    """(R,) S_total at the chosen target."""
    belief: FloatArray
    """(R,) S_b at the chosen target (unweighted)."""
    traversability: FloatArray
    """(R,) S_t at the chosen target (unweighted; 0 where not computed)."""
    time: FloatArray
    """(R,) S_d at the chosen target (unweighted)."""
    weights: tuple[KindWeights, ...]
    """Weights used per robot."""
    total_scores: FloatArray
    """(R, T) S_total, for display."""
    belief_scores: FloatArray
    """(R, T) S_b."""
    traversability_scores: FloatArray
    """(R, T) S_t (zeros for robots with w_t = 0 or with traversability off)."""
    time_scores: FloatArray
    """(R, T) S_d."""
    eligible: BoolArray
    """(R, T) candidates a robot may take (scored, and farther than `reach_m`, see `assign`)."""
    conflicts: tuple[ResolvedConflict, ...]
    """Conflicts resolved by the consensus phase, in order."""
    unresolved: tuple[tuple[str, str], ...]
    """Pairs still in conflict at the end: no conflict-free pair of targets existed, the round
    limit was hit, or the consensus phase is off (then: every conflict of the auction result)."""
    rounds_used: int
    """Consensus rounds that found at least one conflict (0: the auction was conflict-free)."""
    hit_round_limit: bool
    """True when `max_rounds` rounds ran and conflicts were left (they are in `unresolved`)."""
    conflict_free: bool
    """No two final segments intersect."""
    scored: BoolArray | None = None
    """(R, T) candidates with an exact S_total (all True in the full mode)."""
    work: AssignmentWork | None = None
    """Counts and timings of this call."""
    bid_conflicts: tuple[tuple[int, int], ...] = ()
    """Row pairs whose bids conflict (the auction's targets, before the consensus phase)."""

    def conflict_counts(self) -> ConflictCounts:
        """This call's conflicts: those of the bids by kind, the pairs re-assigned, the rounds."""
        bids = self.auction_target_index
        same = sum(1 for i, j in self.bid_conflicts if bids[i] == bids[j])
        return ConflictCounts(same_target=same, crossing=len(self.bid_conflicts) - same,
                              resolved=len(self.conflicts), rounds=self.rounds_used)

    def for_robot(self, robot_id: str) -> RobotAssignment:
        i = self.robot_ids.index(robot_id)
        return RobotAssignment(
            robot_id=robot_id,
            kind=self.robot_kinds[i],
            target_index=int(self.target_index[i]),
            target_xy=(float(self.target_xy[i, 0]), float(self.target_xy[i, 1])),
            total=float(self.total[i]),
            belief=float(self.belief[i]),
            traversability=float(self.traversability[i]),
            time=float(self.time[i]),
            weights=self.weights[i],
        )
