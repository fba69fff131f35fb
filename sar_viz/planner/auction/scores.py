"""The auction phase's score terms (paper Eq. 12-15, SPEC section 5), and the paper's auction
itself: every robot scores every candidate (`score_every_candidate`).

    S_b(t) = mu_b(t) + alpha_b sigma_b(t)                   belief UCB (caller supplies it)
    S_t(t) = -mean_M |grad mu_e| - alpha_t std_M |grad mu_e|  over M ellipse samples
    S_d(t) = -|t - p0| / v_max
    S(t)   = w_b S_b + w_t S_t + w_d S_d                    weights per robot kind
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sar_viz.config import KindWeights
from sar_viz.planner.auction.aliases import BoolArray, FloatArray, SlopeFn
from sar_viz.planner.auction.ellipse import ellipse_samples
from sar_viz.planner.auction.inputs import AssignmentProblem


@dataclass(frozen=True, eq=False)
class AuctionScores:
    """Every robot's score terms at the candidates, (R, T) each (NaN where a robot did not
    score a candidate: the bounded mode's, see `scored`)."""

    belief: FloatArray
    """S_b (unweighted)."""
    traversability: FloatArray
    """S_t (unweighted; 0 for robots with w_t = 0 or with traversability off)."""
    time: FloatArray
    """S_d (unweighted)."""
    total: FloatArray
    """S_total with each robot's effective weights."""
    distance: FloatArray
    """|t - p0| [m]."""
    scored: BoolArray
    """Candidates with an exact S_total."""
    slope_points: int
    """Points passed to the slope function."""


def belief_scores(belief_ucb: ArrayLike, n_robots: int) -> FloatArray:
    """S_b (paper Eq. 12): the belief UCB at each candidate, the same for every robot -> (R, T)."""
    ucb = np.asarray(belief_ucb, dtype=float)
    return np.broadcast_to(ucb, (n_robots, ucb.shape[0])).copy()


def slope_stats(samples: FloatArray, slope_magnitude: SlopeFn, alpha_t: float) -> FloatArray:
    """-mean - alpha_t std of |slope| over the last-but-one axis of samples (..., M, 2)."""
    lead, m = samples.shape[:-2], samples.shape[-2]
    n = int(np.prod(lead, dtype=np.int64)) * m
    slopes = np.asarray(slope_magnitude(samples.reshape(-1, 2)), dtype=float)
    if slopes.shape != (n,):
        raise ValueError(f"slope_magnitude must return shape ({n},), got {slopes.shape}")
    slopes = slopes.reshape(*lead, m)
    out: FloatArray = -slopes.mean(axis=-1) - alpha_t * slopes.std(axis=-1)
    return out


def traversability_scores(
    samples: FloatArray, slope_magnitude: SlopeFn, alpha_t: float
) -> FloatArray:
    """S_t (paper Eq. 13): -mean - alpha_t std of |slope| over the M samples -> (R, T).

    `samples` is (R, T, M, 2); the slope function is called once on all R*T*M points. The std is
    the population std (ddof = 0) of the M values, as the paper's "std of the M slopes".
    """
    r, t = samples.shape[0], samples.shape[1]
    if r == 0:
        return np.zeros((0, t))
    return slope_stats(samples, slope_magnitude, alpha_t)


def time_scores(robot_xy: ArrayLike, candidates: ArrayLike, v_max_mps: ArrayLike) -> FloatArray:
    """S_d (paper Eq. 14): -|t - p0| / v_max per robot -> (R, T)."""
    d = np.asarray(candidates, dtype=float)[None, :, :] - np.asarray(robot_xy, dtype=float)[:, None]
    out: FloatArray = -np.hypot(d[..., 0], d[..., 1]) / np.asarray(v_max_mps, dtype=float)[:, None]
    return out


def total_scores(
    s_b: FloatArray, s_t: FloatArray, s_d: FloatArray, weights: Sequence[KindWeights]
) -> FloatArray:
    """S_total = w_b S_b + w_t S_t + w_d S_d with each robot's weights (paper Eq. 15) -> (R, T)."""
    w = np.array([[k.w_b, k.w_t, k.w_d] for k in weights], dtype=float).reshape(-1, 3)
    out: FloatArray = w[:, 0:1] * s_b + w[:, 1:2] * s_t + w[:, 2:3] * s_d
    return out


def score_every_candidate(problem: AssignmentProblem, unit_disk: FloatArray) -> AuctionScores:
    """Every robot scores every candidate: the paper's auction (T <= `full_below`)."""
    p, cand, cfg = problem.robot_xy, problem.candidates, problem.cfg
    n_r, n_t = p.shape[0], cand.shape[0]
    if n_r:
        problem.ucb.need(np.arange(n_t))
    s_b = belief_scores(problem.ucb.values, n_r)
    s_d = time_scores(p, cand, problem.v_max)
    s_t = np.zeros((n_r, n_t))
    rows = ([k for k, w in enumerate(problem.weights) if w.w_t > 0.0]
            if cfg.traversability else [])
    points = 0
    if rows:
        samples = ellipse_samples(p[rows], cand, unit_disk, cfg.ellipse_width_ratio)
        if problem.map_cfg is not None:
            hi = np.array(problem.map_cfg.size_m, dtype=float)
            samples = np.clip(samples, 0.0, hi)
        s_t[rows] = traversability_scores(samples, problem.slope_magnitude, cfg.alpha_t)
        points = len(rows) * n_t * unit_disk.shape[0]
    total = total_scores(s_b, s_t, s_d, problem.effective_weights)
    distance = np.hypot(*(cand[None, :, :] - p[:, None, :]).transpose(2, 0, 1))
    return AuctionScores(belief=s_b, traversability=s_t, time=s_d, total=total,
                         distance=distance, scored=np.ones((n_r, n_t), dtype=bool),
                         slope_points=points)
