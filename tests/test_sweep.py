"""Sweeps: sweep files and their one-line errors, the engine and its table, Dask clusters.

The cluster tests run 8 short `tiny` missions (4 cells x 2 seeds, 6 steps) on a 2-worker and a
1-worker LocalCluster, on a real `dask scheduler` with two `dask worker`s (one SIGKILLed
mid-sweep) and through the CLI interrupted by SIGINT and resumed; every table must hold the
same figures as the same runs done in this process.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

from sar_viz.cli import main
from sar_viz.mission import MissionOptions
from sar_viz.runs.rundir import RunDirError
from sar_viz.scenario import ScenarioError, load_scenario
from sar_viz.sweeps.sweep import (
    METRIC_COLUMNS,
    TIMING_COLUMNS,
    InProcessBackend,
    Outcome,
    Task,
    execute,
    load_sweep,
    run_cell,
    run_sweep,
    sweep_summary,
)

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
SWEEP = """\
scenario = "tiny"
seeds = [0, 1]
steps = 6
[axes]
"assignment.alpha_b" = [1.0, 3.0]
"options.conflict_resolution" = [true, false]
"""
AXES = ["assignment.alpha_b", "options.conflict_resolution"]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
       "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "runs.csv", newline="") as f:
        return list(csv.DictReader(f))


def _figures(rows: list[dict[str, str]]) -> dict[tuple[str, ...], dict[str, str]]:
    """Rows by (axis values, seed), without the columns that may differ between executions
    (timings and the worker)."""
    keep = [c for c in METRIC_COLUMNS if c not in TIMING_COLUMNS] + ["error"]
    by = {}
    for r in rows:
        key = (*(r[a] for a in AXES), r["seed"])
        assert key not in by, f"duplicate row {key}"
        by[key] = {c: r[c] for c in keep}
    return by


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, ...], dict[str, str]]:
    """The test sweep's 8 runs done one after the other in this process."""
    tmp = tmp_path_factory.mktemp("reference")
    sweep = load_sweep(_write(tmp, SWEEP))
    report = run_sweep(sweep, tmp / "out", InProcessBackend(), progress=False)
    assert report.stats.done == 8 and report.stats.failed == 0
    figures = _figures(_rows(tmp / "out"))
    assert len(figures) == 8
    # the runs differ from one another (else "identical rows" would prove little)
    assert len({r["mean_belief_200"] for r in figures.values()}) == 8
    return figures


# --------------------------------------------------------------------------------------------
# Sweep files
# --------------------------------------------------------------------------------------------


def test_grid_cells_are_the_product_in_file_order_with_values_set_by_the_loader(tmp_path: Path):
    sweep = load_sweep(_write(tmp_path, """\
scenario = "tiny"
seeds = { count = 3, start = 5 }
[axes]
"assignment.biped.w_t" = [0.0, 5.0]
mpc.horizon = [8, 10, 12]           # a dotted key (a nested table in TOML) works too
"options.wind" = [false]
"""))
    base = load_scenario("tiny")
    assert sweep.seeds == (5, 6, 7)
    assert sweep.steps == base.mission.max_steps
    assert [a.key for a in sweep.axes] == ["assignment.biped.w_t", "mpc.horizon", "options.wind"]
    assert [tuple(v for _, v in c.values) for c in sweep.cells] == [
        (w, h, False) for w in (0.0, 5.0) for h in (8, 10, 12)]
    cell = sweep.cells[4]  # w_t = 5.0, horizon = 10
    expected = dataclasses.replace(
        base,
        assignment=dataclasses.replace(
            base.assignment, biped=dataclasses.replace(base.assignment.biped, w_t=5.0)),
        mpc=dataclasses.replace(base.mpc, horizon=10))
    assert cell.scenario == expected
    assert cell.options == MissionOptions(wind=False)
    assert len(sweep.tasks()) == 6 * 3


def test_random_sweep_draws_listed_values_and_ranges_reproducibly(tmp_path: Path):
    text = """\
scenario = "tiny"
seeds = [0]
random = { n = 40, seed = 3 }
[axes]
"assignment.alpha_b" = { range = [0.5, 4.0] }
"mpc.horizon" = { range = [5, 9] }
"options.slope_cost" = [true, false]
"""
    a, b = load_sweep(_write(tmp_path, text)), load_sweep(_write(tmp_path, text, "b.toml"))
    assert [c.values for c in a.cells] == [c.values for c in b.cells]
    values = [dict(c.values) for c in a.cells]
    alphas = [v["assignment.alpha_b"] for v in values]
    horizons = [v["mpc.horizon"] for v in values]
    assert all(0.5 <= x <= 4.0 for x in alphas) and len(set(alphas)) == len(alphas)
    assert all(isinstance(h, int) and 5 <= h <= 9 for h in horizons)
    assert {v["options.slope_cost"] for v in values} == {True, False}
    assert all(c.scenario.mpc.horizon == dict(c.values)["mpc.horizon"] for c in a.cells)


