"""The mapping quadrotor's target (paper Sec. V-C): an orbit around the robots carrying its
subject, so the terrain they are about to walk on is sensed ahead of them."""

from __future__ import annotations

import math
from collections.abc import Sequence


def mapping_target(
    center_xy: Sequence[float], radius_m: float, step_index: int
) -> tuple[float, float]:
    """Orbit target of the mapping quadrotor around the carrying bipeds (paper Sec. V-C).

    t = c + r (cos(2 s / pi), sin(2 s / pi)), s the step index. The angle schedule 2 s / pi
    (about 0.64 rad a step, so roughly ten steps a lap) is the paper's as written.
    """
    angle = 2.0 * step_index / math.pi
    return (
        float(center_xy[0]) + radius_m * math.cos(angle),
        float(center_xy[1]) + radius_m * math.sin(angle),
    )
