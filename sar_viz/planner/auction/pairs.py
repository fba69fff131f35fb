"""The consensus phase's pair search (paper Sec. V-A2): the best conflict-free pair of targets
for two conflicting robots, walking each robot's candidates best first and stopping at the
first K x K block a bound certifies (exactly the T x T argmax unless `pair_k_max` caps it)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sar_viz.planner.auction.aliases import FloatArray, IntArray
from sar_viz.planner.auction.segments import segments_intersect_many


@dataclass
class PairStats:
    """Mutable tallies of the pair searches of one consensus phase."""

    searches: int = 0
    tests: int = 0
    k_largest: int = 0
    capped: int = 0
    conflict_tests: list[int] | None = None
    bid_conflicts: tuple[tuple[int, int], ...] = ()
    """The conflicting pairs of the first round: those of the auction's bids."""


def ranked_candidates(scores: FloatArray) -> list[tuple[IntArray, FloatArray]]:
    """Per robot: its finite-score candidates best first (ties: lower index first), and scores."""
    out = []
    for row in scores:
        idx = np.flatnonzero(np.isfinite(row))
        order = idx[np.argsort(-row[idx], kind="stable")]
        out.append((order, row[order]))
    return out


class Survivors:
    """One robot's ranked candidates whose segments keep clear of the other robots' segments,
    found lazily: the ranking is walked in chunks and only as far as the search asks, so the
    tests grow with the K needed, not with the robot's candidate count."""

    def __init__(
        self, order: IntArray, scores: FloatArray, p: FloatArray, candidates: FloatArray,
        pk: FloatArray, tk: FloatArray, stats: PairStats,
    ) -> None:
        self.order, self.scores, self.p, self.candidates = order, scores, p, candidates
        self.pk, self.tk, self.stats = pk, tk, stats
        self.walked = 0 if len(pk) else len(order)
        self.idx: list[IntArray] = [] if len(pk) else [order]
        self.val: list[FloatArray] = [] if len(pk) else [scores]
        self.count = 0 if len(pk) else len(order)

    def take(self, n: int) -> tuple[IntArray, FloatArray, bool]:
        """At least n survivors (fewer when the ranking is exhausted), best first, and whether
        the ranking is exhausted (then these are all of them)."""
        while self.count < n and self.walked < len(self.order):
            chunk = max(2 * (n - self.count), 16)
            sl = slice(self.walked, self.walked + chunk)
            cand_idx = self.order[sl]
            blocked = segments_intersect_many(
                self.p, self.candidates[cand_idx][:, None, :], self.pk[None], self.tk[None]
            ).any(axis=1)
            self.stats.tests += len(cand_idx) * len(self.pk)
            keep = ~np.asarray(blocked)
            self.idx.append(cand_idx[keep])
            self.val.append(self.scores[sl][keep])
            self.count += int(keep.sum())
            self.walked += len(cand_idx)
        if len(self.idx) > 1:
            self.idx, self.val = [np.concatenate(self.idx)], [np.concatenate(self.val)]
        idx = self.idx[0] if self.idx else np.zeros(0, dtype=np.intp)
        val = self.val[0] if self.val else np.zeros(0)
        return idx, val, self.walked >= len(self.order)


def best_pair(
    i: int,
    j: int,
    robot_xy: FloatArray,
    candidates: FloatArray,
    ranked: Sequence[tuple[IntArray, FloatArray]],
    targets: IntArray,
    avoid_others: bool,
    pair_k: int,
    pair_k_max: int | None,
    stats: PairStats,
) -> tuple[int, int] | None:
    """argmax over (a, b) in T x T of S_i[a] + S_j[b] among conflict-free pairs, or None.

    With `avoid_others`, both new segments must also keep clear of every other robot's current
    segment, so a resolution never creates a conflict. The candidates that pass that test are
    walked best first (`Survivors`), and the pair search runs over the top K x K of them,
    K = pair_k, 2 pair_k, ... With s_i^(K) the (K+1)-th best surviving score of i, no pair outside
    the top K x K is worth more than max(s_i^(K) + s_j^(0), s_i^(0) + s_j^(K)); once the best
    pair inside that does not clash beats that bound strictly, every pair of maximal value lies
    inside, and the smallest (a, b) among them is exactly what the argmax over the flattened
    T x T array returns. `pair_k_max` (None: no cap) stops the doubling once a conflict-free
    pair has been found; the best pair inside is then returned without that certificate.
    """
    stats.searches += 1
    pi, pj = robot_xy[i], robot_xy[j]
    others = [k for k in range(robot_xy.shape[0]) if k not in (i, j)] if avoid_others else []
    pk, tk = robot_xy[others], candidates[targets[others]]
    walk_i = Survivors(*ranked[i], pi, candidates, pk, tk, stats)
    walk_j = Survivors(*ranked[j], pj, candidates, pk, tk, stats)
    k = pair_k if pair_k_max is None else min(pair_k, pair_k_max)
    while True:
        # k + 1 survivors each: the (k+1)-th bounds everything outside the top k.
        a_all, sa_all, done_i = walk_i.take(k + 1)
        b_all, sb_all, done_j = walk_j.take(k + 1)
        n_i, n_j = len(a_all), len(b_all)
        if n_i == 0 or n_j == 0:
            return None
        ki, kj = min(k, n_i), min(k, n_j)
        a_idx, b_idx = a_all[:ki], b_all[:kj]
        # (ki, kj): segment p_i -> t_a against p_j -> t_b; a shared target touches, so it counts.
        clash = segments_intersect_many(
            pi, candidates[a_idx][:, None, :], pj, candidates[b_idx][None, :, :]
        )
        stats.tests += ki * kj
        stats.k_largest = max(stats.k_largest, ki, kj)
        value = np.where(clash, -np.inf, sa_all[:ki, None] + sb_all[None, :kj])
        v = float(value.max())
        bound = -math.inf
        if ki < n_i:
            bound = max(bound, float(sa_all[ki] + sb_all[0]))
        if kj < n_j:
            bound = max(bound, float(sa_all[0] + sb_all[kj]))
        complete = ki == n_i and kj == n_j and done_i and done_j
        certified = v > bound or complete
        # The cap stops the doubling only once a conflict-free pair is in hand: a capped search
        # may miss the best pair, never a feasible one.
        capped = pair_k_max is not None and k >= pair_k_max and math.isfinite(v)
        if certified or capped:
            if not certified:
                stats.capped += 1
            if not math.isfinite(v):
                return None
            a, b = np.nonzero(value == v)
            ca, cb = a_idx[a], b_idx[b]
            first = int(np.lexsort((cb, ca))[0])
            return int(ca[first]), int(cb[first])
        k = 2 * k if pair_k_max is None or k >= pair_k_max else min(2 * k, pair_k_max)