def test_random_draws_that_repeat_are_one_cell(tmp_path: Path):
    sweep = load_sweep(_write(tmp_path, """\
scenario = "tiny"
seeds = [0]
random = { n = 30 }
[axes]
"options.wind" = [true, false]
"""))
    assert sweep.random_n == 30 and len(sweep.cells) == 2


_TEN = "[" + ", ".join(str(k / 10) for k in range(10)) + "]"
_AXES = ("assignment.alpha_b", "assignment.alpha_t", "assignment.biped.w_b",
         "assignment.biped.w_t", "assignment.biped.w_d", "assignment.quadrotor.w_b",
         "assignment.quadrotor.w_t", "assignment.quadrotor.w_d", "mpc.target_weight")
_GRID = "".join(f'"{key}" = {_TEN}\n' for key in _AXES)
# The sweep's size, checked from the axes' lengths, the seeds and the draws before any cell is
# built or any seed listed (each of these once ended in a MemoryError or a growing hang).
SIZE_BOUNDS = [
    ('scenario = "tiny"\nseeds = { count = 1000000000 }', "seeds.count: expected an integer in "
     "[1, 1000000] (the most runs a sweep has), got 1000000000"),
    ('scenario = "tiny"\nseeds = { count = 10, start = 2147483640 }',
     "seeds: expected seeds of at most 2147483647, got start + count - 1 = 2147483649"),
    ('scenario = "tiny"\nseeds = [9223372036854775808]',
     "seeds[0]: expected a seed (an integer in [0, 2147483647]), got 9223372036854775808"),
    ('scenario = "tiny"\nseeds = [0]\nsteps = 1000000000000',
     "steps: expected an integer in [1, 20000] (the scenario loader's bound on "
     "mission.max_steps), got 1000000000000"),
    ('scenario = "tiny"\nseeds = [0]\nrandom = { n = 1000000000 }\n[axes]\n'
     '"assignment.alpha_b" = { range = [0.0, 3.0] }',
     "random.n: expected an integer in [1, 10000] (draws, each a cell at most), got 1000000000"),
    ('scenario = "tiny"\nseeds = [0]\nrandom = { n = 5, seed = 4294967296 }\n[axes]\n'
     '"assignment.alpha_b" = { range = [0.0, 3.0] }',
     "random.seed: expected a seed (an integer in [0, 2147483647]), got 4294967296"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n' + _GRID,
     "axes: expected a grid of at most 10000 cells (the product of the axes' lengths), got "
     "10 x 10 x 10 x 10 x 10 x 10 x 10 x 10 x 10 = 1000000000"),
    ('scenario = "tiny"\nseeds = { count = 20000 }\n[axes]\n' + _GRID.split("\n", 2)[0] + "\n"
     + _GRID.split("\n", 2)[1],
     "seeds: expected at most 1000000 runs (cells x seeds), got 100 x 20000 = 2000000"),
    ('scenario = "tiny"\nseeds = { count = 101 }\nrandom = { n = 10000 }\n[axes]\n'
     '"assignment.alpha_b" = { range = [0.0, 3.0] }',
     "seeds: expected at most 1000000 runs (cells x seeds), got 10000 x 101 = 1010000"),
    # the text is bounded before it is parsed, as a scenario file's is
    ('scenario = "tiny"\nseeds = [0]\n' + ".".join(["a"] * 20_000) + " = 1",
     "line 3: expected a key of at most 4 dotted parts, got 20000"),
]

