"""GP timings: the exact GP at mission scale, and the local-GP maps at growing n and map size.

Exact `GaussianProcess` (n = 2000 random points on the 20 x 20 m map): incremental add of 20
points, removal of 20 points (recent / random indices, the two ends of the cost range of
`GaussianProcess.remove`), the 100 x 100 grid products (mean, std, slope) on a tracked grid,
its first from-scratch computation, and pointwise predictions.

Local maps (`sar_viz.estimator.maps.TerrainMap` on `sar_viz.estimator.localgp.LocalGP`), keys
`local_*`: for a 20 m map (n = 300 and 1200; its cell bound is 1600) and a 100 m map (n = 300,
3000, 30000),
the n samples one per 0.5 m cell, uniform over the map except a 2.5 m corridor around a robot
walking 0.16 m a step: adding 20 samples around the robot (`add20`, a footprint of new cells,
window builds included), and the mean
plus gradient at 100 points around it (`query100`, what the MPC asks). The exact GP at n = 3000
is measured the same way for comparison (`exact_n3000`), and the peak memory of a 100 m map
holding 40000 points (`mem40000`, tracemalloc, with the bytes of each structure).
"""

from __future__ import annotations

import time
import tracemalloc
from collections.abc import Callable

import numpy as np

from sar_viz.benchmarks.stats import p50_p99
from sar_viz.config import MapConfig, TerrainGPConfig
from sar_viz.estimator.gp import GaussianProcess
from sar_viz.estimator.maps import TerrainMap

N_POINTS = 2000
BATCH = 20
GRID = 100
SIZE_M = 20.0


def _ms(samples_s: list[float]) -> tuple[float, float]:
    return p50_p99([1e3 * float(v) for v in samples_s])


def _terrain(xy: np.ndarray) -> np.ndarray:
    z: np.ndarray = 0.4 * np.sin(xy[:, 0] / 2.0) * np.cos(xy[:, 1] / 3.0) + 0.02 * xy[:, 0]
    return z


def _walk(size_m: float, steps: int, rng: np.random.Generator) -> np.ndarray:
    """A robot's positions, 0.16 m a step along a straight line across the map."""
    a = np.array([0.3, 0.3]) * size_m
    b = np.array([0.7, 0.6]) * size_m
    t = np.minimum(np.arange(steps) * 0.16 / np.linalg.norm(b - a), 1.0)
    path: np.ndarray = a + t[:, None] * (b - a)
    return path


