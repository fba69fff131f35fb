"""Search-target assignment: auction scores + consensus conflict resolution (paper Sec. V-A).

Auction phase: every searching robot scores candidate targets t (paper Eq. 12-15, SPEC
section 5) and bids on its best one:

    S_b(t) = mu_b(t) + alpha_b sigma_b(t)                   belief UCB (caller supplies it)
    S_t(t) = -mean_M |grad mu_e| - alpha_t std_M |grad mu_e|  over M ellipse samples
    S_d(t) = -|t - p0| / v_max
    S(t)   = w_b S_b + w_t S_t + w_d S_d                    weights per robot kind

Consensus phase: two robots conflict when their robot-to-target segments intersect (closed
segments: touching, shared endpoints -- hence also the same target -- and collinear overlaps all
count). A conflicting pair is given the pair of targets with the highest summed score among the
conflict-free pairs; this repeats until no conflict is left or `max_rounds` is hit.

Work per robot is bounded, so large teams on large maps stay real time (`AssignmentBudget`):
- Scoring. With T <= `full_below` every robot scores every candidate (the paper's algorithm).
  Above it a robot scores exactly the candidates within the distance it covers in a few
  re-targeting periods, found by index arithmetic on the candidate grid, plus the `n_far` best
  far ones by a cheap upper bound (w_b S_b + w_d S_d: S_t <= 0, so leaving it out can only
  overrate a candidate). Only those get the M ellipse slope look-ups.
- Consensus. The pair search walks each robot's candidates best first and stops at the first K
  (doubling from `pair_k`) for which a bound proves that no pair outside the top K can beat the
  best conflict-free pair inside it; the answer is then exactly that of the T x T search. In the
  bounded mode K stops at `pair_k_max`. Conflicts are detected only among robots whose segments'
  bounding boxes overlap (a sweep along x).

Everything here is a pure function of its arguments; the only randomness is one draw of
unit-disk samples from the caller's `numpy.random.Generator` per `assign` call.

The modules, in the order `assign` runs them: `inputs` (what a call takes, checked),
`candidates` (the candidate grid and its index arithmetic), `ellipse` (the sampling ellipses),
`scores` (the score terms; the full mode), `bounded` (the bounded mode), `bids`, `segments`
(conflict geometry), `pairs` (the pair search), `conflicts` (the consensus rounds), `result`;
`budget` holds the bounds and the work counts, `assignment` the entry point `assign`.
"""

from sar_viz.planner.auction.aliases import (
    BoolArray,
    FloatArray,
    IntArray,
    SlopeFn,
    UcbFn,
    UcbSource,
)
from sar_viz.planner.auction.assignment import assign
from sar_viz.planner.auction.budget import AssignmentBudget, AssignmentWork
from sar_viz.planner.auction.candidates import GridIndex, candidate_grid
from sar_viz.planner.auction.conflicts import ResolvedConflict, consensus
from sar_viz.planner.auction.ellipse import (
    ELLIPSE_MIN_SEMI_MAJOR_M,
    ellipse_axes,
    ellipse_samples,
    unit_disk_samples,
)
from sar_viz.planner.auction.inputs import AssignmentInputs
from sar_viz.planner.auction.result import AssignmentResult, RobotAssignment
from sar_viz.planner.auction.scores import (
    belief_scores,
    time_scores,
    total_scores,
    traversability_scores,
)
from sar_viz.planner.auction.segments import (
    conflict_matrix,
    conflicting_pairs,
    segments_intersect,
    segments_intersect_many,
)

__all__ = [
    "ELLIPSE_MIN_SEMI_MAJOR_M",
    "AssignmentBudget",
    "AssignmentInputs",
    "AssignmentResult",
    "AssignmentWork",
    "BoolArray",
    "FloatArray",
    "GridIndex",
    "IntArray",
    "ResolvedConflict",
    "RobotAssignment",
    "SlopeFn",
    "UcbFn",
    "UcbSource",
    "assign",
    "belief_scores",
    "candidate_grid",
    "conflict_matrix",
    "conflicting_pairs",
    "consensus",
    "ellipse_axes",
    "ellipse_samples",
    "segments_intersect",
    "segments_intersect_many",
    "time_scores",
    "total_scores",
    "traversability_scores",
    "unit_disk_samples",
]