BAD = [
    ('seed = [0]\nscenario = "tiny"', "seed: unknown key; did you mean 'seeds'?"),
    ('scenario = "tinny"\nseeds = [0]', "scenario: tinny: no such scenario; did you mean 'tiny'?"),
    ('scenario = "tiny"', "seeds: missing required key"),
    ('scenario = "tiny"\nseeds = [0, -1]',
     "seeds[1]: expected a seed (an integer in [0, 2147483647]), got -1"),
    ('scenario = "tiny"\nseeds = { count = 0 }',
     "seeds.count: expected an integer in [1, 1000000] (the most runs a sweep has), got 0"),
    ('scenario = "tiny"\nseeds = { cuont = 3 }', "seeds.cuont: unknown key; did you mean 'count'?"),
    # an absent value is named (as the scenario loader names it), not shown as nothing at all
    ('scenario = "tiny"\nseeds = { start = 1 }',
     "seeds.count: expected an integer in [1, 1000000] (the most runs a sweep has), got nothing"),
    ('scenario = "tiny"\nseeds = [0]\nsteps = "10"',
     "steps: expected an integer in [1, 20000] (the scenario loader's bound on "
     "mission.max_steps), got '10'"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"assignment.alpha_bb" = [1.0]',
     "axes.\"assignment.alpha_bb\": unknown key; did you mean 'assignment.alpha_b'?"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"options.conflict_resolutoin" = [true]',
     "axes.\"options.conflict_resolutoin\": unknown key; did you mean "
     "'options.conflict_resolution'?"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"mpc.horizon" = []',
     "axes.\"mpc.horizon\": expected a non-empty array of values, got []"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"mpc.horizon" = 10',
     "axes.\"mpc.horizon\": expected an array of values, got 10"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"mpc.horizon" = [10, 10]',
     "axes.\"mpc.horizon\"[1]: expected distinct values, got 10 twice"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"mpc.horizon" = [8]\nmpc.horizon = [10]',
     "axes.\"mpc.horizon\": given twice (as a quoted and as a dotted key)"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"assignment.alpha_b" = [1.0, "x"]',
     "axes.\"assignment.alpha_b\"[1]: the scenario loader refuses it: expected a finite "
     "number, got 'x'"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"options.wind" = [1]',
     "axes.\"options.wind\"[0]: options.wind: expected true or false, got 1"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"robots[9].start" = [[1.0, 1.0, 0.0]]',
     "axes.\"robots[9].start\": index 9 out of range (the scenario has 4 entries there)"),
    # a quoted key is escaped in the key path, as the scenario loader spells it
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"a\\"b" = [1]',
     "axes.\"a\\\"b\": expected a key path like 'assignment.biped.w_t', got 'a\"b'"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"seed" = [1, 2]',
     "axes.seed: the mission seed is the sweep's `seeds`, not an axis"),
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"mpc.horizon" = { range = [5, 9] }',
     "axes.\"mpc.horizon\": expected an array of values, got a table (ranges are for random"),
    ('scenario = "tiny"\nseeds = [0]\nrandom = { n = 5 }',
     "random: expected at least one axis to draw ([axes]), got none"),
    ('scenario = "tiny"\nseeds = [0]\nrandom = { n = 5 }\n[axes]\n'
     '"mpc.horizon" = { range = [9, 5] }',
     "axes.\"mpc.horizon\".range: expected min <= max, got [9, 5]"),
    *SIZE_BOUNDS,
    # each value alone is fine; together the loader refuses the cell (d_lower > d_upper)
    ('scenario = "tiny"\nseeds = [0]\n[axes]\n"mpc.d_lower_m" = [0.9, 1.5]\n'
     '"mpc.d_upper_m" = [2.0, 1.2]',
     "cell 3 (mpc.d_lower_m = 1.5, mpc.d_upper_m = 1.2): the scenario loader refuses it: "
     "mpc.d_lower_m: expected a value <= mpc.d_upper_m = 1.2, got 1.5"),
]


