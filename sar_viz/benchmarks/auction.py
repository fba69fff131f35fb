"""Benchmark of the search assignment (paper Sec. V-A; bounded work per robot).

Paper scale (4 robots x 100 candidates x 15 ellipse samples, keys `spread/<slope>` and
`contested/<slope>`): ms per `assign` call, p50 / p99, and its scoring and consensus phases,
for three slope functions a mission could pass:
- `analytic`: |grad| of a tilt + 9 Gaussian hills, evaluated in closed form (ground-truth-like);
- `gp`: |grad mu| of an RBF GP mean on 200 data points (the terrain map queried directly,
  gradient written as two matrix-vector products);
- `grid`: bilinear lookup in a precomputed 100 x 100 |grad| grid (the map's display product).
Two belief layouts: `spread` (4 belief bumps, as a mission starts) and `contested` (one narrow
bump, which makes every robot bid on the same area so the consensus phase always works).

Large-area scale (`large_area/<layout>/...`): 100 x 100 m, T = 2500, 6 bipeds (0.4 m/s) + 6
quadrotors (1.5 m/s), retarget every 10 steps of 0.4 s, M = 15; slope = bilinear lookup in a
0.25 m |grad| grid; belief UCB = a function of candidate indices (6 bumps, or one narrow bump
next to a bunched team), so the bounded mode evaluates it only where it needs it.

`scaling/<L>m/...`: the same team on L x L maps (T = 100 (L / 20)^2), default budget and the
bounded mode forced on: work per robot (slope points, scored candidates, UCB reads, pair tests)
stays flat as the map grows. `quality/...`: the bounded answer against the full algorithm on the
same instances (identical targets, score gap) and the pair-search cap against no cap.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sar_viz.benchmarks.stats import p50_p99_dict
from sar_viz.config import AssignmentConfig, MapConfig
from sar_viz.grids import bilinear
from sar_viz.planner.auction import (
    AssignmentBudget,
    AssignmentInputs,
    AssignmentResult,
    IntArray,
    SlopeFn,
    UcbSource,
    assign,
    candidate_grid,
)

FloatArray = np.ndarray
Figures = dict[str, object]

_V_MAX = {"biped": 0.4, "quadrotor": 1.5}
_IDS = ("biped_0", "biped_1", "quad_0", "quad_1")
_KINDS = ("biped", "biped", "quadrotor", "quadrotor")
_TEAM_IDS = tuple(f"biped_{k}" for k in range(6)) + tuple(f"quad_{k}" for k in range(6))
_TEAM_KINDS = ("biped",) * 6 + ("quadrotor",) * 6
_FULL = AssignmentBudget(full_below=10**9)
"""Every robot scores every candidate, uncapped pair search: the paper's algorithm at any T."""


# --------------------------------------------------------------------------- terrain, belief


def _hills(rng: np.random.Generator, size_m: float, n_hills: int = 9) -> SlopeFn:
    centres = rng.uniform(0, size_m, (n_hills, 2))
    heights = rng.uniform(-0.6, 1.0, n_hills)
    widths = rng.uniform(1.2, 3.0, n_hills)

    def slope(points: FloatArray) -> FloatArray:
        g = np.tile(np.array([0.02, 0.01]), (len(points), 1))
        for c, h, w in zip(centres, heights, widths, strict=True):
            d = points - c
            e = h * np.exp(-(d**2).sum(axis=1) / (2 * w * w)) / (w * w)
            g -= e[:, None] * d
        out: FloatArray = np.hypot(g[:, 0], g[:, 1])
        return out

    return slope


def _gp_slope(rng: np.random.Generator, size_m: float, n_data: int = 200) -> SlopeFn:
    x = rng.uniform(0, size_m, (n_data, 2))
    ls, sf, sn = 1.75, 0.45, 0.02
    y = rng.normal(0, 0.3, n_data)
    k = sf**2 * np.exp(-((x[:, None] - x[None]) ** 2).sum(axis=2) / (2 * ls**2))
    alpha = np.linalg.solve(k + sn**2 * np.eye(n_data), y - y.mean())
    x_sq = (x**2).sum(axis=1)

    def slope(points: FloatArray) -> FloatArray:
        # grad mu(p) = -sum_i alpha_i k(p, x_i) (p - x_i) / ls^2, written as two mat-vecs.
        d2 = (points**2).sum(axis=1)[:, None] + x_sq[None] - 2.0 * points @ x.T
        ka = sf**2 * np.exp(-np.maximum(d2, 0.0) / (2 * ls**2)) * alpha  # (k, n)
        g = -(points * ka.sum(axis=1)[:, None] - ka @ x) / ls**2
        out: FloatArray = np.hypot(g[:, 0], g[:, 1])
        return out

    return slope


