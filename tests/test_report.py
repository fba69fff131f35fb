"""Run directories: rows written as the run goes; an interrupted run keeps them and says so.
The progress bar: silent unless stderr is a terminal or it is asked for."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from sar_viz.mission import Mission
from sar_viz.runs import progress
from sar_viz.runs.metrics_csv import metrics_columns
from sar_viz.runs.progress import ProgressBar
from sar_viz.runs.rundir import RunWriter
from sar_viz.scenario import load_scenario, scenario_to_toml


def test_interrupted_run_keeps_its_rows_and_says_it_was_interrupted(tmp_path: Path):
    sc = load_scenario("tiny")
    mission = Mission(sc, seed=1)
    with pytest.raises(KeyboardInterrupt):
        with RunWriter(tmp_path, sc, scenario_to_toml(sc), 1, {}) as writer:
            writer.write(mission.reset(1))
            for _ in range(4):
                writer.write(mission.step())
                # rows are on disk while the run goes, not only at the end
                with open(tmp_path / "metrics.csv") as f:
                    assert len(f.readlines()) == 1 + 1 + mission.step_index
            raise KeyboardInterrupt
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["steps_run"] == 4
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    assert len(rows) == 5 and list(rows[0]) == metrics_columns(sc)


def test_summary_reduction_and_slopes_follow_the_rows(tmp_path: Path):
    sc = load_scenario("tiny")
    mission = Mission(sc, seed=2)
    with RunWriter(tmp_path, sc, scenario_to_toml(sc), 2, {}) as writer:
        writer.write(mission.reset(2))
        for _ in range(10):
            writer.write(mission.step())
    summary = json.loads((tmp_path / "summary.json").read_text())
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    first, last = float(rows[0]["avg_terrain_std"]), float(rows[-1]["avg_terrain_std"])
    assert summary["terrain_std_reduction"] == pytest.approx((first - last) / first)
    for biped in ("biped_0", "biped_1"):
        values = [abs(float(r[f"lateral_slope_{biped}"])) for r in rows[1:]]
        assert summary["mean_abs_lateral_slope"][biped] == pytest.approx(sum(values) / 10)
    assert summary["interrupted"] is False


def test_progress_bar_is_silent_off_a_terminal_unless_asked(capsys: pytest.CaptureFixture[str],
                                                            monkeypatch: pytest.MonkeyPatch):
    for setting in (False, True):  # pytest's stderr is not a terminal
        bar = ProgressBar(5, "run", setting)
        assert not bar.shown
        bar.update(3, "1 failed")
        bar.close()
    assert capsys.readouterr() == ("", "")
    # asked for: one plain line a redraw (no carriage returns), the count, ETA and note in it
    monkeypatch.setattr(progress, "LOG_EVERY_S", 0.0)
    bar = ProgressBar(4, "run", "always")
    for done in range(1, 5):
        bar.update(done, f"{done // 2} failed")
    bar.close()
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert out == "" and "\r" not in err and err.endswith("\n")
    assert "0/4" in lines[0] and "<?" in lines[0]  # the ETA, unknown before the first run
    assert "4/4" in lines[-1] and "2 failed" in lines[-1] and "<00:00" in lines[-1]
    assert sum("4/4" in line for line in lines) == 1  # the final state once, not twice