@pytest.mark.parametrize(("text", "message"), BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_sweep_files_give_one_line_naming_file_and_key(tmp_path: Path, text: str,
                                                           message: str, capsys: Any):
    path = _write(tmp_path, text + "\n", "bad.toml")
    with pytest.raises(ScenarioError) as info:
        load_sweep(path)
    assert str(info.value).startswith(f"{path}: {message}"), str(info.value)
    assert "\n" not in str(info.value)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert err.strip() == f"error: {info.value}"
    assert not (tmp_path / "out").exists()  # nothing ran, nothing was written


def test_a_sweep_file_with_a_byte_order_mark_reads_as_without(tmp_path: Path):
    plain = load_sweep(_write(tmp_path, SWEEP, "plain.toml"))
    path = tmp_path / "bom.toml"
    path.write_text("\ufeff" + SWEEP, encoding="utf-8")
    assert dataclasses.replace(load_sweep(path), source=plain.source) == plain


def test_a_huge_sweep_file_is_refused_before_it_is_read(tmp_path: Path):
    from sar_viz.scenario import MAX_FILE_BYTES

    path = tmp_path / "huge.toml"
    with open(path, "wb") as f:  # sparse: the size alone refuses it
        f.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(ScenarioError) as info:
        load_sweep(path)
    assert str(info.value) == (f"{path}: expected a file of at most {MAX_FILE_BYTES} bytes, "
                               f"got {MAX_FILE_BYTES + 1}")


def test_a_refused_value_carries_the_scenario_loaders_own_message(tmp_path: Path):
    # the reference: the same value in a scenario file, refused by load_scenario
    scenario = tmp_path / "s.toml"
    scenario.write_text((ROOT / "sar_viz" / "scenarios" / "tiny.toml").read_text()
                        + "\n[mpc]\nhorizon = -3\n")
    with pytest.raises(ScenarioError) as direct:
        load_scenario(scenario)
    assert direct.value.key == "mpc.horizon"
    path = _write(tmp_path, 'scenario = "tiny"\nseeds = [0]\n[axes]\n"mpc.horizon" = [10, -3]\n')
    with pytest.raises(ScenarioError) as swept:
        load_sweep(path)
    assert str(swept.value) == (f"{path}: axes.\"mpc.horizon\"[1]: the scenario loader refuses "
                                f"it: {direct.value.detail}")


def test_scenario_path_is_relative_to_the_sweep_file(tmp_path: Path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mine.toml").write_text(
        (ROOT / "sar_viz" / "scenarios" / "tiny.toml").read_text())
    sweep = load_sweep(_write(tmp_path / "sub", 'scenario = "mine.toml"\nseeds = [0]\n'))
    assert sweep.scenario.name == "mine" and len(sweep.cells) == 1


# --------------------------------------------------------------------------------------------
# The engine, in this process
# --------------------------------------------------------------------------------------------


def _fails_on_seed_1(task: Task) -> Any:
    if task.seed == 1:
        raise RuntimeError("solver crashed\n  (second line of the message)")
    return run_cell(task)


def test_a_failing_run_is_a_row_with_its_error_and_the_sweep_goes_on(tmp_path: Path):
    sweep = load_sweep(_write(tmp_path, 'scenario = "tiny"\nseeds = [0, 1]\nsteps = 3\n'
                                        '[axes]\n"options.wind" = [true, false]\n'))
    report = run_sweep(sweep, tmp_path / "out", InProcessBackend(), progress=False,
                       fn=_fails_on_seed_1)
    assert (report.stats.done, report.stats.failed) == (4, 2)
    rows = _rows(tmp_path / "out")
    assert len(rows) == 4
    for r in rows:
        if r["seed"] == "1":
            assert r["error"] == "RuntimeError: solver crashed (second line of the message)"
            assert r["steps_run"] == "" and r["mean_belief_200"] == ""
        else:
            assert r["error"] == "" and r["steps_run"] == "3"
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "2 failed" in summary and "## Failed runs" in summary and "solver crashed" in summary
    # --resume runs the failed pairs again (and only those), replacing their error rows
    report = run_sweep(sweep, tmp_path / "out", InProcessBackend(), progress=False,
                       resume=True)
    assert report.already == 2 and report.stats.done == 2 and report.stats.failed == 0
    rows = _rows(tmp_path / "out")
    assert len(rows) == 4 and not any(r["error"] for r in rows)


class _Twice:
    """A backend that reports every outcome twice (a retried run whose first try got
    through as well)."""

    def describe(self) -> str:
        return "twice"

    def run(self, fn: Any, tasks: Any, stop: Any) -> Iterator[Outcome]:
        for task in tasks:
            outcome = Outcome(key=task.key, result=None, error=None, worker="w", run_s=0.0)
            yield outcome
            yield dataclasses.replace(outcome, worker="w2")


def test_an_outcome_reported_twice_is_counted_once(tmp_path: Path):
    sweep = load_sweep(_write(tmp_path, 'scenario = "tiny"\nseeds = [0, 1, 2]\n'))
    seen: list[Outcome] = []
    stats = execute(_Twice(), run_cell, sweep.tasks(), seen.append)
    assert [o.worker for o in seen] == ["w"] * 3
    assert (stats.done, stats.duplicates) == (3, 3)


def test_resume_after_a_truncated_table_runs_only_the_missing_pairs(
        tmp_path: Path, reference: dict[tuple[str, ...], dict[str, str]]):
    sweep = load_sweep(_write(tmp_path, SWEEP))
    out = tmp_path / "out"
    out.mkdir()
    # a table cut by hand: the header, 5 of the reference's rows, and half a sixth line
    lines = (Path(str(tmp_path)) / "full.csv")
    run_rows: list[str] = []
    header = ",".join(sweep.columns())
    for key, figures in list(reference.items())[:5]:
        row = dict(zip(AXES, key[:2], strict=True)) | {"seed": key[2]} | figures
        row |= {"tick_p50_ms": "1.0", "run_s": "1.0", "worker": "earlier"}
        run_rows.append(",".join(row[c] for c in sweep.columns()))
    lines.write_text(header + "\n" + "\n".join(run_rows) + "\n" + run_rows[0][:15])
    (out / "runs.csv").write_text(lines.read_text())
    with pytest.raises(RunDirError, match="holds 5 runs of an earlier sweep; pass --resume"):
        run_sweep(sweep, out, InProcessBackend(), progress=False)
    report = run_sweep(sweep, out, InProcessBackend(), progress=False, resume=True)
    assert (report.already, report.stats.done) == (5, 3)
    text = (out / "runs.csv").read_text().splitlines()
    assert text[:6] == [header, *run_rows]  # the five kept rows are untouched
    rows = _rows(out)
    assert len(rows) == 8 and sum(r["worker"] == "earlier" for r in rows) == 5
    assert _figures(rows) == reference
    # a table of another sweep is refused, not mixed in
    other = load_sweep(_write(tmp_path, SWEEP.replace("alpha_b", "alpha_t"), "other.toml"))
    with pytest.raises(RunDirError, match="holds another sweep"):
        run_sweep(other, out, InProcessBackend(), progress=False, resume=True)


def test_summary_effects_are_means_over_seeds_with_student_t_intervals(
        reference: dict[tuple[str, ...], dict[str, str]], tmp_path: Path):
    sweep = load_sweep(_write(tmp_path, SWEEP))
    rows = [dict(zip(AXES, k[:2], strict=True)) | {"seed": k[2]} | v
            for k, v in reference.items()]
    text, effects, heatmap = sweep_summary(sweep, rows)
    name = "mean_belief_200"
    for axis, values in (("assignment.alpha_b", ["1.0", "3.0"]),
                         ("options.conflict_resolution", ["true", "false"])):
        assert [p.label for p in effects[axis][name]] == values
        for point in effects[axis][name]:
            per_seed = [np.mean([float(r["mean_belief_200"]) for r in rows
                                 if r[axis] == point.label and r["seed"] == s])
                        for s in ("0", "1")]
            lo, hi = stats.t.interval(0.95, 1, loc=np.mean(per_seed),
                                      scale=stats.sem(per_seed))
            assert point.estimate == pytest.approx(np.mean(per_seed), rel=1e-12)
            assert (point.low, point.high) == pytest.approx((lo, hi), rel=1e-9)
        assert f"## {axis}" in text
    assert heatmap is not None
    a_key, a_labels, b_key, b_labels, grids = heatmap
    assert (a_key, b_key, a_labels, b_labels) == (*AXES, ["1.0", "3.0"], ["true", "false"])
    cell = [float(r["mean_belief_200"]) for r in rows
            if r[AXES[0]] == "3.0" and r[AXES[1]] == "false"]
    assert grids[name][1][1] == pytest.approx(np.mean(cell))


def _with_outcomes(reference: dict[tuple[str, ...], dict[str, str]]) -> list[dict[str, str]]:
    """The reference rows, three of them made complete (at steps 4, 5, 6) and S1 rescued by a
    quadrotor in two: yes/no outcomes that are neither all yes nor all no."""
    rows = [dict(zip(AXES, k[:2], strict=True)) | {"seed": k[2]} | v
            for k, v in reference.items()]
    for row, step in zip(rows[:3], (4, 5, 6), strict=True):
        row |= {"mission_complete": "true", "complete_step": str(step)}
    for row in rows[1:3]:
        row["s1_rescued_by"] = "quadrotor"
    return rows


def _wilson(k: int, n: int) -> tuple[float, float]:
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def test_summary_gives_yes_no_outcomes_wilson_intervals_and_says_how_many_completed(
        reference: dict[tuple[str, ...], dict[str, str]], tmp_path: Path):
    sweep = load_sweep(_write(tmp_path, SWEEP))
    rows = _with_outcomes(reference)
    text, effects, heatmap = sweep_summary(sweep, rows)
    for axis in AXES:
        groups = {p.label: p for p in effects[axis]["mission_complete"]}
        for label, point in groups.items():
            members = [r for r in rows if r[axis] == label]
            k = sum(r["mission_complete"] == "true" for r in members)
            assert point.estimate == k / len(members)
            assert (point.low, point.high) == pytest.approx(_wilson(k, len(members)), abs=1e-12)
            assert 0.0 <= point.low <= point.high <= 1.0  # never a t-interval below 0
    # alpha_b = 1.0 holds rows 0, 1 (seed 0, 1 of conflict_resolution true) ... as in the file
    alpha = {label: [r for r in rows if r[AXES[0]] == label] for label in ("1.0", "3.0")}
    done = {label: sum(r["mission_complete"] == "true" for r in members)
            for label, members in alpha.items()}
    low, high = _wilson(done["1.0"], 4)
    section = text.split("## assignment.alpha_b")[1].split("## ")[0]
    value_row = next(line for line in section.splitlines() if line.startswith("| 1.0 |"))
    cells = [c.strip() for c in value_row.split("|")[1:-1]]
    assert cells[2] == f"{done['1.0'] / 4:.3g} [{low:.3g}, {high:.3g}] ({done['1.0']} of 4)"
    assert cells[3].endswith(f"({done['1.0']} of 4 completed)")  # steps to complete
    # the difference of the fractions: Newcombe's interval (statsmodels, if installed)
    diff_row = next(line for line in section.splitlines() if line.startswith("| 3.0 - 1.0 |"))
    d, lo, hi = (done["3.0"] - done["1.0"]) / 4, *_newcombe(done["3.0"], 4, done["1.0"], 4)
    assert [c.strip() for c in diff_row.split("|")[1:-1]][2] == f"{d:.3g} [{lo:.3g}, {hi:.3g}]"
    assert heatmap is not None
    assert heatmap[4]["mission_complete"] == [
        [float(np.mean([r["mission_complete"] == "true" for r in rows
                        if r[AXES[0]] == a and r[AXES[1]] == b])) for b in ("true", "false")]
        for a in ("1.0", "3.0")]
    assert "Wilson score interval" in text and "completed runs only" in text


def _newcombe(ka: int, na: int, kb: int, nb: int) -> tuple[float, float]:
    """Newcombe's hybrid score interval of ka/na - kb/nb from scipy's Wilson intervals."""
    pa, pb = ka / na, kb / nb
    (la, ua), (lb, ub) = _wilson(ka, na), _wilson(kb, nb)
    return (pa - pb - math.hypot(pa - la, ub - pb), pa - pb + math.hypot(ua - pa, pb - lb))


def test_sweep_figures_have_units_and_wilson_error_bars(
        reference: dict[tuple[str, ...], dict[str, str]], tmp_path: Path):
    from sar_viz.runs.figures import PlotOptions, figure_style
    from sar_viz.sweeps.plots import sweep_figures, write_sweep_plots

    sweep = load_sweep(_write(tmp_path, SWEEP))
    _, effects, heatmap = sweep_summary(sweep, _with_outcomes(reference))
    with figure_style() as plt:
        figures = sweep_figures(effects, heatmap)
        try:
            fig = figures["effect_assignment_alpha_b"]
            axes = [ax for ax in fig.axes if ax.get_visible()]
            assert [ax.get_ylabel().replace("\n", " ") for ax in axes] == [
                "mission complete [fraction]", "steps to complete, completed runs only [steps]",
                "mean avg. belief, steps 1-200 [-]", "terrain-std reduction after 200 steps [-]",
                "bipeds' mean abs. lateral slope [m/m]", "S1 rescued by a quadrotor [fraction]"]
            assert {ax.get_xlabel() for ax in axes} == {"assignment.alpha_b"}  # a weight: no unit
            # the fractions' error bars are their Wilson intervals
            (bars,) = axes[0].containers
            segments = bars.lines[2][0].get_segments()
            expected = [v for p in effects["assignment.alpha_b"]["mission_complete"]
                        for v in (p.low, p.high)]
            assert [v for s in segments for v in (s[0][1], s[1][1])] == pytest.approx(
                expected, abs=1e-12)
            heat = figures["heatmap_mean_lateral_slope"]
            assert heat.axes[0].get_xlabel() == "options.conflict_resolution"
            assert heat.axes[1].get_ylabel().replace("\n", " ") == (
                "bipeds' mean abs. lateral slope [m/m]")
            for f in figures.values():
                assert f.get_size_inches()[0] <= 7.16 + 1e-9
        finally:
            for f in figures.values():
                plt.close(f)
    written = write_sweep_plots(tmp_path / "plots", effects, heatmap,
                                PlotOptions(formats=("pdf",), dpi=72))
    assert len(written) == 2 + 6  # two axes' effects, six metrics' heatmaps
    assert all(p.suffix == ".pdf" and p.read_bytes().startswith(b"%PDF") for p in written)


# --------------------------------------------------------------------------------------------
# Dask
# --------------------------------------------------------------------------------------------


def test_local_cluster_of_2_workers_gives_the_rows_of_this_process(
        tmp_path: Path, reference: dict[tuple[str, ...], dict[str, str]]):
    """The 2-worker sweep of 8 runs: the table, the summary, the figures of the reference
    (the runs done in this process; the 1-worker LocalCluster gives them too, in
    test_cli_sweep_interrupted_by_sigint_then_resumed)."""
    from sar_viz.sweeps.dask_backend import DaskBackend

    sweep = load_sweep(_write(tmp_path, SWEEP))
    out = tmp_path / "out"
    with DaskBackend("local", workers=2) as backend:
        assert backend.workers() == 2
        assert "127.0.0.1" in backend.dashboard()
        env = backend.client.run(lambda: (os.environ.get("OPENBLAS_NUM_THREADS"),
                                          os.environ.get("MALLOC_TRIM_THRESHOLD_")))
        assert list(env.values()) == [("1", None)] * 2
        report = run_sweep(sweep, out, backend, progress=False)
    assert report.stats.done == 8 and report.stats.failed == 0
    rows = _rows(out)
    assert list(rows[0]) == [*AXES, "seed", *METRIC_COLUMNS, "run_s", "worker", "error"]
    assert _figures(rows) == reference
    workers = {r["worker"] for r in rows}
    assert len(workers) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers)
    summary = (out / "summary.md").read_text()
    assert "grid of 4 cells x 2 seeds = 8 runs" in summary and "0 failed" in summary
    assert "## assignment.alpha_b" in summary and "## options.conflict_resolution" in summary
    for name in ("effect_assignment_alpha_b", "effect_options_conflict_resolution",
                 "heatmap_mean_belief_200"):
        assert (out / "plots" / f"{name}.png").read_bytes().startswith(b"\x89PNG")
        assert (out / "plots" / f"{name}.pdf").read_bytes().startswith(b"%PDF")
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(out / "runs.parquet")
    assert table.num_rows == 8
    assert table.column("steps_run").to_pylist() == [int(r["steps_run"]) for r in rows]
    assert table.column("mean_belief_200").to_pylist() == [float(r["mean_belief_200"])
                                                           for r in rows]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)