def _grid_slope(size_m: float, analytic: SlopeFn, spacing_m: float) -> SlopeFn:
    """Bilinear lookup in a |grad| table (what `TerrainMap.slope_magnitude_lookup` does)."""
    axis = np.linspace(0, size_m, int(round(size_m / spacing_m)) + 1)
    gx, gy = np.meshgrid(axis, axis, indexing="xy")
    table = np.asarray(analytic(np.column_stack([gx.ravel(), gy.ravel()]))).reshape(gx.shape)

    def slope(points: FloatArray) -> FloatArray:
        return bilinear(axis, axis, table, points)

    return slope


def _ucb_function(
    cand: FloatArray, centres: FloatArray, widths: FloatArray, std: FloatArray
) -> Callable[[IntArray], FloatArray]:
    """mu + 3 sigma with mu = max of Gaussian bumps, sigma per candidate: a belief map's UCB."""

    def ucb(idx: IntArray) -> FloatArray:
        d2 = ((cand[idx][:, None] - centres[None]) ** 2).sum(axis=2)
        out: FloatArray = np.exp(-d2 / (2 * widths**2)).max(axis=1) + 3.0 * std[idx]
        return out

    return ucb


def _instance(
    rng: np.random.Generator,
    cand: FloatArray,
    size_m: float,
    contested: bool,
    n_robots: int,
    n_bumps: int,
    spread_m: float,
) -> tuple[FloatArray, Callable[[IntArray], FloatArray]]:
    """Robot positions and the belief UCB (a function of candidate indices) for one call."""
    if contested:
        # Team bunched together, one narrow belief bump a few metres away: every robot bids on
        # the same spot, so the consensus phase has work on nearly every call.
        home = rng.uniform(spread_m, size_m - spread_m, 2)
        xy = home + rng.uniform(-spread_m / 2, spread_m / 2, (n_robots, 2))
        centres = np.clip(home + rng.uniform(-1.5 * spread_m, 1.5 * spread_m, (1, 2)), 0, size_m)
        widths = rng.uniform(1.0, 2.0, 1)
    else:
        xy = rng.uniform(0, size_m, (n_robots, 2))
        centres = rng.uniform(0, size_m, (n_bumps, 2))
        widths = rng.uniform(1.0, 3.0, n_bumps)
    std = rng.uniform(0.05, 0.3, len(cand))
    return xy, _ucb_function(cand, centres, widths, std)


# --------------------------------------------------------------------------- timing


@dataclass
class _Tally:
    """Timings and work counts over a series of calls."""

    assign_ms: list[float]
    cpu_ms: list[float]
    scoring_ms: list[float]
    consensus_ms: list[float]
    results: list[AssignmentResult]

    @staticmethod
    def new() -> _Tally:
        return _Tally([], [], [], [], [])

    def add(self, ms: tuple[float, float], res: AssignmentResult) -> None:
        assert res.work is not None
        self.assign_ms.append(ms[0])
        self.cpu_ms.append(ms[1])
        self.scoring_ms.append(1e3 * res.work.scoring_s)
        self.consensus_ms.append(1e3 * res.work.consensus_s)
        self.results.append(res)

    def figures(self, kinds: tuple[str, ...], work: bool = True) -> Figures:
        n = len(self.results)
        out: Figures = {
            **p50_p99_dict(self.assign_ms),
            # CPU time of the process during the call: what the call costs, less the waits for
            # a core when other processes share the machine.
            "cpu_p50_ms": float(np.percentile(self.cpu_ms, 50)),
            "cpu_p99_ms": float(np.percentile(self.cpu_ms, 99)),
            "scoring_p50_ms": float(np.percentile(self.scoring_ms, 50)),
            "scoring_p99_ms": float(np.percentile(self.scoring_ms, 99)),
            "consensus_p50_ms": float(np.percentile(self.consensus_ms, 50)),
            "consensus_p99_ms": float(np.percentile(self.consensus_ms, 99)),
            "calls_with_conflict": sum(bool(r.conflicts) for r in self.results) / n,
            "conflicts_per_call": sum(len(r.conflicts) for r in self.results) / n,
            "rounds_per_call": sum(r.rounds_used for r in self.results) / n,
            "round_limit_hits": sum(r.hit_round_limit for r in self.results),
        }
        if not work:
            return out
        works = [r.work for r in self.results if r.work is not None]
        for kind in sorted(set(kinds)):
            rows = [k for k, v in enumerate(kinds) if v == kind]
            out[f"scored_per_{kind}"] = float(
                np.mean([np.mean([w.scored_per_robot[k] for k in rows]) for w in works]))
        searches = sum(w.pair_searches for w in works)
        out.update({
            "mode": works[0].mode if works else "",
            "slope_points_per_call": float(np.mean([w.slope_points for w in works])),
            "ucb_points_per_call": float(np.mean([w.ucb_points for w in works])),
            "pair_searches_per_call": searches / n,
            "pair_tests_per_search": sum(w.pair_tests for w in works) / max(searches, 1),
            "pair_k_largest": max((w.pair_k_largest for w in works), default=0),
            "pair_capped": sum(w.pair_capped for w in works),
            "unresolved_calls": sum(bool(r.unresolved) for r in self.results),
        })
        return out


