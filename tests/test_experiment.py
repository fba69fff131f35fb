"""Experiment statistics and a small end-to-end experiment."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from sar_viz.scenario import load_scenario
from sar_viz.sweeps.experiment import VARIANTS, mean_ci, run_experiment


def test_mean_ci_matches_the_textbook_t_interval():
    # n = 10: t_{0.975, 9} = 2.262 (printed tables).
    values = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]
    mean, half = mean_ci(values)
    sd = np.std(values, ddof=1)
    assert mean == pytest.approx(5.5)
    assert half == pytest.approx(2.262 * sd / math.sqrt(10), rel=1e-3)


def test_mean_ci_ignores_nan_and_handles_tiny_samples():
    assert math.isnan(mean_ci([])[0])
    mean, half = mean_ci([3.0, float("nan")])
    assert mean == 3.0 and math.isnan(half)


def test_small_experiment_writes_table_runs_and_panels(tmp_path: Path):
    sc = load_scenario("tiny")
    table = run_experiment(sc, seeds=2, steps=25, jobs=1, out=tmp_path, progress=False)
    assert "terrain-std reduction" in table and "S1 rescued by" in table
    runs = (tmp_path / "runs.csv").read_text().splitlines()
    assert len(runs) == 1 + 2 * len(VARIANTS)
    for name in ("table.md", "belief_conflict.png", "terrain_std.png", "lateral_slopes.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_experiment_on_a_2_worker_cluster_gives_the_runs_of_this_process(tmp_path: Path):
    # the preset sweep's execution engine: jobs=1 runs in this process, jobs=2 on a Dask
    # LocalCluster; the runs (every figure but the tick timing) and the table are the same
    sc = load_scenario("tiny")
    tables = {}
    runs = {}
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        tables[jobs] = run_experiment(sc, seeds=1, steps=4, jobs=jobs, out=out, progress=False)
        with open(out / "runs.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        runs[jobs] = [{k: v for k, v in r.items() if k != "tick_ms_p50"} for r in rows]
    assert len(runs[1]) == len(VARIANTS)
    assert runs[1] == runs[2]
    assert tables[1] == tables[2]