def _wait_rows(out: Path, n: int, proc: subprocess.Popen[bytes], timeout_s: float) -> int:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if (out / "runs.csv").exists():
            rows = len(_rows(out))
            if rows >= n:
                return rows
        assert proc.poll() is None, "the sweep ended early"
        time.sleep(0.1)
    raise AssertionError(f"fewer than {n} rows after {timeout_s} s")


def test_separate_scheduler_with_a_worker_killed_mid_sweep(
        tmp_path: Path, reference: dict[tuple[str, ...], dict[str, str]]):
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen[bytes]] = []
    log = open(tmp_path / "cluster.log", "wb")  # noqa: SIM115
    try:
        procs.append(subprocess.Popen(
            [str(VENV_BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], env=ENV, stdout=log, stderr=log))
        for name in ("w0", "w1"):  # no nanny: a killed worker stays dead
            procs.append(subprocess.Popen(
                [str(VENV_BIN / "dask"), "worker", address, "--host", "127.0.0.1",
                 "--no-dashboard", "--nthreads", "1", "--no-nanny", "--name", name],
                env=ENV, stdout=log, stderr=log))
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            by_name = {info["name"]: addr
                       for addr, info in client.scheduler_info()["workers"].items()}
            out = tmp_path / "out"
            sweep_file = _write(tmp_path, SWEEP)
            cli = subprocess.Popen(
                [sys.executable, "-m", "sar_viz", "sweep", str(sweep_file), "--out", str(out),
                 "--scheduler", address], env=ENV, stdout=subprocess.PIPE,
                stderr=subprocess.PIPE)
            procs.append(cli)
            # kill w1 while it runs a mission (after the first row is in)
            t0 = time.monotonic()
            while not client.processing().get(by_name["w1"]) or not (
                    (out / "runs.csv").exists() and len(_rows(out)) >= 1):
                assert time.monotonic() - t0 < 180 and cli.poll() is None
                time.sleep(0.05)
            n_at_kill = len(_rows(out))
            procs[2].send_signal(signal.SIGKILL)
            procs[2].wait(timeout=10)
            stdout, stderr = cli.communicate(timeout=300)
        assert cli.returncode == 0, stderr.decode()
        assert "Dask scheduler " + address in stderr.decode()
        assert "8 runs (0 failed) of 8" in stdout.decode()
        rows = _rows(out)
        assert len(rows) == 8
        assert _figures(rows) == reference  # complete, no duplicates, the same figures
        late = [r["worker"] for r in rows[n_at_kill + 1:]]
        assert late and all(w == by_name["w0"] for w in late), (n_at_kill, late)
    finally:
        _stop(procs)
        log.close()


def test_cli_sweep_interrupted_by_sigint_then_resumed(
        tmp_path: Path, reference: dict[tuple[str, ...], dict[str, str]]):
    """`sar-viz sweep --workers 1` stopped by SIGINT keeps its rows; without --resume the
    directory is refused (before a cluster starts); --resume runs only the missing pairs, and
    the table has the reference's figures."""
    sweep_file = _write(tmp_path, SWEEP)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "sar_viz", "sweep", str(sweep_file), "--out", str(out),
               "--workers", "1"]
    procs: list[subprocess.Popen[bytes]] = []
    try:
        first = subprocess.Popen(command, env=ENV, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE)
        procs.append(first)
        _wait_rows(out, 2, first, timeout_s=240)
        first.send_signal(signal.SIGINT)
        stdout, stderr = first.communicate(timeout=120)
        assert first.returncode == 130, stderr.decode()
        assert "interrupted by SIGINT, --resume continues" in stdout.decode()
        kept = (out / "runs.csv").read_text().splitlines()
        done = len(kept) - 1
        assert 2 <= done < 8
        assert "interrupted" in (out / "summary.md").read_text()
        assert not (out / ".sar_viz-run.lock").exists()
        again = subprocess.run(command, env=ENV, capture_output=True, timeout=120)
        assert again.returncode == 1
        assert "pass --resume" in again.stderr.decode()
        assert len(again.stderr.decode().strip().splitlines()) == 1
        resumed = subprocess.run([*command, "--resume"], env=ENV, capture_output=True,
                                 timeout=300)
        assert resumed.returncode == 0, resumed.stderr.decode()
        assert f"{8 - done} runs (0 failed) of 8, {done} already in the table" \
            in resumed.stdout.decode()
        lines = (out / "runs.csv").read_text().splitlines()
        assert lines[: len(kept)] == kept  # the first session's rows are not rerun
        assert _figures(_rows(out)) == reference
    finally:
        _stop(procs)


