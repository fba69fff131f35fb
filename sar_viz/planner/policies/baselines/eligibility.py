"""Which candidates a baseline may send a robot to: the auction's rule (`auction.bids.bid`)
for policies that do not score with the auction -- not retired, and farther than `reach_m`
(a nearer one would count as reached at once and trigger an immediate retarget), each rule
dropped for a robot it would leave with nothing."""

from __future__ import annotations

import numpy as np

from sar_viz.planner.policies.protocol import BoolArray, FloatArray


def eligible_candidates(candidates: FloatArray, xy: FloatArray, retired: BoolArray,
                        reach_m: float) -> BoolArray:
    """(T,) the candidates a robot at `xy` may take."""
    d = candidates - np.asarray(xy, dtype=float)[None, :2]
    far: BoolArray = d[:, 0] ** 2 + d[:, 1] ** 2 > reach_m**2
    if not far.any():
        far = np.ones(len(candidates), dtype=bool)
    fresh: BoolArray = far & ~retired
    return fresh if fresh.any() else far
