"""`sar-viz benchmark`: suite files and their one-line errors, the runs' figures from their
StepRecords, the leaderboard recomputed from runs.csv with SciPy, --resume, the planner axes.

The CLI runs a tiny suite once (tiny, auction and a test plugin `nearest` with mpc, seeds 0
and 1, 25 steps) on a 2-worker LocalCluster on 127.0.0.1; `nearest` is registered by an entry
point (a dist-info folder on PYTHONPATH), so the Dask workers find it as an installed plugin.
"""

from __future__ import annotations

import csv
import importlib.util
import math
import os
import shutil
import statistics
import subprocess
import sys
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

from sar_viz.cli import main
from sar_viz.loop import Observer, StopRule, drive
from sar_viz.mission import Mission
from sar_viz.planner.policies import registry
from sar_viz.record import MissionView, StepRecord
from sar_viz.scenario import load_scenario
from sar_viz.sweeps.benchmark.run import run_benchmark
from sar_viz.sweeps.benchmark.suite import load_suite
from sar_viz.sweeps.engine import InProcessBackend
from sar_viz.sweeps.errors import SweepError
from sar_viz.sweeps.spec import load_sweep
from sar_viz.sweeps.stats import median_ci

ROOT = Path(__file__).resolve().parents[1]
PLUGINS = ROOT / "tests" / "plugins"
STEPS = 25
SUITE = f"""\
scenarios = ["tiny"]
search = ["auction", "nearest"]
motion = ["mpc"]
seeds = [0, 1]
steps = {STEPS}
"""
RUN_COLUMNS = ["scenario", "search", "motion", "seed", "steps_run", "mission_complete",
               "complete_step", "first_found_step", "subjects_found", "subjects_rescued",
               "lateral_slope_search", "distance_walked_per_biped_m",
               "distance_flown_per_quad_m", "tick_p50_ms", "policy_errors", "run_s", "worker",
               "error"]
TIMINGS = {"tick_p50_ms", "run_s", "worker"}
FIGURES = {  # leaderboard column -> (runs.csv column, how it is summarised)
    "complete_rate": ("mission_complete", "rate"),
    "steps_first_find_median": ("first_found_step", "median"),
    "steps_all_rescued_median": ("complete_step", "median"),
    "lateral_slope_search_mean": ("lateral_slope_search", "mean"),
    "distance_walked_per_biped_m": ("distance_walked_per_biped_m", "mean"),
    "distance_flown_per_quad_m": ("distance_flown_per_quad_m", "mean"),
    "tick_p50_ms": ("tick_p50_ms", "median"),
}
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
       "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A dist-info registering `nearest` (tests/plugins/bench_policies.py) and `ghost` (whose
    module does not exist) as search policies; on sys.path here, and the PYTHONPATH of the
    CLI's subprocesses."""
    folder = tmp_path_factory.mktemp("plugins")
    info = folder / "sar_viz_test_plugins-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: sar-viz-test-plugins\n"
                                   "Version: 0.1\n")
    (info / "entry_points.txt").write_text("[sar_viz.search_policies]\n"
                                           "nearest = bench_policies:NearestSearch\n"
                                           "ghost = sar_viz_no_such_module:Ghost\n")
    path = os.pathsep.join([str(folder), str(PLUGINS)])
    sys.path[:0] = [str(folder), str(PLUGINS)]
    registry.refresh()
    yield path
    sys.path.remove(str(folder))
    sys.path.remove(str(PLUGINS))
    registry.refresh()


def _write(folder: Path, text: str, name: str = "suite.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _cli(args: list[str], plugin_path: str,
         timeout: float = 240) -> subprocess.CompletedProcess[str]:
    env = {**ENV, "PYTHONPATH": plugin_path}
    return subprocess.run([sys.executable, "-m", "sar_viz", "benchmark", *args], env=env,
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory, plugin_path: str) -> Path:
    """The tiny suite through the real CLI on a 2-worker LocalCluster: its --out."""
    tmp = tmp_path_factory.mktemp("bench")
    suite = _write(tmp, SUITE)
    out = tmp / "out"
    done = _cli([str(suite), "--out", str(out), "--workers", "2", "--plot-format", "png"],
                plugin_path)
    assert done.returncode == 0, done.stderr
    assert f"4 runs (0 failed) of 4, 0 already in the table; wrote {out}" in done.stdout
    return out


