"""Benchmark of the search assignment: 4 robots x 100 candidates x 15 ellipse samples + consensus.

Figures (ms per `assign` call, p50 / p99) for three slope functions a mission could pass:
- `analytic`: |grad| of a tilt + 9 Gaussian hills, evaluated in closed form (ground-truth-like);
- `gp`: |grad mu| of an RBF GP mean on 200 data points (the terrain map queried directly,
  gradient written as two matrix-vector products);
- `grid`: bilinear lookup in a precomputed 100 x 100 |grad| grid (the map's display product).
Two belief layouts: `spread` (4 belief bumps, as a mission starts) and `contested` (one narrow
bump, which makes every robot bid on the same area so the consensus phase always works).
"""

from __future__ import annotations

import time

import numpy as np

from sar_viz.auction import assign, candidate_grid
from sar_viz.benchmarks.stats import p50_p99_dict
from sar_viz.config import AssignmentConfig, MapConfig

_V_MAX = {"biped": 0.4, "quadrotor": 1.5}
_IDS = ("biped_0", "biped_1", "quad_0", "quad_1")
_KINDS = ("biped", "biped", "quadrotor", "quadrotor")


def _hills(rng: np.random.Generator, size_m: float):
    centres = rng.uniform(0, size_m, (9, 2))
    heights = rng.uniform(-0.6, 1.0, 9)
    widths = rng.uniform(1.2, 3.0, 9)

    def slope(points: np.ndarray) -> np.ndarray:
        d = points[:, None, :] - centres[None]  # (k, 9, 2)
        e = heights * np.exp(-(d**2).sum(axis=2) / (2 * widths**2)) / widths**2
        g = np.array([0.02, 0.01]) - (e[..., None] * d).sum(axis=1)
        return np.hypot(g[:, 0], g[:, 1])

    return slope


def _gp_slope(rng: np.random.Generator, size_m: float, n_data: int = 200):
    x = rng.uniform(0, size_m, (n_data, 2))
    ls, sf, sn = 1.75, 0.45, 0.02
    y = rng.normal(0, 0.3, n_data)
    k = sf**2 * np.exp(-((x[:, None] - x[None]) ** 2).sum(axis=2) / (2 * ls**2))
    alpha = np.linalg.solve(k + sn**2 * np.eye(n_data), y - y.mean())
    x_sq = (x**2).sum(axis=1)

    def slope(points: np.ndarray) -> np.ndarray:
        # grad mu(p) = -sum_i alpha_i k(p, x_i) (p - x_i) / ls^2, written as two mat-vecs.
        d2 = (points**2).sum(axis=1)[:, None] + x_sq[None] - 2.0 * points @ x.T
        ka = sf**2 * np.exp(-np.maximum(d2, 0.0) / (2 * ls**2)) * alpha  # (k, n)
        g = -(points * ka.sum(axis=1)[:, None] - ka @ x) / ls**2
        return np.hypot(g[:, 0], g[:, 1])

    return slope


def _grid_slope(size_m: float, analytic, cells: int = 100):
    axis = np.linspace(0, size_m, cells)
    gx, gy = np.meshgrid(axis, axis, indexing="xy")
    table = analytic(np.column_stack([gx.ravel(), gy.ravel()])).reshape(cells, cells)
    step = size_m / (cells - 1)

    def slope(points: np.ndarray) -> np.ndarray:
        u = np.clip(points / step, 0, cells - 1 - 1e-9)
        i0 = u.astype(int)
        f = u - i0
        ix, iy = i0[:, 0], i0[:, 1]
        fx, fy = f[:, 0], f[:, 1]
        return (
            table[iy, ix] * (1 - fx) * (1 - fy)
            + table[iy, ix + 1] * fx * (1 - fy)
            + table[iy + 1, ix] * (1 - fx) * fy
            + table[iy + 1, ix + 1] * fx * fy
        )

    return slope


def _instance(rng: np.random.Generator, cand: np.ndarray, size_m: float, contested: bool):
    """Robot positions and belief UCB at the candidates for one call."""
    if contested:
        # Team bunched together, one narrow belief bump a few metres away: every robot bids on
        # the same spot, so the consensus phase has work on nearly every call.
        home = rng.uniform(4.0, size_m - 4.0, 2)
        xy = home + rng.uniform(-2.0, 2.0, (4, 2))
        centres = np.clip(home + rng.uniform(-6.0, 6.0, (1, 2)), 0.0, size_m)
        widths = rng.uniform(1.0, 2.0, 1)
    else:
        xy = rng.uniform(0, size_m, (4, 2))
        centres = rng.uniform(0, size_m, (4, 2))
        widths = rng.uniform(1.0, 3.0, 4)
    d2 = ((cand[:, None] - centres[None]) ** 2).sum(axis=2)
    mu = np.exp(-d2 / (2 * widths**2)).max(axis=1)
    std = rng.uniform(0.05, 0.3, len(cand))
    return xy, mu + 3.0 * std  # UCB with alpha_b = 3 (the caller's job in a mission)


def run(quick: bool = False) -> dict:
    """Time `assign` per slope function and belief layout; returns p50 / p99 figures in ms."""
    repeats = 30 if quick else 300
    rng = np.random.default_rng(0)
    map_cfg = MapConfig()
    size_m = map_cfg.size_m[0]
    cfg = AssignmentConfig()
    cand = candidate_grid(map_cfg.size_m, cfg.n_candidates)
    analytic = _hills(rng, size_m)
    slopes = {
        "analytic": analytic,
        "gp": _gp_slope(rng, size_m),
        "grid": _grid_slope(size_m, analytic),
    }
    out: dict = {
        "robots": len(_IDS),
        "candidates": len(cand),
        "ellipse_samples": cfg.n_ellipse_samples,
        "repeats": repeats,
    }
    for layout in ("spread", "contested"):
        instances = [_instance(rng, cand, size_m, layout == "contested") for _ in range(repeats)]
        for name, slope in slopes.items():
            ms, conflicts, with_conflict, rounds, limit = [], 0, 0, 0, 0
            run_rng = np.random.default_rng(1)
            assign(
                _IDS,
                instances[0][0],
                _KINDS,
                cand,
                instances[0][1],
                slope,
                cfg,
                _V_MAX,
                run_rng,
                map_cfg=map_cfg,
            )  # warm-up
            for xy, ucb in instances:
                t0 = time.perf_counter()
                res = assign(
                    _IDS, xy, _KINDS, cand, ucb, slope, cfg, _V_MAX, run_rng, map_cfg=map_cfg
                )
                ms.append(1e3 * (time.perf_counter() - t0))
                conflicts += len(res.conflicts)
                with_conflict += bool(res.conflicts)
                rounds += res.rounds_used
                limit += res.hit_round_limit
            out[f"{layout}/{name}"] = {
                **p50_p99_dict(ms),
                "calls_with_conflict": with_conflict / repeats,
                "conflicts_per_call": conflicts / repeats,
                "rounds_per_call": rounds / repeats,
                "round_limit_hits": limit,
            }
    # The slope function alone, on the 2 bipeds' 2 x 100 x 15 samples: what the map costs.
    pts = rng.uniform(0, size_m, (2 * len(cand) * cfg.n_ellipse_samples, 2))
    for name, slope in slopes.items():
        ms = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            slope(pts)
            ms.append(1e3 * (time.perf_counter() - t0))
        out[f"slope_only/{name}"] = p50_p99_dict(ms)
    return out
