"""Experiment statistics and a small end-to-end experiment."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from sar_viz.runs.figures import figure_style
from sar_viz.scenario import load_scenario
from sar_viz.sweeps.experiment import VARIANTS, RunResult, run_experiment
from sar_viz.sweeps.experiment import variant as experiment_variant
from sar_viz.sweeps.plots import experiment_figures
from sar_viz.sweeps.stats import mean_ci, proportion_difference, wilson_interval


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


# Newcombe (1998), "Two-sided confidence intervals for the single proportion", Table I,
# method 3 (the Wilson score interval), and the hand-computed 2 of 3:
# p = 2/3, z = 1.959964: (p + z^2/6 -/+ z sqrt(p(1-p)/3 + z^2/36)) / (1 + z^2/3)
WILSON_PUBLISHED = {(81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605),
                    (0, 20): (0.0, 0.1611), (1, 29): (0.0061, 0.1718), (2, 3): (0.2077, 0.9385)}
# Newcombe (1998), "Interval estimation for the difference between independent proportions",
# Table II, method 10 (the hybrid score interval)
NEWCOMBE_PUBLISHED = {(56, 70, 48, 80): (0.0524, 0.3339), (9, 10, 3, 10): (0.1705, 0.8090),
                      (5, 56, 0, 29): (-0.0381, 0.1926)}


def test_wilson_interval_matches_scipy_and_the_published_values():
    for (k, n), (low, high) in WILSON_PUBLISHED.items():
        assert wilson_interval(k, n) == pytest.approx((low, high), abs=5e-5)
    for n in (1, 2, 3, 5, 10, 20, 37):
        for k in range(n + 1):
            ref = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
            low, high = wilson_interval(k, n)
            assert (low, high) == pytest.approx((ref.low, ref.high), abs=1e-12), (k, n)
            assert 0.0 <= low <= k / n <= high <= 1.0
    assert wilson_interval(3, 3)[1] == 1.0 and wilson_interval(0, 3)[0] == 0.0
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError, match="4 of 3"):
        wilson_interval(4, 3)


def test_proportion_difference_is_newcombes_hybrid_score_interval():
    for (ka, na, kb, nb), (low, high) in NEWCOMBE_PUBLISHED.items():
        d, lo, hi = proportion_difference(ka, na, kb, nb)
        assert d == pytest.approx(ka / na - kb / nb)
        assert (lo, hi) == pytest.approx((low, high), abs=5e-5)
    assert all(math.isnan(v) for v in proportion_difference(1, 2, 0, 0))
    proportion = pytest.importorskip("statsmodels.stats.proportion")
    for ka, na, kb, nb in [(0, 3, 3, 3), (2, 3, 1, 3), (7, 10, 7, 10), (0, 10, 0, 20),
                           (10, 10, 0, 20), (4, 9, 6, 11)]:
        low, high = proportion.confint_proportions_2indep(ka, na, kb, nb, method="newcomb",
                                                          compare="diff")
        assert proportion_difference(ka, na, kb, nb)[1:] == pytest.approx((low, high),
                                                                           abs=1e-12)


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
    assert (tmp_path / "table.md").stat().st_size > 0
    for name in ("belief_conflict", "terrain_std", "lateral_slopes"):
        assert (tmp_path / f"{name}.png").read_bytes().startswith(b"\x89PNG")
        assert (tmp_path / f"{name}.pdf").read_bytes().startswith(b"%PDF")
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
    searching = {
        "mean bipeds' abs. lateral slope while searching, full":
            values("full", "mean_lateral_slope_search"),
        "  effect of S_t while searching: full - no_traversability":
            paired("full", "no_traversability", "mean_lateral_slope_search"),
        "paper_literal - full: mean avg. belief, steps 1-200":
            paired("paper_literal", "full", "mean_belief_200"),
        "paper_literal - full: bipeds' lateral slope while searching":
            paired("paper_literal", "full", "mean_lateral_slope_search"),
    }
    for label, per_seed in {**belief, **slopes, **searching}.items():
        _assert_printed(rows[label], _t_interval(per_seed), 4)
    conflicts = [a + b for a, b in zip(values("full", "conflicts_same_target"),
                                       values("full", "conflicts_crossing"), strict=True)]
    _assert_printed(rows["conflicts per run in the bids (same target + crossing), full"],
                    _t_interval(conflicts), 1)
    _assert_printed(rows["  pairs re-assigned by the consensus phase per run"],
                    _t_interval(values("full", "conflicts_resolved")), 1)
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
        mean_cell, ci_cell = rows[f"S1 rescued by, {variant}"]
        assert mean_cell == (f"quadrotor {who.count('quadrotor')}, biped {who.count('biped')}, "
                             f"not rescued {who.count('')}")
        # each count's proportion with its Wilson interval, not a t-interval
        assert ci_cell == (f"quadrotor {_wilson_text(who.count('quadrotor'), seeds)}, biped "
                           f"{_wilson_text(who.count('biped'), seeds)}, not rescued "
                           f"{_wilson_text(who.count(''), seeds)}")
    found = [s for s in range(seeds) if by[("wind_mid", s)]["s1_found_step"]]
    handed = [s for s in found if by[("wind_mid", s)]["s1_rescued_by"] == "biped"]
    assert rows["wind_mid: S1 found, then handed to the bipeds"] == (
        f"{len(handed)} of {len(found)} seeds where S1 was found",
        _wilson_text(len(handed), len(found)) if found else "-")
    complete = sum(by[("full", s)]["complete"] == "True" for s in range(seeds))
    assert rows["missions complete (full)"] == (f"{complete} of {seeds}",
                                                _wilson_text(complete, seeds))
    literal = sum(by[("paper_literal", s)]["complete"] == "True" for s in range(seeds))
    assert rows["missions complete (paper_literal)"] == (f"{literal} of {seeds}",
                                                         _wilson_text(literal, seeds))
    steps_rows = [label for label in rows if label.startswith("steps to complete (full")]
    assert steps_rows == ([f"steps to complete (full; the {complete} of {seeds} completed), "
                           "median [min, max]"] if complete else [])


def _wilson_text(k: int, n: int) -> str:
    """The table's spelling of scipy's Wilson interval of k of n."""
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return f"Wilson [{ci.low:.2f}, {ci.high:.2f}]"


def _result(variant: str, seed: int, belief: float, slope: float) -> RunResult:
    curve = tuple(belief * (1 - i / 300) for i in range(201))
    return RunResult(variant=variant, seed=seed, steps_run=200, complete=False,
                     complete_step=None, mean_belief_200=belief, belief_curve=curve,
                     terrain_std_curve=tuple(0.2 * c for c in curve), std_reduction_200=0.5,
                     mean_lateral_slope=slope, s1_rescued_by=None, tick_ms_p50=1.0)


def test_experiment_panels_have_units_and_the_time_axis():
    results = [_result(v, s, 0.05 + 0.01 * s, 0.07 + 0.01 * s)
               for v in VARIANTS for s in range(3)]
    with figure_style() as plt:
        figures = experiment_figures(results, step_s=0.4)
        try:
            assert set(figures) == {"belief_conflict", "terrain_std", "lateral_slopes"}
            ylabels = {name: fig.axes[0].get_ylabel() for name, fig in figures.items()}
            assert ylabels == {"belief_conflict": "average belief [-]",
                               "terrain_std": "average terrain std [m]",
                               "lateral_slopes": "bipeds' mean |lateral slope| [m/m]"}
            for name in ("belief_conflict", "terrain_std"):
                ax = figures[name].axes[0]
                assert ax.get_xlabel() == "step (D = 0.4 s)"
                (top,) = ax.child_axes  # t = step x D on top
                assert top.get_xlabel() == "time t = step × D [s]"
                figures[name].canvas.draw()  # a secondary axis takes its limits when drawn
                lo, hi = ax.get_xlim()
                assert top.get_xlim() == pytest.approx((0.4 * lo, 0.4 * hi))
            for fig in figures.values():  # a paper column, or the page, wide
                assert fig.get_size_inches()[0] <= 7.16 + 1e-9
        finally:
            for fig in figures.values():
                plt.close(fig)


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


def test_paper_literal_sets_every_literal_reading():
    sc = load_scenario("paper_default")
    lit, _ = experiment_variant(sc, "paper_literal")
    s2 = sc.terrain_gp.signal_std_m ** 2
    assert lit.assignment.consensus == "paper" and not lit.assignment.retire_reached
    assert lit.mpc.heading_weight == 0.0 and lit.mpc.solver == "ipopt"
    assert lit.assignment.biped.w_t == pytest.approx(sc.assignment.biped.w_t * s2)
    assert lit.mpc.slope_weight == pytest.approx(s2 * s2)
    assert lit.assignment.quadrotor == sc.assignment.quadrotor


def test_eq10_sigma_f2_factor_is_the_biped_w_t_times_sigma_f2():
    # Eq. 10 as printed scales every gradient by sigma_f^2; S_t (Eq. 13) is linear in |grad|,
    # so the auction with the scaled gradient equals the auction with w_t scaled instead.
    from dataclasses import replace

    from sar_viz.config import AssignmentConfig
    from sar_viz.planner.auction import AssignmentInputs, assign, candidate_grid

    c = 0.45 ** 2
    cand = candidate_grid((20.0, 20.0), 100)
    rng = np.random.default_rng(0)
    robots, ucb = rng.uniform(0, 20, (3, 2)), rng.uniform(0, 1, 100)

    def slope(points):
        return np.abs(np.sin(points[:, 0] / 3.0) * np.cos(points[:, 1] / 4.0))

    cfg = AssignmentConfig()
    scaled = replace(cfg, biped=replace(cfg.biped, w_t=cfg.biped.w_t * c))
    kinds = ["biped", "biped", "quadrotor"]
    v = {"biped": 0.4, "quadrotor": 1.5}
    a = assign(AssignmentInputs(["a", "b", "q"], robots, kinds, cand, ucb,
                                lambda p: c * slope(p), cfg, v), np.random.default_rng(1))
    b = assign(AssignmentInputs(["a", "b", "q"], robots, kinds, cand, ucb, slope, scaled, v),
               np.random.default_rng(1))
    np.testing.assert_allclose(a.total_scores, b.total_scores, rtol=1e-12, atol=1e-12)
    assert np.array_equal(a.target_index, b.target_index)
