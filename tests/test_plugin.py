"""A third-party search policy, pip-installed into its own environment, appears wherever a
built-in does: `sar-viz policies`, `run --search`, a sweep axis (the GUI's dropdown is in
tests/test_browser.py). And the pattern it flies is the one its docstring promises."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from plugin_env import PLUGIN, PLUGIN_POLICY

ROOT = Path(__file__).resolve().parents[1]


def _sar_viz(python: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["OPENBLAS_NUM_THREADS"] = "1"
    return subprocess.run([str(python), "-m", "sar_viz", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_the_installed_plugin_is_listed_with_its_origin(plugin_python: Path,
                                                        tmp_path: Path) -> None:
    done = _sar_viz(plugin_python, "policies", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    line = next(s for s in done.stdout.splitlines() if s.strip().startswith(PLUGIN_POLICY))
    assert "expanding-square" in line and "[sar-viz-expanding-square 0.1.0]" in line, line
    # ... and not in this (the test's own) environment, where it is not installed
    from sar_viz.planner.policies import registry

    assert PLUGIN_POLICY not in registry.names("search")


def test_run_with_the_plugin_plans_with_it(plugin_python: Path, tmp_path: Path) -> None:
    done = _sar_viz(plugin_python, "run", "--scenario", "tiny", "--steps", "25", "--quiet",
                    "--search", PLUGIN_POLICY, "--out", "out", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert f'search = "{PLUGIN_POLICY}"' in (tmp_path / "out" / "scenario.toml").read_text()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["planner"] == {"search": PLUGIN_POLICY, "motion": "mpc"}, summary
    from sar_viz.runs.statelog import read_state_log

    with read_state_log(tmp_path / "out") as log:
        records = [log.record(k) for k in log.steps]
    # The plugin's targets are squares' corners: none is an auction candidate's cell centre
    # ... and a searcher's consecutive targets differ along one axis only (a leg), or are the
    # first datum.
    for rid in ("quad_0",):
        targets = []
        for r in records:
            robot = next(x for x in r.robots if x.id == rid)
            if robot.task == "SEARCH" and (not targets or targets[-1] != robot.target_m):
                targets.append(robot.target_m)
        assert len(targets) >= 3, targets
        for a, b in zip(targets[1:], targets[2:], strict=False):
            assert min(abs(a[0] - b[0]), abs(a[1] - b[1])) < 1e-9, (a, b)


def test_a_sweep_axis_takes_the_plugin(plugin_python: Path, tmp_path: Path) -> None:
    (tmp_path / "study.toml").write_text(
        'scenario = "tiny"\nseeds = [0]\nsteps = 15\n[axes]\n'
        f'"planner.search" = ["auction", "{PLUGIN_POLICY}"]\n')
    done = _sar_viz(plugin_python, "sweep", "study.toml", "--out", "out", "--workers", "1",
                    "--quiet", "--plot-format", "png", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    with open(tmp_path / "out" / "runs.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["planner.search"] for r in rows) == ["auction", PLUGIN_POLICY], rows
    assert all(r.get("error", "") == "" for r in rows), rows


def test_an_unknown_policy_is_one_line_naming_the_choices(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "sar_viz", "run", "--scenario", "tiny",
                           "--search", "expanding_squar", "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        "error: --search: expected one of auction, greedy, hungarian, lawnmower, frontier, "
        "random, got 'expanding_squar' (see `sar-viz policies`)"]
    assert not (tmp_path / "o").exists()


# -- the pattern itself, against the IAMSAR manual's description -----------------------------

@pytest.fixture()
def expanding_square(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.syspath_prepend(str(PLUGIN / "src"))
    import sar_viz_expanding_square

    return sar_viz_expanding_square


def test_the_square_legs_grow_by_one_spacing_every_second_leg(expanding_square) -> None:
    spacing = 2.0
    points = [expanding_square.square_waypoint((10.0, 10.0), k, spacing, 0) for k in range(7)]
    # east 1, north 1, west 2, south 2, east 3, north 3 (the manual's figure, by hand)
    assert points == [(10.0, 10.0), (12.0, 10.0), (12.0, 12.0), (8.0, 12.0), (8.0, 8.0),
                      (14.0, 8.0), (14.0, 14.0)]
    # a quarter turn later for the next robot
    assert expanding_square.square_waypoint((10.0, 10.0), 1, spacing, 1) == (10.0, 12.0)
