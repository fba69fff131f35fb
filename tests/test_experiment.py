"""Experiment statistics and a small end-to-end experiment."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from sar_viz.scenario import load_scenario
from sar_viz.sweeps.experiment import VARIANTS, run_experiment
from sar_viz.sweeps.stats import mean_ci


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


def _t_interval(values: list[float]) -> tuple[float, float]:
    """The reference: mean and 95 % half-width from scipy's t interval (not `mean_ci`)."""
    values = [v for v in values if not math.isnan(v)]
    if not values:
        return math.nan, math.nan
    mean = float(np.mean(values))
    if len(values) == 1:
        return mean, math.nan
    if np.std(values) == 0:
        return mean, 0.0
    lo, hi = stats.t.interval(0.95, len(values) - 1, loc=mean, scale=stats.sem(values))
    return mean, float(hi - lo) / 2


def _number(text: str) -> float | None:
    return None if text == "" else float(text)


def _table_rows(table: str) -> dict[str, tuple[str, str]]:
    """label -> (mean cell, CI cell) of the table's markdown rows."""
    rows = {}
    for line in table.splitlines():
        cells = line.split("|")[1:-1]  # "| label | mean | ± half |"; a label may be indented
        if len(cells) == 3:
            rows[cells[0][1:-1]] = (cells[1].strip(), cells[2].strip().removeprefix("± "))
    return rows


def _assert_printed(printed: tuple[str, str], expected: tuple[float, float],
                    decimals: int) -> None:
    """The table's two cells hold `expected` to the printed precision."""
    tolerance = 0.5 * 10.0 ** -decimals + 1e-12
    for text, value in zip(printed, expected, strict=True):
        if math.isnan(value):
            assert text == "nan", (printed, expected)
        else:
            assert abs(float(text) - value) <= tolerance, (printed, expected)


def test_small_experiment_table_holds_the_runs_means_and_t_intervals(tmp_path: Path):
    sc = load_scenario("tiny")
    seeds = 3
    table = run_experiment(sc, seeds=seeds, steps=25, jobs=1, out=tmp_path, progress=False)
    for name in ("table.md", "belief_conflict.png", "terrain_std.png", "lateral_slopes.png"):
        assert (tmp_path / name).stat().st_size > 0
    with open(tmp_path / "runs.csv", newline="") as f:
        runs = list(csv.DictReader(f))
    assert len(runs) == seeds * len(VARIANTS)
    by = {(r["variant"], int(r["seed"])): r for r in runs}
    assert set(by) == {(v, s) for v in VARIANTS for s in range(seeds)}

    def values(variant: str, column: str) -> list[float]:
        return [float(by[(variant, s)][column]) for s in range(seeds)]

    def paired(a: str, b: str, column: str) -> list[float]:
        return [x - y for x, y in zip(values(a, column), values(b, column), strict=True)]

    rows = _table_rows(table)
    assert f"quantity ({seeds} seeds)" in rows
    reduction = _t_interval(values("full", "std_reduction_200"))
    _assert_printed(rows["terrain-std reduction after 200 steps [%] (full)"],
                    (100 * reduction[0], 100 * reduction[1]), 1)
    belief = {
        "mean avg. belief, steps 1-200, with conflict resolution":
            values("full", "mean_belief_200"),
        "  ... without conflict resolution": values("no_conflict", "mean_belief_200"),
        "  difference (with - without; < 0: faster belief reduction)":
            paired("full", "no_conflict", "mean_belief_200"),
    }
    slopes = {
        "mean bipeds' abs. lateral slope, full": values("full", "mean_lateral_slope"),
        "  effect of the traversability score S_t: full - no_traversability (< 0: gentler "
        "paths)": paired("full", "no_traversability", "mean_lateral_slope"),
        "  effect of the MPC slope cost (weight 10): full - no_slope_cost (< 0: gentler paths)":
            paired("full", "no_slope_cost", "mean_lateral_slope"),
        "  effect of both terms (the paper's comparison): full - no_terrain (< 0: gentler "
        "paths)": paired("full", "no_terrain", "mean_lateral_slope"),
        "  effect of the MPC slope cost at the paper's unit weight: paper_slope_weight - "
        "no_slope_cost": paired("paper_slope_weight", "no_slope_cost", "mean_lateral_slope"),
    }
    for label, per_seed in {**belief, **slopes}.items():
        _assert_printed(rows[label], _t_interval(per_seed), 4)
    # the effects are real numbers with intervals (else the comparison above proves little)
    assert all(not math.isnan(float(rows[label][1])) for label in belief)
    assert len({rows[label][0] for label in belief}) == len(belief)

    rescued = {s: (_number(by[("wind_mid", s)]["s1_rescued_step"]),
                   _number(by[("full", s)]["s1_rescued_step"])) for s in range(seeds)}
    both = [a - b for a, b in rescued.values() if a is not None and b is not None]
    _assert_printed(rows[f"  hand-over cost: S1 rescued step, wind_mid - full ({len(both)} "
                         "seeds) [steps]"], _t_interval(both), 0)
    for variant in ("full", "wind_mid"):
        who = [by[(variant, s)]["s1_rescued_by"] for s in range(seeds)]
        assert rows[f"S1 rescued by, {variant}"][0] == (
            f"quadrotor {who.count('quadrotor')}, biped {who.count('biped')}, "
            f"not rescued {who.count('')}")
    found = [s for s in range(seeds) if by[("wind_mid", s)]["s1_found_step"]]
    handed = [s for s in found if by[("wind_mid", s)]["s1_rescued_by"] == "biped"]
    assert rows["wind_mid: S1 found, then handed to the bipeds"][0] == (
        f"{len(handed)} of {len(found)} seeds where S1 was found")
    complete = sum(by[("full", s)]["complete"] == "True" for s in range(seeds))
    assert rows["missions complete (full)"][0] == f"{complete} of {seeds}"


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
