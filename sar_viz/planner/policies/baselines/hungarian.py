"""`hungarian`: the optimal one-to-one assignment of the paper's scores among the due robots.

The linear assignment problem -- maximize the summed score with at most one robot per
candidate -- solved exactly by the Hungarian method (Kuhn, "The Hungarian method for the
assignment problem", Naval Research Logistics Quarterly 1955; here SciPy's
`linear_sum_assignment`, a shortest augmenting path variant, Crouse 2016). The scores are the
paper's S = w_b S_b + w_t S_t + w_d S_d (Eq. 12-15) from the auction's own code, with its
eligibility (reach, retired candidates) and bounded mode. Unlike the auction's consensus it
does not look at crossing paths, only at shared targets, and it is optimal for the sum.

Robots that are not due keep their targets; those candidates are excluded for the due robots
(unless that leaves a robot nothing). With more due robots than candidates they can take, the
assignment first matches as many robots as possible to eligible candidates, then maximizes the
sum; a robot left over takes its own best candidate (shared).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from sar_viz.planner.policies.baselines.scored import score_robots
from sar_viz.planner.policies.protocol import (
    FloatArray,
    PolicySetup,
    SearchContext,
    SearchOutcome,
)

IntArray = NDArray[np.intp]


def one_to_one(values: FloatArray) -> IntArray:
    """(R,) the column each row takes in the one-to-one assignment of the (R, T) `values`
    (-inf: a row may not take that column) that first matches as many rows as possible to
    allowed columns, then maximizes their summed value; -1 for a row left without one."""
    n_rows = values.shape[0]
    out = np.full(n_rows, -1, dtype=np.intp)
    allowed = np.isfinite(values)
    cols = np.flatnonzero(allowed.any(axis=0))
    if n_rows == 0 or cols.size == 0:
        return out
    sub, ok = values[:, cols], allowed[:, cols]
    top, span = float(sub[ok].max()), float(np.ptp(sub[ok]))
    # Costs in [0, span] for allowed pairs; a forbidden pair costs more than any assignment's
    # whole spread (n_rows * span), so one more forbidden pair never buys a better sum.
    cost = np.where(ok, top - np.where(ok, sub, top), n_rows * span + 1.0)
    rows, picked = linear_sum_assignment(cost)
    keep = ok[rows, picked]
    out[rows[keep]] = cols[picked[keep]]
    return out


class HungarianSearch:
    """The optimal one-to-one assignment of the paper's scores among the due robots (Kuhn)."""

    def __init__(self, setup: PolicySetup) -> None:
        self.map_cfg = setup.scenario.map
        self.step_s = setup.scenario.mpc.step_s

    def reset(self, seed: int) -> None:
        """Nothing is kept between calls."""

    def choose(self, context: SearchContext) -> SearchOutcome:
        due = context.due
        if not due:
            return SearchOutcome(())
        scored = score_robots(context, due, self.map_cfg, self.step_s)
        eligible = scored.bids.eligible.copy()
        held = [s.target_index for s in context.searchers if not s.due and s.target_index >= 0]
        if held:
            free = eligible.copy()
            free[:, held] = False
            empty = ~free.any(axis=1)
            free[empty] = eligible[empty]  # a robot left nothing may share a held target
            eligible = free
        values = np.where(eligible, scored.scores.total, -np.inf)
        chosen = one_to_one(values)
        left = chosen < 0
        if left.any():
            chosen[left] = np.argmax(values[left], axis=1)
        targets = tuple(scored.target(row, int(index)) for row, index in enumerate(chosen))
        return SearchOutcome(targets, {s.id: scored.scores.total[row]
                                       for row, s in enumerate(due)})