# --------------------------------------------------------------------------------------------
# Independent references (NumPy / SciPy), from runs.csv's text
# --------------------------------------------------------------------------------------------


def _value(text: str) -> float:
    """A runs.csv / leaderboard.csv cell as a number (true / false: 1 / 0; empty: NaN)."""
    return {"true": 1.0, "false": 0.0, "": math.nan}[text] if text in ("true", "false", "") \
        else float(text)


def _wilson(k: int, n: int) -> tuple[float, float]:
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def _reference(kind: str, values: list[float]) -> tuple[float, float, float, int]:
    """(estimate, low, high, n) as SciPy computes them; NaN where there is none."""
    v = [x for x in values if not math.isnan(x)]
    n = len(v)
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    if kind == "rate":
        return (sum(v) / n, *_wilson(int(sum(v)), n), n)
    if kind == "median":
        ci = stats.quantile_test(np.array(v), q=statistics.median(v)).confidence_interval(0.95)
        if not (np.isfinite(ci.low) and np.isfinite(ci.high)):
            return statistics.median(v), math.nan, math.nan, n
        return statistics.median(v), float(ci.low), float(ci.high), n
    if n == 1:
        return v[0], math.nan, math.nan, 1
    ci = stats.ttest_1samp(v, 0.0).confidence_interval(0.95)
    return statistics.fmean(v), float(ci.low), float(ci.high), n


def _paired(kind: str, pairs: list[tuple[float, float]]) -> tuple[float, float, float, int]:
    if kind == "rate":
        n = len(pairs)
        ka, kb = int(sum(a for a, _ in pairs)), int(sum(b for _, b in pairs))
        pa, pb = ka / n, kb / n
        (la, ua), (lb, ub) = _wilson(ka, n), _wilson(kb, n)
        return (pa - pb, pa - pb - math.hypot(pa - la, ub - pb),
                pa - pb + math.hypot(ua - pa, pb - lb), n)
    return _reference(kind, [a - b for a, b in pairs if not (math.isnan(a) or math.isnan(b))])


def _check_leaderboard(board: list[dict[str, str]], runs: list[dict[str, str]],
                       seeds: set[str]) -> int:
    """Every figure of leaderboard.csv against the references; returns how many intervals
    were compared (so a test can insist that there were some)."""
    ok = [r for r in runs if not r["error"] and r["seed"] in seeds]
    compared = 0
    for row in board:
        mine = {r["seed"]: r for r in ok if (r["scenario"], r["search"], r["motion"])
                == (row["scenario"], row["search"], row["motion"])}
        ref = {r["seed"]: r for r in ok if (r["scenario"], r["search"], r["motion"])
               == (row["scenario"], "auction", "mpc")}
        assert int(row["runs"]) == len(mine)
        for name, (column, kind) in FIGURES.items():
            expected = _reference(kind, [_value(r[column]) for r in mine.values()])
            got = [_value(row[name + s]) for s in ("", "_lo", "_hi")] + [int(row[name + "_n"])]
            assert got == pytest.approx(list(expected), rel=1e-12, abs=1e-12, nan_ok=True), name
            compared += not math.isnan(expected[1])
            if (row["search"], row["motion"]) == ("auction", "mpc"):
                assert row[name + "_diff"] == row[name + "_diff_n"] == ""
                continue
            pairs = [(_value(mine[s][column]), _value(ref[s][column])) for s in mine if s in ref]
            expected = _paired(kind, pairs)
            got = [_value(row[name + s]) for s in ("_diff", "_diff_lo", "_diff_hi")] + \
                [int(row[name + "_diff_n"])]
            assert got == pytest.approx(list(expected), rel=1e-12, abs=1e-12, nan_ok=True), name
            compared += not math.isnan(expected[1])
    return compared


