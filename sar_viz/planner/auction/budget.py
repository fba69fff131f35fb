"""Bounds on the work of one `assign` call (`AssignmentBudget`) and what a call did
(`AssignmentWork`): the counts that must stay flat as the map grows."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AssignmentBudget:
    """Bounds on the work per robot of `assign`, so a tick stays bounded on large maps. The
    defaults leave T <= 400 (every bundled 20-40 m scenario) exactly as the paper's algorithm,
    bit for bit."""

    full_below: int = 400
    """T <= this: every robot scores every candidate and the pair search is exact (uncapped).
    Above it the bounded mode runs. 400 keeps the paper's T = 100 and the 40 m maps' T <= 400
    exact while their full cost is still small (6 bipeds x 400 x 15 look-ups ~ 2 ms)."""
    reach_periods: float = 3.0
    """Local reach = reach_periods x v_max x retarget_every_steps x step_s [m] (at least two
    candidate spacings, so the ring around the robot is always scored). A robot re-decides every
    period, so a target beyond a few periods' travel is re-evaluated long before it is reached;
    its fine traversability differences matter less than belief and time, which the cheap bound
    ranks exactly. Three periods: 4.8 m for a 0.4 m/s biped (about 18 candidates on a 2 m grid),
    18 m for a 1.5 m/s quadrotor, on a 4 s period (10 steps of 0.4 s)."""
    n_far: int = 32
    """Candidates beyond the local reach that a robot with w_t > 0 scores exactly: the best by
    the cheap bound w_b S_b + w_d S_d. Robots with w_t = 0 (or traversability off) score every
    candidate of the far pool: their exact score IS the cheap bound."""
    far_pool: int | None = 400
    """Far candidates come from a coarse sub-grid of the candidates with at most this many
    points (every s-th column and row), so a callable `belief_ucb` is evaluated only at the local
    reaches and this pool; None: every candidate (needs the UCB at all T)."""
    pair_k: int = 16
    """First K of the consensus pair search (each robot's K best candidates); doubled until the
    bound certifies the answer."""
    pair_k_max: int = 64
    """Largest K in the bounded mode, once a conflict-free pair is found (until then K keeps
    doubling, so a feasible pair is never missed); the answer of a search stopped here without
    a certificate is the best pair within the top K (counted in `AssignmentWork.pair_capped`).
    Full mode: no cap, so the pair search always equals the T x T one."""

    def __post_init__(self) -> None:
        for name, least in (("full_below", 0), ("n_far", 0), ("pair_k", 1), ("pair_k_max", 1)):
            value = getattr(self, name)
            if value < least:
                raise ValueError(f"AssignmentBudget.{name}: must be >= {least}, got {value}")
        if not self.reach_periods > 0.0:
            raise ValueError(f"AssignmentBudget.reach_periods: must be > 0, got "
                             f"{self.reach_periods}")
        if self.far_pool is not None and self.far_pool < 1:
            raise ValueError(f"AssignmentBudget.far_pool: must be >= 1 or None, got "
                             f"{self.far_pool}")


@dataclass(frozen=True)
class AssignmentWork:
    """What one `assign` call did: the counts that must stay flat as the map grows."""

    mode: str
    """`full` (every robot scores every candidate) or `bounded`."""
    scored_per_robot: tuple[int, ...]
    """Candidates with an exact S_total per robot."""
    slope_points: int
    """Points passed to `slope_magnitude` (M per traversability-scored candidate)."""
    ucb_points: int
    """Candidates at which the belief UCB was read (or evaluated, for a callable)."""
    pair_searches: int
    """Consensus pair searches (one per resolution attempt, two when relaxed)."""
    pair_tests: int
    """Segment-pair tests inside them (K_i x K_j, plus each top-K segment against the others)."""
    pair_k_largest: int
    """Largest K a pair search needed."""
    pair_capped: int
    """Searches that stopped at `pair_k_max` without a certificate of optimality."""
    conflict_tests: int
    """Exact segment tests in conflict detection (the pairs whose bounding boxes overlap)."""
    scoring_s: float
    """Wall time of the auction phase [s]."""
    consensus_s: float
    """Wall time of the consensus phase [s]."""