def _timed(
    ids: tuple[str, ...],
    xy: FloatArray,
    kinds: tuple[str, ...],
    cand: FloatArray,
    ucb: UcbSource,
    slope: SlopeFn,
    cfg: AssignmentConfig,
    rng: np.random.Generator,
    map_cfg: MapConfig,
    budget: AssignmentBudget | None = None,
) -> tuple[tuple[float, float], AssignmentResult]:
    """((wall ms, CPU ms), result) of one `assign` call."""
    c0, t0 = time.process_time(), time.perf_counter()
    res = assign(
        AssignmentInputs(
            ids, xy, kinds, cand, ucb, slope, cfg, _V_MAX, map_cfg=map_cfg, budget=budget,
        ),
        rng,
    )
    return (1e3 * (time.perf_counter() - t0), 1e3 * (time.process_time() - c0)), res


# --------------------------------------------------------------------------- sections


def _paper_scale(repeats: int) -> Figures:
    rng = np.random.default_rng(0)
    map_cfg = MapConfig()
    size_m = map_cfg.size_m[0]
    cfg = AssignmentConfig()
    cand = candidate_grid(map_cfg.size_m, cfg.n_candidates)
    analytic = _hills(rng, size_m)
    slopes = {
        "analytic": analytic,
        "gp": _gp_slope(rng, size_m),
        "grid": _grid_slope(size_m, analytic, size_m / 99),
    }
    out: Figures = {
        "robots": len(_IDS),
        "candidates": len(cand),
        "ellipse_samples": cfg.n_ellipse_samples,
        "repeats": repeats,
    }
    for layout in ("spread", "contested"):
        instances = []
        for _ in range(repeats):
            xy, fn = _instance(rng, cand, size_m, layout == "contested", 4, 4, 4.0)
            instances.append((xy, fn(np.arange(len(cand)))))  # an array, as the mission passes
        for name, slope in slopes.items():
            run_rng = np.random.default_rng(1)
            _timed(_IDS, instances[0][0], _KINDS, cand, instances[0][1], slope, cfg, run_rng,
                   map_cfg)  # warm-up
            tally = _Tally.new()
            for xy, ucb in instances:
                tally.add(*_timed(_IDS, xy, _KINDS, cand, ucb, slope, cfg, run_rng, map_cfg))
            out[f"{layout}/{name}"] = tally.figures(_KINDS, work=False)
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


@dataclass(frozen=True)
class _World:
    size_m: float
    map_cfg: MapConfig
    cfg: AssignmentConfig
    cand: FloatArray
    slope: SlopeFn


def _world(size_m: float, seed: int) -> _World:
    """An L x L map with the paper's hill density and candidate spacing (T = 100 (L/20)^2)."""
    rng = np.random.default_rng(seed)
    scale = (size_m / 20.0) ** 2
    n_t = int(round(100 * scale))
    cfg = AssignmentConfig(n_candidates=n_t)
    map_cfg = MapConfig(size_m=(size_m, size_m))
    analytic = _hills(rng, size_m, int(round(9 * scale)))
    return _World(size_m, map_cfg, cfg, candidate_grid(map_cfg.size_m, n_t),
                  _grid_slope(size_m, analytic, 0.25))


def _team_series(
    world: _World, contested: bool, repeats: int, seed: int, budget: AssignmentBudget | None
) -> _Tally:
    rng = np.random.default_rng(seed)
    n_bumps = max(4, round(6 * (world.size_m / 100.0) ** 2))
    run_rng = np.random.default_rng(1)
    tally = _Tally.new()
    for rep in range(repeats + 1):
        xy, ucb = _instance(rng, world.cand, world.size_m, contested, 12, n_bumps, 8.0)
        ms, res = _timed(_TEAM_IDS, xy, _TEAM_KINDS, world.cand, ucb, world.slope, world.cfg,
                         run_rng, world.map_cfg, budget)
        if rep:  # the first call is a warm-up
            tally.add(ms, res)
    return tally


def _large_area(repeats: int) -> Figures:
    world = _world(100.0, seed=2)
    out: Figures = {"large_area/candidates": len(world.cand), "large_area/robots": 12}
    for layout in ("spread", "contested"):
        tally = _team_series(world, layout == "contested", repeats, 3, None)
        out[f"large_area/{layout}"] = tally.figures(_TEAM_KINDS)
    return out