# --------------------------------------------------------------------------------------------
# The CLI's files
# --------------------------------------------------------------------------------------------


def test_cli_writes_runs_leaderboard_markdown_and_plots(bench: Path):
    runs = _csv(bench / "runs.csv")
    assert list(runs[0]) == RUN_COLUMNS
    assert sorted((r["search"], r["seed"]) for r in runs) == [
        ("auction", "0"), ("auction", "1"), ("nearest", "0"), ("nearest", "1")]
    assert all(r["error"] == "" and r["steps_run"] == str(STEPS) for r in runs)
    assert all(r["worker"].startswith("tcp://127.0.0.1:") for r in runs)
    board = _csv(bench / "leaderboard.csv")
    header = list(board[0])
    assert header[:4] == ["scenario", "search", "motion", "runs"]
    for name in FIGURES:
        for suffix in ("", "_lo", "_hi", "_diff", "_diff_lo", "_diff_hi"):
            assert name + suffix in header
    assert [(r["scenario"], r["search"], r["motion"]) for r in board] == [
        ("tiny", "auction", "mpc"), ("tiny", "nearest", "mpc")]
    text = (bench / "leaderboard.md").read_text()
    assert "1 scenario x 2 methods x seeds 0-1 (2 seeds)" in text
    assert "seeds 0-1 (2 seeds)" in text and f"steps: {STEPS} per run" in text
    assert "Command: `sar-viz benchmark " in text and "--workers 2`" in text
    assert "| auction + mpc | 2 |" in text and "| nearest + mpc | 2 |" in text
    table = [line for line in text.splitlines() if line.startswith("| auction + mpc")][0]
    assert table.count("|") == 1 + 2 + len(FIGURES)  # no cell breaks the table
    png = bench / "plots" / "leaderboard_tiny.png"
    assert png.read_bytes().startswith(b"\x89PNG")
    # the two methods differ (else their comparison would prove little)
    by = {(r["search"], r["seed"]): r for r in runs}
    assert by[("auction", "0")]["distance_flown_per_quad_m"] != \
        by[("nearest", "0")]["distance_flown_per_quad_m"]


def test_the_leaderboard_is_recomputed_from_runs_csv(bench: Path):
    runs = _csv(bench / "runs.csv")
    assert _check_leaderboard(_csv(bench / "leaderboard.csv"), runs, {"0", "1"}) > 0


class _Records(Observer):
    def __init__(self) -> None:
        self.records: list[StepRecord] = []

    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        self.records.append(record)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        self.records.append(record)


def test_run_figures_are_what_the_step_records_say(bench: Path):
    """auction + mpc, seed 0, again in this process: the row's figures from its records."""
    scenario = load_scenario("tiny")
    mission = Mission(scenario, seed=0)
    observer = _Records()
    drive(mission, StopRule(STEPS), [observer])
    records = observer.records
    found = [e.step for r in records for e in r.events if e.kind == "found"]
    bipeds = [r.id for r in scenario.robots if r.kind == "biped"]
    quads = [r.id for r in scenario.robots if r.kind == "quadrotor"]

    def path(rid: str) -> float:
        xyz = np.array([[p.position_m for p in r.robots if p.id == rid][0] for r in records])
        return float(np.sum(np.linalg.norm(np.diff(xyz, axis=0), axis=1)))

    slopes = [abs(p.lateral_slope) for r in records[1:] for p in r.robots
              if p.id in bipeds and p.task == "SEARCH"]
    complete = [r.step for r in records if r.mission_complete]
    row = next(r for r in _csv(bench / "runs.csv")
               if (r["search"], r["seed"]) == ("auction", "0"))
    assert row["first_found_step"] == str(min(found)) and found  # found within the steps
    assert row["subjects_found"] == str(len({e.subject_id for r in records for e in r.events
                                             if e.kind == "found"}))
    assert row["complete_step"] == (str(complete[0]) if complete else "")
    assert row["mission_complete"] == ("true" if complete else "false")
    assert float(row["lateral_slope_search"]) == pytest.approx(np.mean(slopes), rel=1e-12)
    assert float(row["distance_walked_per_biped_m"]) == pytest.approx(
        np.mean([path(b) for b in bipeds]), rel=1e-12)
    assert float(row["distance_flown_per_quad_m"]) == pytest.approx(
        np.mean([path(q) for q in quads]), rel=1e-12)
    ticks = [r.stage_ms["tick"] for r in records[1:]]
    assert 0 < float(row["tick_p50_ms"]) < 10 * max(ticks) + 1000  # a timing: only sane


