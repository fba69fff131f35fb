"""Which robots the team MPC must plan together (SPEC section 7): the blocks of the team's NLP.

Robots are coupled only through the biped distance band (paper Sec. VI): its upper bound holds
inside a carrying pair, its lower bound (collision avoidance) between any two bipeds. Quadrotors
are coupled to nothing. Two bipeds whose planned paths cannot come within `d_l - eps` of each
other over the horizon, whatever plans they choose, have a lower-band row that no feasible plan
can make active: the team's problem then separates exactly into the blocks below.

The bound uses the biped model's reach: one LIP step moves the CoM by
`dx = sinh(bD)/b v + (1 - cosh(bD)) u_f` along its heading (paper Eq. 1), with the foot
placement `u_f` and the velocities before and after the step inside their bounds. Its largest
`|dx|` over those bounds, summed over the horizon, is how far a biped can get from where it
stands; two bipeds farther apart than both reaches plus `d_l - eps` (plus a margin for the
solver's constraint tolerance) cannot violate the band within the horizon.

Pure numpy: no solver here.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping

import numpy as np

from sar_viz.config import BipedConfig, MPCConfig
from sar_viz.kinds.dynamics import lip_coefficients

COUPLING_MARGIN_M = 0.05
"""Added to the coupling distance: covers the solver's constraint tolerance on the dynamics
(1e-4 per row) many times over, and the plant's own rounding."""
COUPLING_HYSTERESIS_M = 0.5
"""Bipeds planned together last tick stay together until this much beyond the coupling
distance: keeping them together is always exact, and it stops a pair at the threshold from
splitting and merging every tick (each change costs the block its warm start of the band)."""


def step_reach_m(v0_mps: float, biped: BipedConfig, step_s: float) -> float:
    """Largest |CoM displacement| of one LIP step from velocity v0 with the foot placement and
    the next velocity inside their bounds [m] (0 if no placement keeps the next velocity in
    bounds: then the bound on the next step is the foot bound alone)."""
    sh_b, ch, b_sh = lip_coefficients(biped, step_s)
    # the next velocity ch v0 - b_sh u_f in [v_min, v_max] bounds u_f (b_sh > 0)
    lo = max(biped.foot_min_m, (ch * v0_mps - biped.v_max_mps) / b_sh)
    hi = min(biped.foot_max_m, (ch * v0_mps - biped.v_min_mps) / b_sh)
    if lo > hi:  # no placement reaches the velocity bounds in one step (v0 far out of them)
        lo, hi = biped.foot_min_m, biped.foot_max_m
    # dx is linear in u_f: the extremes are at the ends of the interval
    return float(max(abs(sh_b * v0_mps + (1.0 - ch) * u) for u in (lo, hi)))


@functools.lru_cache(maxsize=16)
def steady_step_reach_m(biped: BipedConfig, step_s: float) -> float:
    """Largest |dx| of a step that starts with a velocity inside the bounds [m].

    `max |dx|` over the polygon {v, u_f, next velocity in bounds} is attained at a vertex; the
    vertices' velocities are the bounds and the four crossings of a foot bound with a bound of
    the next velocity, so `step_reach_m` at those (clipped) velocities is exact.
    """
    _, ch, b_sh = lip_coefficients(biped, step_s)
    vs = [biped.v_min_mps, biped.v_max_mps]
    for foot in (biped.foot_min_m, biped.foot_max_m):
        for v_next in (biped.v_min_mps, biped.v_max_mps):
            vs.append(float(np.clip((v_next + b_sh * foot) / ch, biped.v_min_mps,
                                    biped.v_max_mps)))
    return max(step_reach_m(v, biped, step_s) for v in vs)


def horizon_reach_m(v0_mps: float, biped: BipedConfig, cfg: MPCConfig) -> float:
    """How far a biped's planned CoM can get from where it stands within the horizon [m]."""
    first = step_reach_m(v0_mps, biped, cfg.step_s)
    return first + (cfg.horizon - 1) * steady_step_reach_m(biped, cfg.step_s)


def biped_blocks(
    positions_xy: Mapping[str, np.ndarray],
    velocities_mps: Mapping[str, float],
    carrying: Iterable[frozenset[str]],
    biped: BipedConfig,
    cfg: MPCConfig,
    previous: Mapping[str, frozenset[str]] | None = None,
) -> list[tuple[str, ...]]:
    """The bipeds' blocks: connected components of the graph whose edges are the carrying pairs
    and the pairs that could violate the lower band within the horizon.

    `positions_xy` gives the order (blocks and their members follow it). `previous` maps a
    biped to its block of last tick (for the hysteresis). A biped whose state is not finite is
    a block of its own (its solve falls back).
    """
    ids = list(positions_xy)
    finite = {b: bool(np.all(np.isfinite(positions_xy[b])))
              and bool(np.isfinite(velocities_mps[b])) for b in ids}
    reach = {b: horizon_reach_m(float(velocities_mps[b]), biped, cfg) if finite[b] else 0.0
             for b in ids}
    lower_m = cfg.d_lower_m - cfg.eps_m + COUPLING_MARGIN_M
    parent = {b: b for b in ids}

    def root(b: str) -> str:
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        return b

    def join(a: str, b: str) -> None:
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[max(ra, rb, key=ids.index)] = min(ra, rb, key=ids.index)

    for pair in carrying:
        a, b = sorted(pair, key=ids.index)
        if a in parent and b in parent and finite[a] and finite[b]:
            join(a, b)
    xy = {b: np.asarray(positions_xy[b], dtype=float)[:2] for b in ids if finite[b]}
    live = [b for b in ids if finite[b]]
    for i, a in enumerate(live):
        for b in live[i + 1 :]:
            limit = reach[a] + reach[b] + lower_m
            if previous is not None and previous.get(a) is not None and previous.get(a) == (
                previous.get(b)
            ):
                limit += COUPLING_HYSTERESIS_M
            if float(np.hypot(*(xy[a] - xy[b]))) < limit:
                join(a, b)
    groups: dict[str, list[str]] = {}
    for b in ids:
        groups.setdefault(root(b), []).append(b)
    return [tuple(members) for members in groups.values()]
