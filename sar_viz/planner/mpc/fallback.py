"""What a block of the team MPC executes when its solve fails: the plans being executed,
shifted one step, if they still fit, else a safe stop -- each re-simulated through the numpy
twins of the NLP's dynamics, so every plan returned is dynamically consistent."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from sar_viz.planner.mpc.block import simulate_biped, simulate_quad
from sar_viz.planner.mpc.checks import PlanChecks
from sar_viz.planner.mpc.instance import BlockInstance
from sar_viz.planner.mpc.rollouts import Rollouts

CONSISTENCY_TOL_M = 0.3
"""A previous plan is reused as a fallback only if its step 1 is this close to the new state."""


class Fallbacks:
    """The plans being executed, per robot, and the fallback plans made from them."""

    def __init__(self, rollouts: Rollouts, checks: PlanChecks):
        self.rollouts = rollouts
        """The safe stops."""
        self.checks = checks
        """The band and bounds a shifted plan must keep."""
        self.executing: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        """Per robot, the (states 1..N, inputs) of the plan it executes."""

    def clear(self) -> None:
        """Forget the plans being executed."""
        self.executing = {}

    def fall_back(self, blk: BlockInstance, status: str, iterations: int = 0) -> None:
        """The block's plans being executed, shifted one step, if they still fit the measured
        states and keep the block's band and bounds; else a safe stop of the block.

        Either is re-simulated from the measured states through the numpy twins of the NLP's
        dynamics, so the plan returned is always dynamically consistent; it becomes the plan
        being executed, so consecutive failures shift it again. Other blocks are unaffected:
        any plan of a block keeps its robots within their reach, so the band between blocks
        still cannot bind.
        """
        kinds = {rid: slot.kind for rid, slot in zip(blk.robots, blk.nlp.slots, strict=True)}
        prev = {rid: self.executing.pop(rid, None) for rid in blk.robots}
        consistent = all(np.all(np.isfinite(x)) for x in blk.x0.values())
        blk.x0 = {rid: np.nan_to_num(x) for rid, x in blk.x0.items()}
        blk.p = np.nan_to_num(blk.p)
        blk.status, blk.ok, blk.iterations = status, False, iterations
        if consistent and all(
            old is not None and np.linalg.norm(old[0][0, :2] - blk.x0[rid][:2]) <= CONSISTENCY_TOL_M
            for rid, old in prev.items()
        ):
            inputs = {
                rid: np.vstack([old[1][1:],
                                self.rollouts.stop_inputs(kinds[rid], old[0][-1])[:1]])
                for rid, old in prev.items()
                if old is not None
            }
            w = self.pack(blk, inputs)
            if not self.checks.block_violations(blk, w):
                blk.w, blk.fallback = w, "shifted"
                self.set_executing(blk)
                return
        inputs = {rid: self.rollouts.stop_inputs(kinds[rid], blk.x0[rid]) for rid in blk.robots}
        blk.w, blk.fallback = self.pack(blk, inputs), "stop"
        self.set_executing(blk)

    def set_executing(self, blk: BlockInstance) -> None:
        """The block's plan is what its robots execute from now on."""
        for rid, slot in zip(blk.robots, blk.nlp.slots, strict=True):
            self.executing[rid] = (blk.w[slot.w["x"]].copy(), blk.w[slot.w["u"]].copy())

    def pack(self, blk: BlockInstance, inputs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Decision vector of inputs rolled out from the block's states through the numpy
        twins (slacks 0)."""
        models = self.rollouts.models
        w = np.zeros(blk.nlp.n_w)
        for rid, slot in zip(blk.robots, blk.nlp.slots, strict=True):
            us = inputs[rid]
            if slot.kind == "biped":
                xs = simulate_biped(blk.x0[rid], us, blk.wins[rid].gradient, models)
            else:
                xs = simulate_quad(blk.x0[rid], us, models)
            w[slot.w["x"]] = xs
            w[slot.w["u"]] = us
        return w