def _scaling(repeats: int) -> Figures:
    out: Figures = {}
    for size_m in (20.0, 40.0, 60.0, 100.0):
        world = _world(size_m, seed=4)
        for label, budget in (("default", None), ("bounded", AssignmentBudget(full_below=0))):
            tally = _team_series(world, False, repeats, 5, budget)
            tally_c = _team_series(world, True, repeats, 6, budget)
            works = [r.work for r in tally.results if r.work is not None]
            works_c = [r.work for r in tally_c.results if r.work is not None]
            searches = sum(w.pair_searches for w in works_c)
            out[f"scaling/{size_m:g}m/{label}"] = {
                "candidates": len(world.cand),
                "mode": works[0].mode,
                "assign_p50_ms": float(np.percentile(tally.assign_ms, 50)),
                "assign_p50_ms_contested": float(np.percentile(tally_c.assign_ms, 50)),
                "cpu_p50_ms": float(np.percentile(tally.cpu_ms, 50)),
                "cpu_p50_ms_contested": float(np.percentile(tally_c.cpu_ms, 50)),
                "scored_per_biped": float(np.mean([w.scored_per_robot[:6] for w in works])),
                "scored_per_quadrotor": float(np.mean([w.scored_per_robot[6:] for w in works])),
                "slope_points_per_biped": float(np.mean([w.slope_points for w in works])) / 6,
                "ucb_points_per_call": float(np.mean([w.ucb_points for w in works])),
                "pair_tests_per_search_contested":
                    sum(w.pair_tests for w in works_c) / max(searches, 1),
            }
    return out


def _quality(repeats: int) -> Figures:
    """Bounded (default budget) against the full algorithm on the same calls."""
    out: Figures = {}
    variants = {
        "default": None,
        "no_pair_cap": AssignmentBudget(pair_k_max=10**9),
        "far_pool_all": AssignmentBudget(far_pool=None),
        "pair_cap_16": AssignmentBudget(pair_k_max=16),
        "pair_cap_4": AssignmentBudget(pair_k=4, pair_k_max=4),
    }
    for size_m in (60.0, 100.0):
        world = _world(size_m, seed=7)
        for layout in ("spread", "contested"):
            rng = np.random.default_rng(8)
            same = {v: 0 for v in variants}
            gaps: dict[str, list[float]] = {v: [] for v in variants}
            capped = {v: 0 for v in variants}
            for _ in range(repeats):
                xy, ucb = _instance(rng, world.cand, size_m, layout == "contested", 12, 6, 8.0)
                ref = assign(
                    AssignmentInputs(
                        _TEAM_IDS, xy, _TEAM_KINDS, world.cand, ucb, world.slope, world.cfg,
                        _V_MAX, map_cfg=world.map_cfg, budget=_FULL,
                    ),
                    np.random.default_rng(1),
                )
                spread = float(np.sum(np.nanmax(ref.total_scores, axis=1)
                                      - np.nanmin(ref.total_scores, axis=1)))
                for name, budget in variants.items():
                    res = assign(
                        AssignmentInputs(
                            _TEAM_IDS, xy, _TEAM_KINDS, world.cand, ucb, world.slope, world.cfg,
                            _V_MAX, map_cfg=world.map_cfg, budget=budget,
                        ),
                        np.random.default_rng(1),
                    )
                    same[name] += bool(np.array_equal(res.target_index, ref.target_index))
                    exact = ref.total_scores[np.arange(12), res.target_index].sum()
                    gaps[name].append(float(ref.total.sum() - exact) / spread)
                    if res.work is not None:
                        capped[name] += res.work.pair_capped
            for name in variants:
                g = np.array(gaps[name])
                out[f"quality/{size_m:g}m/{layout}/{name}"] = {
                    "identical_targets": same[name] / repeats,
                    # (full - bounded) summed score / summed score range; < 0: bounded better
                    "gap_mean": float(g.mean()),
                    "gap_max": float(g.max()),
                    "gap_min": float(g.min()),
                    "pair_capped_searches": capped[name],
                }
    return out


def run(quick: bool = False) -> Figures:
    """Time `assign` at paper and large-area scale; work per robot vs map size; quality."""
    out: Figures = {"load_avg_1min_at_start": os.getloadavg()[0]}
    out.update(_paper_scale(30 if quick else 300))
    out.update(_large_area(20 if quick else 200))
    out.update(_scaling(5 if quick else 30))
    out.update(_quality(4 if quick else 40))
    out["note"] = (
        "ms per assign call (wall; cpu_* = CPU time of this process); "
        "bounded mode for T > AssignmentBudget.full_below (400); "
        f"quality gaps are fractions of the summed score range (n = {4 if quick else 40})"
    )
    return out


if __name__ == "__main__":  # pragma: no cover - manual use
    import json

    print(json.dumps(run(quick=True), indent=1, default=float))