def test_resume_runs_only_the_missing_run(bench: Path, tmp_path: Path, plugin_path: str):
    out = tmp_path / "out"
    shutil.copytree(bench, out)
    lines = (out / "runs.csv").read_text().splitlines(keepends=True)
    (out / "runs.csv").write_text("".join(lines[:-1]))  # the last run is lost
    suite = _write(tmp_path, SUITE)
    again = _cli([str(suite), "--out", str(out), "--workers", "1"], plugin_path)
    assert again.returncode == 1
    assert again.stderr.strip().count("\n") == 0 and "pass --resume" in again.stderr
    resumed = _cli([str(suite), "--out", str(out), "--workers", "1", "--resume",
                    "--plot-format", "png"], plugin_path)
    assert resumed.returncode == 0, resumed.stderr
    assert "1 runs (0 failed) of 4, 3 already in the table" in resumed.stdout
    now = (out / "runs.csv").read_text().splitlines(keepends=True)
    assert now[:-1] == lines[:-1]  # the done runs are not run again
    last_before, last_now = (next(csv.DictReader([lines[0], x])) for x in (lines[-1], now[-1]))
    assert {k: v for k, v in last_now.items() if k not in TIMINGS} == \
        {k: v for k, v in last_before.items() if k not in TIMINGS}


# --------------------------------------------------------------------------------------------
# The statistics, on made-up rows with outcomes that vary
# --------------------------------------------------------------------------------------------


def _made_up_rows(seeds: int) -> list[dict[str, str]]:
    rng = np.random.default_rng(7)
    rows = []
    for search in ("auction", "nearest"):
        for seed in range(seeds):
            complete = rng.random() < (0.8 if search == "auction" else 0.5)
            found = rng.random() < 0.9
            step = int(rng.integers(40, 200))
            row = {c: "" for c in RUN_COLUMNS}
            row.update(scenario="tiny", search=search, motion="mpc", seed=str(seed),
                       steps_run=str(step if complete else 300),
                       mission_complete="true" if complete else "false",
                       complete_step=str(step) if complete else "",
                       first_found_step=str(int(rng.integers(5, 40))) if found else "",
                       subjects_found="2", subjects_rescued="2" if complete else "1",
                       lateral_slope_search=repr(float(rng.uniform(0.02, 0.08))),
                       distance_walked_per_biped_m=repr(float(rng.uniform(5, 30))),
                       distance_flown_per_quad_m=repr(float(rng.uniform(20, 60))),
                       tick_p50_ms=repr(float(rng.uniform(20, 40))), policy_errors="0",
                       run_s="1.0", worker="here")
            rows.append(row)
    rows[3]["lateral_slope_search"] = ""  # a run without a biped searching
    rows[-1]["error"] = "RuntimeError: boom"  # a failed run: left out, unpaired
    extra = dict(rows[0], seed="99")  # a seed of an earlier suite: not this one's
    return [*rows, extra]


