"""GP core timings at mission scale: n = 2000 random points on the 20 x 20 m map.

Figures (ms): incremental add of 20 points, removal of 20 points (recent / random indices, the
two ends of the cost range of `GaussianProcess.remove`), the 100 x 100 grid products (mean, std,
slope) on a tracked grid, its first from-scratch computation, and pointwise predictions.
"""

from __future__ import annotations

import time

import numpy as np

from sar_viz.benchmarks.stats import p50_p99
from sar_viz.gp import GaussianProcess

N_POINTS = 2000
BATCH = 20
GRID = 100
SIZE_M = 20.0


def _ms(samples_s: list[float]) -> tuple[float, float]:
    return p50_p99(np.asarray(samples_s) * 1e3)


def run(quick: bool = False) -> dict:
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
    add_t, rm_recent_t, rm_random_t, grid_t = [], [], [], []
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