def _local_map(size_m: float, n: int, rng: np.random.Generator,
               avoid: np.ndarray | None = None) -> TerrainMap:
    """A terrain map with n samples, one per cell, uniform over the map except within 2.5 m of
    the points `avoid` (the walk: the robot senses new cells)."""
    cfg = TerrainGPConfig(n_initial_samples=0)
    tm = TerrainMap(cfg, MapConfig(size_m=(size_m, size_m), rescue_xy_m=(size_m - 1, size_m - 1)),
                    backend="local")
    ncell = int(size_m / cfg.cell_m)
    ij = np.stack(np.meshgrid(np.arange(ncell), np.arange(ncell)), axis=-1).reshape(-1, 2)
    centres = (ij + 0.5) * cfg.cell_m
    if avoid is not None:
        far = np.ones(len(ij), dtype=bool)
        for p in avoid[:: max(1, len(avoid) // 50)]:
            far &= np.linalg.norm(centres - p, axis=1) > 2.5
        ij = ij[far]
    cells = ij[rng.choice(len(ij), size=min(n, len(ij)), replace=False)]
    xy = (cells + rng.uniform(0, 1, cells.shape)) * cfg.cell_m
    tm.initialize(xy, _terrain(xy) + 0.02 * rng.normal(size=len(xy)))
    return tm


def _time_walk(walk: np.ndarray, rng: np.random.Generator,
               add: Callable[[np.ndarray, np.ndarray], object],
               query: Callable[[np.ndarray], object]) -> tuple[list[float], list[float]]:
    """Along the walk: add 20 samples within 1.5 m of each point, then query 100 points within
    2 m of it; the wall times [s] of each add and each query."""
    add_t, q_t = [], []
    for p in walk:
        xy = p + rng.uniform(-1.5, 1.5, (20, 2))
        t0 = time.perf_counter()
        add(xy, _terrain(xy))
        add_t.append(time.perf_counter() - t0)
        Q = p + rng.uniform(-2.0, 2.0, (100, 2))
        t0 = time.perf_counter()
        query(Q)
        q_t.append(time.perf_counter() - t0)
    return add_t, q_t


def _local_figures(size_m: float, n: int, reps: int) -> dict[str, float]:
    rng = np.random.default_rng(1)
    walk = _walk(size_m, reps, rng)
    tm = _local_map(size_m, n, rng, avoid=walk)
    tm.gp.track_grid((np.arange(40) + 0.5) * size_m / 40, (np.arange(40) + 0.5) * size_m / 40)
    add_t, q_t = _time_walk(walk, rng, tm.add_samples,
                            lambda Q: (tm.elevation_mean(Q), tm.gradient(Q)))
    a50, a99 = _ms(add_t)
    q50, q99 = _ms(q_t)
    return {"n": tm.n, "add20_p50_ms": a50, "add20_p99_ms": a99, "query100_p50_ms": q50,
            "query100_p99_ms": q99, "window_builds": tm.gp.stats["window_builds"]}


def _exact_figures(n: int, reps: int) -> dict[str, float]:
    rng = np.random.default_rng(2)
    X = rng.uniform(0.0, 100.0, (n, 2))
    gp = GaussianProcess(1.75, 0.45**2, 0.02**2, prior_mean="data").fit(X, _terrain(X))
    add_t, q_t = _time_walk(_walk(100.0, reps, rng), rng, gp.add,
                            lambda Q: (gp.predict_mean(Q), gp.grad_mean(Q)))
    return {"add20_p50_ms": _ms(add_t)[0], "add20_p99_ms": _ms(add_t)[1],
            "query100_p50_ms": _ms(q_t)[0]}


def _memory_figures(n: int) -> dict[str, float]:
    tracemalloc.start()
    tm = _local_map(100.0, n, np.random.default_rng(3))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    parts = tm.gp.memory_bytes()
    return {"n": tm.n, "peak_mb": peak / 2**20,
            **{f"{k}_mb": v / 2**20 for k, v in parts.items()},
            "bytes_per_point_data": parts["data"] / max(tm.n, 1)}


def run_local(quick: bool = False) -> dict[str, object]:
    reps = 10 if quick else 40
    out: dict[str, object] = {}
    for size, ns in ((20.0, (300, 1200)), (100.0, (300, 3000) if quick else (300, 3000, 30000))):
        for n in ns:
            out[f"map{int(size)}m_n{n}"] = _local_figures(size, n, reps)
    out["exact_n3000"] = _exact_figures(3000, reps)
    if not quick:
        out["mem40000"] = _memory_figures(40000)
    return out


def run(quick: bool = False) -> dict[str, object]:
    """The exact GP's figures, then the local maps' flattened as `local_<case>_<figure>` (so
    `sar-viz bench` prints one line each)."""
    result: dict[str, object] = run_exact(quick)
    for case, figs in run_local(quick).items():
        assert isinstance(figs, dict)
        for k, v in figs.items():
            result[f"local_{case}_{k}"] = v
    return result


def run_exact(quick: bool = False) -> dict[str, object]:
    reps = 5 if quick else 30
    rng = np.random.default_rng(0)
    X = rng.uniform(0.0, SIZE_M, (N_POINTS + 2 * reps * BATCH, 2))
    y = 0.4 * np.sin(X[:, 0] / 2.0) * np.cos(X[:, 1] / 3.0) + 0.02 * rng.normal(size=len(X))
    gp = GaussianProcess(1.75, 0.45**2, 0.02**2, prior_mean="data")

    t0 = time.perf_counter()
    gp.fit(X[:N_POINTS], y[:N_POINTS])
    fit_ms = (time.perf_counter() - t0) * 1e3

    xs = np.linspace(0.0, SIZE_M, GRID)
    t0 = time.perf_counter()
    gp.grid_products(xs, xs)  # first request: exact variance from scratch, then tracked
    grid_first_ms = (time.perf_counter() - t0) * 1e3

    nxt = N_POINTS
    add_t: list[float] = []
    rm_recent_t: list[float] = []
    rm_random_t: list[float] = []
    grid_t: list[float] = []
    for i in range(reps):
        t0 = time.perf_counter()
        gp.add(X[nxt : nxt + BATCH], y[nxt : nxt + BATCH])
        add_t.append(time.perf_counter() - t0)
        nxt += BATCH
        if i % 2 == 0:  # recent points: what a robot revisiting its own footprint replaces
            idx = gp.n - 1 - rng.choice(100, BATCH, replace=False)
            bucket = rm_recent_t
        else:  # anywhere: the worst case, the rank update reaches the whole factor
            idx = rng.choice(gp.n, BATCH, replace=False)
            bucket = rm_random_t
        t0 = time.perf_counter()
        gp.remove(idx)
        bucket.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        mean, std, gx, gy = gp.grid_products(xs, xs)
        np.hypot(gx, gy)
        grid_t.append(time.perf_counter() - t0)

    P = rng.uniform(0.0, SIZE_M, (100, 2))
    pred_t, grad_t = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        gp.predict(P)
        pred_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        gp.grad_mean(P)
        grad_t.append(time.perf_counter() - t0)

    add_p50, add_p99 = _ms(add_t)
    rr_p50, rr_p99 = _ms(rm_recent_t)
    ra_p50, ra_p99 = _ms(rm_random_t)
    grid_p50, grid_p99 = _ms(grid_t)
    return {
        "n_points": N_POINTS,
        "fit_ms": fit_ms,
        "add20_p50_ms": add_p50,
        "add20_p99_ms": add_p99,
        "remove20_recent_p50_ms": rr_p50,
        "remove20_recent_p99_ms": rr_p99,
        "remove20_random_p50_ms": ra_p50,
        "remove20_random_p99_ms": ra_p99,
        "grid100_mean_std_slope_p50_ms": grid_p50,
        "grid100_mean_std_slope_p99_ms": grid_p99,
        "grid100_first_from_scratch_ms": grid_first_ms,
        "predict100_p50_ms": _ms(pred_t)[0],
        "grad100_p50_ms": _ms(grad_t)[0],
    }