def test_the_leaderboard_statistics_are_scipys_on_varied_runs(tmp_path: Path,
                                                              plugin_path: str):
    seeds = 14
    suite = load_suite(_write(tmp_path, SUITE.replace("seeds = [0, 1]",
                                                      f"seeds = {{ count = {seeds} }}")))
    out = tmp_path / "out"
    out.mkdir()
    rows = _made_up_rows(seeds)
    with open(out / "runs.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=RUN_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)

    def rerun(task: Any) -> Any:  # the failed run is run again on --resume; make it fail again
        raise RuntimeError("boom")

    report = run_benchmark(suite, out, InProcessBackend(), resume=True, progress=False,
                           fn=rerun)
    assert report.stats.done == 1 and report.stats.failed == 1 and report.already == 27
    board = _csv(out / "leaderboard.csv")
    kept = _csv(out / "runs.csv")
    compared = _check_leaderboard(board, kept, {str(s) for s in range(seeds)})
    assert compared >= 10  # intervals exist here: medians of >= 6 runs, means, rates
    nearest = board[1]
    assert int(nearest["runs"]) == seeds - 1 and int(nearest["complete_rate_diff_n"]) == seeds - 1
    assert "## Failed runs (1)" in (out / "leaderboard.md").read_text()


def test_median_interval_is_scipys_order_statistic_interval():
    rng = np.random.default_rng(3)
    for n in range(1, 41):
        x = rng.normal(size=n)
        median, low, high = median_ci(list(x))
        ci = stats.quantile_test(x, q=0.0).confidence_interval(0.95)
        assert median == pytest.approx(float(np.median(x)))
        if n < 6:  # 95 % is out of reach: no interval
            assert math.isnan(low) and math.isnan(high) and not np.isfinite(ci.low)
        else:
            assert (low, high) == (ci.low, ci.high)
    assert all(math.isnan(v) for v in median_ci([]))


# --------------------------------------------------------------------------------------------
# Suite files
# --------------------------------------------------------------------------------------------

BAD_SUITES = [
    ("seedz = [0]\n" + SUITE, "seedz: unknown key; did you mean 'seeds'?"),
    (SUITE.replace('"nearest"', '"neerest"'),
     "search[1]: unknown search policy 'neerest' (expected one of auction, "),
    (SUITE.replace('"nearest"', '"ghost"'),
     "search[1]: search policy 'ghost' (sar-viz-test-plugins 0.1) is registered but its module "
     "sar_viz_no_such_module is not installed"),
    (SUITE.replace('"nearest"', '"auction"'), "search[1]: expected distinct names, got "
                                              "'auction' twice"),
    (SUITE.replace('motion = ["mpc"]', 'motion = []'), "motion: expected a non-empty array"),
    (SUITE.replace('motion = ["mpc"]', 'motion = ["mpc"]\npairs = [{ search = "auction" }]'),
     "pairs[0].motion: missing required key"),
    (SUITE.replace("seeds = [0, 1]", "seeds = { count = 600000 }"),
     "seeds: expected at most 1000000 runs (scenarios x methods x seeds), got 1 x 2 x 600000"),
    (SUITE.replace("seeds = [0, 1]", "seeds = [0, -1]"), "seeds[1]: expected a seed"),
    (SUITE.replace("seeds = [0, 1]", "seeds = [1, 1]"), "seeds[1]: expected distinct seeds"),
    (SUITE.replace("seeds = [0, 1]", "seeds = { count = 0 }"), "seeds.count: expected an "
                                                                 "integer in [1, 1000000]"),
    (SUITE.replace("seeds = [0, 1]", "seeds = { count = 2, begin = 3 }"),
     "seeds.begin: unknown key (valid keys: count, start)"),
    (SUITE.replace("seeds = [0, 1]\n", ""), "seeds: missing required key"),
    (SUITE.replace(f"steps = {STEPS}", "steps = 0"), "steps: expected an integer in [1, 20000]"),
    (SUITE.replace('["tiny"]', "[]"), "scenarios: expected a non-empty array"),
    (SUITE.replace('["tiny"]', '["no_such_map"]'), "scenarios[0]: "),
    (SUITE.replace('["tiny"]', '["tiny", "tiny"]'),
     "scenarios[1]: the same label as scenarios[0] ('tiny')"),
    (SUITE.replace('["tiny"]', '[{ scenario = "tiny", sead = 1 }]'),
     "scenarios[0].sead: unknown key; did you mean 'seed'?"),
    (SUITE.replace('["tiny"]', '[{ scenario = "tiny", seed = 1 }]'),
     "scenarios[0].seed: a seed is for generate = { ... }"),
    (SUITE.replace('["tiny"]', "[3]"), "scenarios[0]: expected a bundled scenario name"),
    (SUITE.replace('["tiny"]', '[{ scenario = "tiny", name = "a|b" }]'),
     "scenarios[0].name: expected a non-empty line of at most 64 printable characters"),
    (SUITE.replace('["tiny"]', "[" + ", ".join(['"nope"'] * 65) + "]"),
     "scenarios: expected at most 64 scenarios, got 65"),  # before any is loaded
]


@pytest.mark.parametrize(("text", "expected"), BAD_SUITES)
def test_bad_suite_files_give_one_line_naming_file_key_and_value(
        tmp_path: Path, plugin_path: str, capsys: pytest.CaptureFixture[str], text: str,
        expected: str):
    suite = _write(tmp_path, text)
    assert main(["benchmark", str(suite), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith(f"error: {suite}: "), err
    assert expected in err, err
    assert not (tmp_path / "out").exists()  # refused before anything was made


def test_unknown_policy_lists_the_registered_ones(tmp_path: Path, plugin_path: str):
    with pytest.raises(SweepError) as caught:
        load_suite(_write(tmp_path, SUITE.replace('"mpc"', '"mpcc"')))
    assert caught.value.key == "motion[0]"
    assert f"(expected one of {', '.join(registry.names('motion'))})" in str(caught.value)


def test_a_missing_suite_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    assert main(["benchmark", "no_such_suite"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such suite file (bundled suites: " in err


# --------------------------------------------------------------------------------------------
# Generated scenarios
# --------------------------------------------------------------------------------------------


def _stand_in_generator() -> tuple[types.ModuleType, list[dict[str, Any]]]:
    """A `sar_viz.generate` with the real one's entry points, recording what it is asked."""
    asked: list[dict[str, Any]] = []
    module = types.ModuleType("sar_viz.generate")

    class GenerateError(ValueError):
        def __init__(self, option: str, detail: str) -> None:
            super().__init__(f"--{option}: {detail}")
            self.option, self.detail = option, detail

    class Options:
        def __init__(self, table: dict[str, Any]) -> None:
            self.table = table

        def default_name(self) -> str:
            return f"gen-{self.table['size']}-s{self.table['seed']}"

    def options_from_table(table: dict[str, Any]) -> Options:
        asked.append(dict(table))
        if table.get("size") == "1x1":
            raise GenerateError("size_m", "expected WxH in metres, got '1x1'")
        return Options(table)

    def generated_scenario(options: Options, name: str | None = None) -> Any:
        import dataclasses

        return dataclasses.replace(load_scenario("tiny"), name=name or options.default_name())

    module.GenerateError = GenerateError  # type: ignore[attr-defined]
    module.options_from_table = options_from_table  # type: ignore[attr-defined]
    module.generated_scenario = generated_scenario  # type: ignore[attr-defined]
    return module, asked


def test_generated_entries_go_through_the_generator(
        tmp_path: Path, plugin_path: str, monkeypatch: pytest.MonkeyPatch):
    module, asked = _stand_in_generator()
    monkeypatch.setitem(sys.modules, "sar_viz.generate", module)
    text = SUITE.replace('["tiny"]', '[{ generate = { size = "30x20", bipeds = 3 }, seed = 2 },'
                                     ' { generate = { size = "30x20" }, name = "mine" }]')
    suite = load_suite(_write(tmp_path, text))
    assert asked == [{"size": "30x20", "bipeds": 3, "seed": 2}, {"size": "30x20", "seed": 0}]
    assert [e.label for e in suite.scenarios] == ["gen-30x20-s2", "mine"]
    assert [c.values[0][1] for c in suite.cells] == ["gen-30x20-s2"] * 2 + ["mine"] * 2
    assert suite.cells[1].scenario.planner.search == "nearest"
    for bad, key in (('{ generate = { size = "1x1" } }', "scenarios[0].generate.size: "
                                                          "expected WxH in metres, got '1x1'"),
                     ('{ generate = { size = "9x9", seed = 1 } }', "scenarios[0].generate.seed"),
                     ('{ generate = 3 }', "scenarios[0].generate: expected a table"),
                     ('{ generate = {}, scenario = "tiny" }', "scenarios[0]: expected either")):
        with pytest.raises(SweepError) as caught:
            load_suite(_write(tmp_path, SUITE.replace('["tiny"]', f"[{bad}]")))
        assert key in str(caught.value)


def test_generated_entries_with_the_real_generator(tmp_path: Path, plugin_path: str):
    pytest.importorskip("sar_viz.generate", reason="sar_viz.generate is not in this branch yet")
    text = SUITE.replace('["tiny"]', '[{ generate = { size = "30x20", bipeds = 3, '
                                     'quadrotors = 1, subjects = 2 }, seed = 2 }]')
    suite = load_suite(_write(tmp_path, text))
    scenario = suite.cells[0].scenario
    assert scenario.map.size_m == (30.0, 20.0) and len(scenario.robots) == 4
    assert suite.scenarios[0].label.startswith("gen-30x20")
    with pytest.raises(SweepError) as caught:
        load_suite(_write(tmp_path, text.replace("bipeds = 3", "bipeds = 99")))
    assert "scenarios[0].generate.bipeds: expected an integer in [0, " in str(caught.value)


# --------------------------------------------------------------------------------------------
# Sweep axes planner.search / planner.motion, and the bundled suites
# --------------------------------------------------------------------------------------------


def test_sweep_axes_set_the_planner_policies(tmp_path: Path, plugin_path: str):
    sweep = load_sweep(_write(tmp_path, 'scenario = "tiny"\nseeds = [0]\nsteps = 2\n[axes]\n'
                                        '"planner.search" = ["auction", "nearest"]\n'
                                        '"planner.motion" = ["mpc"]\n', "sweep.toml"))
    assert [(c.scenario.planner.search, c.scenario.planner.motion) for c in sweep.cells] == [
        ("auction", "mpc"), ("nearest", "mpc")]
    totals = []
    for cell in sweep.cells:  # the policy the cell names is the one that plans
        record = Mission(cell.scenario, seed=0).step()
        totals.append([t.total for t in record.targets])
    assert all(math.isfinite(t) for t in totals[0]) and all(math.isnan(t) for t in totals[1])
    with pytest.raises(SweepError) as caught:
        load_sweep(_write(tmp_path, 'scenario = "tiny"\nseeds = [0]\n[axes]\n'
                                    '"planner.search" = ["auction", "nope"]\n', "bad.toml"))
    assert 'axes."planner.search"[1]: the scenario loader refuses it: expected one of ' \
        "auction, " in str(caught.value)


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ImportError:
        return False


@pytest.mark.parametrize("name", ["default", "quick"])
def test_bundled_suites_load_within_their_budget(name: str, monkeypatch: pytest.MonkeyPatch):
    # the baselines and the generator may not be in this branch yet: stand-ins then (the
    # suite's structure is what is checked here, not the policies)
    stand_ins = {"search": "sar_viz.planner.policies.auction_search:AuctionSearch",
                 "motion": "sar_viz.planner.policies.mpc_motion:MPCMotion"}
    for role, table in (("search", registry._BUILTIN_SEARCH),
                        ("motion", registry._BUILTIN_MOTION)):
        for policy, target in list(table.items()):
            if not _installed(target.partition(":")[0]):
                monkeypatch.setitem(table, policy, stand_ins[role])
    if not _installed("sar_viz.generate"):
        monkeypatch.setitem(sys.modules, "sar_viz.generate", _stand_in_generator()[0])
    suite = load_suite(name)
    assert suite.methods[0].label == "auction + mpc"
    searches = {m.search for m in suite.methods}
    if name == "default":  # every built-in search policy, mpc, and direct once
        assert searches == set(registry._BUILTIN_SEARCH)
        assert {m.motion for m in suite.methods} == set(registry._BUILTIN_MOTION)
        assert {e.label for e in suite.scenarios} >= {"tiny", "paper_default", "windy", "rugged",
                                                      "large_team"}
    steps = sum(t.steps for t in suite.tasks())
    assert steps <= {"default": 180_000, "quick": 3_000}[name]  # docs/benchmark.md's estimate
