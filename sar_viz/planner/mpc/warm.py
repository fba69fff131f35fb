"""Warm starts of the team MPC: each robot's and each biped pair's last iterate (primal and
duals), shifted one step into the next tick's start, so blocks may regroup from tick to tick
and a block whose membership changed starts from its members' previous plans."""

from __future__ import annotations

from collections.abc import Mapping
from types import SimpleNamespace

import numpy as np

from sar_viz.planner.mpc.instance import BlockInstance
from sar_viz.planner.mpc.rollouts import Rollouts

Slice = dict[str, dict[str, np.ndarray]]
"""A robot's or pair's slice of an iterate: `w`, `lam_x` per variable, `lam_g` per row group."""


class WarmStarts:
    """The iterates kept from the last tick, per robot and per biped pair."""

    def __init__(self, rollouts: Rollouts):
        self.rollouts = rollouts
        """The cold-start guesses of robots with nothing kept."""
        self.robots: dict[str, Slice] = {}
        self.pairs: dict[frozenset[str], Slice] = {}

    def clear(self) -> None:
        """Forget everything (the next solve is a cold start)."""
        self.robots, self.pairs = {}, {}

    def is_cold(self, blk: BlockInstance) -> bool:
        """Some robot of the block has no iterate kept."""
        return any(rid not in self.robots for rid in blk.robots)

    def keep_pairs(self, live: set[frozenset[str]]) -> None:
        """Drop the pairs no block holds any more."""
        self.pairs = {k: v for k, v in self.pairs.items() if k in live}

    def remember(self, blk: BlockInstance, raw: SimpleNamespace) -> None:
        """Store the iterate per robot and per biped pair: primal, bound and row multipliers."""
        for rid, slot in zip(blk.robots, blk.nlp.slots, strict=True):
            self.robots[rid] = _take(slot.w, slot.g, raw)
        for pair in blk.nlp.pairs:
            key = frozenset((blk.robots[pair.a], blk.robots[pair.b]))
            self.pairs[key] = _take(pair.w, pair.g, raw)

    def forget(self, blk: BlockInstance) -> None:
        """Drop the block's robots' and pairs' iterates."""
        for rid in blk.robots:
            self.robots.pop(rid, None)
        for pair in blk.nlp.pairs:
            self.pairs.pop(frozenset((blk.robots[pair.a], blk.robots[pair.b])), None)

    def initial_guess(self, blk: BlockInstance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each robot's and pair's previous iterate shifted one step (primal and duals), where
        there is one; else a heuristic rollout (robots) or the slacks it needs (pairs)."""
        nlp, models = blk.nlp, self.rollouts.models
        horizon = models.cfg.horizon
        w0, lam_x0, lam_g0 = np.zeros(nlp.n_w), np.zeros(nlp.n_w), np.zeros(nlp.n_g)
        later = np.minimum(np.arange(horizon) + 1, horizon - 1)
        for rid, slot in zip(blk.robots, nlp.slots, strict=True):
            warm = self.robots.get(rid)
            if warm is not None:
                _put(slot.w, slot.g, warm, later, w0, lam_x0, lam_g0)
                continue
            target = blk.p[slot.p_target]
            if slot.kind == "biped":
                xs, us = self.rollouts.biped(blk.x0[rid], target)
            else:
                xs, us = self.rollouts.quad(blk.x0[rid], target, float(blk.p[slot.p_extra][0]))
                speed2 = np.sum(xs[1:, 3:5] ** 2, axis=1)  # slacks that satisfy the bounds
                w0[slot.w["slack"][:, 0]] = np.maximum(speed2 - models.quad.v_max_mps**2, 0.0)
            w0[slot.w["x"]] = xs[1:]
            w0[slot.w["u"]] = us
            if slot.p_no_go is not None:  # the no-go slacks that satisfy the rows
                planes = blk.p[slot.p_no_go].reshape(3, horizon)
                gap = planes[2] - np.sum(planes[:2].T * xs[1:, :2], axis=1)
                w0[slot.w["no_go_slack"][:, 0]] = np.maximum(gap, 0.0)
        lower2 = (models.cfg.d_lower_m - models.cfg.eps_m) ** 2
        for pair in nlp.pairs:
            key = frozenset((blk.robots[pair.a], blk.robots[pair.b]))
            warm_pair = self.pairs.get(key)
            if warm_pair is not None:
                _put(pair.w, pair.g, warm_pair, later, w0, lam_x0, lam_g0)
                continue
            xa, xb = (w0[nlp.slots[i].w["x"][:, :2]] for i in (pair.a, pair.b))
            d2 = np.sum((xa - xb) ** 2, axis=1)
            # the least slack that satisfies both bounds (one of the two is 0)
            upper2 = blk.ubg[pair.g["band"][:, 1]]
            w0[pair.w["slack"][:, 0]] = np.maximum(np.maximum(lower2 - d2, d2 - upper2), 0.0)
        return w0, lam_x0, lam_g0


def _take(
    w_idx: Mapping[str, np.ndarray], g_idx: Mapping[str, np.ndarray], raw: SimpleNamespace
) -> Slice:
    """A robot's or pair's slice of an iterate: primal and bound multipliers per variable,
    row multipliers per row group (each (N, rows))."""
    return {
        "w": {n: raw.w[i] for n, i in w_idx.items()},
        "lam_x": {n: raw.lam_x[i] for n, i in w_idx.items()},
        "lam_g": {n: raw.lam_g[i] for n, i in g_idx.items()},
    }


def _put(
    w_idx: Mapping[str, np.ndarray],
    g_idx: Mapping[str, np.ndarray],
    warm: Mapping[str, Mapping[str, np.ndarray]],
    later: np.ndarray,
    w0: np.ndarray,
    lam_x0: np.ndarray,
    lam_g0: np.ndarray,
) -> None:
    """Write a stored slice shifted one step: step q takes step q+1, the last one repeats."""
    for n, i in w_idx.items():
        w0[i] = warm["w"][n][later]
        lam_x0[i] = warm["lam_x"][n][later]
    for n, i in g_idx.items():
        lam_g0[i] = warm["lam_g"][n][later]
