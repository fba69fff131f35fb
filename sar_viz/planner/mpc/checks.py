"""The team MPC's plan checks in numpy: the distance band between every two bipeds and the state
bounds over the horizon, whatever block (or fallback) planned them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sar_viz.config import BipedConfig, MPCConfig, QuadrotorConfig
from sar_viz.planner.mpc.instance import BlockInstance

VIOLATION_TOL_M = 1e-3
"""A band or state bound exceeded by more than this (after slack) marks a plan infeasible."""


@dataclass(frozen=True)
class PlanChecks:
    """What a plan of this team must keep (paper Sec. VI: the band; SPEC section 2: bounds)."""

    cfg: MPCConfig
    """The band d_l, d_u, eps."""
    biped: BipedConfig
    """Biped velocity bounds."""
    quad: QuadrotorConfig
    """Quadrotor speed bound."""
    biped_ids: tuple[str, ...]
    """The team's bipeds, in order."""
    quad_ids: tuple[str, ...]
    """The team's quadrotors, in order."""

    def violations(
        self, states: Mapping[str, np.ndarray], carrying: set[frozenset[str]]
    ) -> tuple[list[str], float]:
        """Band and state-bound violations of a plan over steps 1..N, checked in numpy, between
        every two bipeds present in `states` (whatever block planned them)."""
        cfg, out, worst = self.cfg, [], 0.0
        bipeds = [b for b in self.biped_ids if b in states]
        for i, a in enumerate(bipeds):
            for b in bipeds[i + 1 :]:
                d = np.linalg.norm(states[a][1:, :2] - states[b][1:, :2], axis=1)
                lo = float(np.max((cfg.d_lower_m - cfg.eps_m) - d))
                hi = float(np.max(d - (cfg.d_upper_m + cfg.eps_m)))
                if lo > VIOLATION_TOL_M:
                    out.append(f"band_lower:{a}|{b}")
                if frozenset((a, b)) in carrying and hi > VIOLATION_TOL_M:
                    out.append(f"band_upper:{a}|{b}")
                else:
                    hi = 0.0
                worst = max(worst, lo, hi)
        for rid in bipeds:
            v = states[rid][1:, 3]
            if np.any(v > self.biped.v_max_mps + VIOLATION_TOL_M) or np.any(
                v < self.biped.v_min_mps - VIOLATION_TOL_M
            ):
                out.append(f"velocity:{rid}")
        for rid in self.quad_ids:
            if rid in states:
                speed = np.linalg.norm(states[rid][1:, 3:5], axis=1)
                if np.any(speed > self.quad.v_max_mps + VIOLATION_TOL_M):
                    out.append(f"speed:{rid}")
        return out, max(worst, 0.0)

    def block_violations(self, blk: BlockInstance, w: np.ndarray) -> list[str]:
        """`violations` of the block's robots planned by the decision vector `w`."""
        states = {
            rid: np.vstack([blk.x0[rid][None, :], w[slot.w["x"]]])
            for rid, slot in zip(blk.robots, blk.nlp.slots, strict=True)
        }
        return self.violations(states, blk.carrying)[0]