def test_nan_free_reference_figures(reference: dict[tuple[str, ...], dict[str, str]]):
    # the figures compared above are real numbers, not empty cells that would compare equal
    for figures in reference.values():
        assert not math.isnan(float(figures["mean_belief_200"]))
        assert int(figures["steps_run"]) == 6


def test_a_workers_kept_mission_measures_as_new_missions_do():
    """A process resets its last run's mission for the next run of the same scenario and
    options (`sweeps.measure`): every run's figures equal those of a new mission's run, seeds
    repeated and interleaved; other options or another scenario get a mission of their own."""
    from sar_viz.sweeps import measure as measure_mod

    def figures(metrics: Any) -> dict[str, Any]:
        row = dataclasses.asdict(measure_mod.RunMetrics.of(metrics, sc))
        row.pop("tick_p50_ms")
        return row

    def new_mission(seed: int, options: MissionOptions) -> dict[str, Any]:
        measure_mod._kept.mission = None
        got = figures(measure_mod.measure(sc, options, seed, 40))
        measure_mod._kept.mission = None
        return got

    sc = load_scenario("tiny")
    plain, windless = MissionOptions(), MissionOptions(wind=False)
    expected = {(seed, o.wind): new_mission(seed, o) for seed in (1, 2) for o in (plain, windless)}
    measure_mod._kept.mission = None
    seen = []
    for seed, options in ((1, plain), (2, plain), (1, plain), (2, windless), (1, windless)):
        got = figures(measure_mod.measure(sc, options, seed, 40))
        assert got == expected[(seed, options.wind)], (seed, options)
        seen.append(measure_mod._kept.mission)
    assert seen[0] is seen[1] is seen[2]
    assert seen[3] is not seen[2] and seen[4] is seen[3]
    measure_mod.measure(load_scenario("paper_default"), plain, 1, 2)
    assert measure_mod._kept.mission is not seen[4]
    measure_mod._kept.mission = None
