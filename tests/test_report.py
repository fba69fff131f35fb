"""Run directories: rows written as the run goes; an interrupted run keeps them and says so.
The progress bar: silent unless stderr is a terminal or it is asked for. The plots: units,
time in seconds, the subjects' events, the automata's meanings, PNG + PDF (+ SVG)."""

from __future__ import annotations

import csv
import json
import struct
from pathlib import Path

import pytest

from sar_viz.mission import Mission
from sar_viz.runs import progress
from sar_viz.runs.figures import PlotOptions, figure_style, parse_formats, unit_of_key
from sar_viz.runs.metrics_csv import metrics_columns
from sar_viz.runs.plots import RUN_FIGURES, run_figures, write_plots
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


# --------------------------------------------------------------------------------------------
# plots/
# --------------------------------------------------------------------------------------------

D_S = 0.5  # the synthetic run's mpc.step_s


def _synthetic_run(run_dir: Path, steps: int = 20) -> None:
    """A run directory as RunWriter leaves it, with known events: S1 found at step 4 and
    rescued at 9 (its automaton: 0 waiting for `found`, 1 for `rescued_quad`, 3 accepted), S2
    never found."""
    run_dir.mkdir(parents=True, exist_ok=True)
    waits = {0: "found", 1: "rescued_quad", 3: "accepted"}
    with open(run_dir / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "t_s", "avg_belief", "avg_terrain_std", "lateral_slope_b0",
                    "task_b0", "task_q0", "automaton_S1", "automaton_S2", "waiting_for_S1",
                    "waiting_for_S2"])
        for k in range(steps + 1):
            state = 0 if k < 4 else 1 if k < 9 else 3
            w.writerow([k, k * D_S, 0.1 / (1 + k), 0.2 - 0.005 * k, 0.01 * k, "SEARCH",
                        "RESCUE_QUAD" if 4 <= k < 9 else "SEARCH", state, 0, waits[state],
                        "found"])
    (run_dir / "scenario.toml").write_text(f"[mpc]\nstep_s = {D_S}\n")
    (run_dir / "summary.json").write_text(json.dumps({"subjects": {
        "S1": {"found_step": 4, "rescued_step": 9, "rescued_by": "quadrotor"},
        "S2": {"found_step": None, "rescued_step": None, "rescued_by": None}}}))


def test_run_figures_have_units_time_in_seconds_events_and_automaton_meanings(tmp_path: Path):
    _synthetic_run(tmp_path)
    with figure_style() as plt:
        figures = run_figures(tmp_path)
        try:
            assert list(figures) == list(RUN_FIGURES)
            assert {n: f.axes[0].get_ylabel() for n, f in figures.items() if n != "timeline"} \
                == {"avg_belief": "average belief [-]", "terrain_std": "average terrain std [m]",
                    "lateral_slopes": "|lateral slope| [m/m]"}
            for name, fig in figures.items():
                ax = fig.axes[0]
                fig.canvas.draw()  # a secondary axis takes its limits when drawn
                (top,) = ax.child_axes
                assert top.get_xlabel() == "time t = step × D [s]"
                lo, hi = ax.get_xlim()
                assert top.get_xlim() == pytest.approx((D_S * lo, D_S * hi)), name
                # S1's found (step 4, dotted) and rescued (step 9, solid) lines, named
                lines = {(tuple(line.get_xdata()), line.get_linestyle()) for line in ax.lines}
                assert ((4, 4), ":") in lines and ((9, 9), "-") in lines, name
                texts = {t.get_text() for t in ax.texts}
                assert {"S1 found", "S1 rescued"} <= texts, name
                assert not any(t.startswith("S2") for t in texts)  # S2 was never found
                assert fig.get_size_inches()[0] in (pytest.approx(3.5), pytest.approx(7.16))
            timeline = figures["timeline"]
            automata = timeline.axes[1]
            assert automata.get_xlabel() == f"step (D = {D_S:g} s)"
            legend = automata.get_legend()
            assert legend.get_title().get_text() == "automaton waits for"
            assert [t.get_text() for t in legend.get_texts()] == [
                "nothing: accepted (done)", "found", "rescued_quad"]
            assert {t.get_text() for t in automata.texts} >= {"q0", "q1", "q3"}
        finally:
            for fig in figures.values():
                plt.close(fig)


def test_plots_are_png_and_pdf_at_the_dpi_asked_and_svg_when_asked(tmp_path: Path):
    _synthetic_run(tmp_path)
    written = write_plots(tmp_path)  # the default: PNG at 300 dpi and PDF
    assert sorted(p.name for p in written) == sorted(
        f"{n}.{ext}" for n in RUN_FIGURES for ext in ("png", "pdf"))
    for name in RUN_FIGURES:
        pdf = (tmp_path / "plots" / f"{name}.pdf").read_bytes()
        assert pdf.startswith(b"%PDF") and pdf.rstrip().endswith(b"%%EOF")
        assert b"/FontFile2" in pdf and b"/Type3" not in pdf  # TrueType embedded, as asked
        assert b"CreationDate" not in pdf  # the same run draws the same file
    assert _png_size(tmp_path / "plots" / "avg_belief.png") == (1050, 690)  # 3.5 x 2.3 in
    assert _png_size(tmp_path / "plots" / "timeline.png")[0] == round(7.16 * 300)
    written = write_plots(tmp_path, PlotOptions(formats=("png", "svg"), dpi=100))
    assert {p.suffix for p in written} == {".png", ".svg"}
    assert _png_size(tmp_path / "plots" / "avg_belief.png") == (350, 230)
    svg = (tmp_path / "plots" / "lateral_slopes.svg").read_text()
    assert svg.startswith("<?xml") and "<svg" in svg


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n")
    return struct.unpack(">II", data[16:24])


def test_plot_options_refuse_what_they_cannot_draw():
    assert parse_formats(" PDF, png ,svg") == ("png", "pdf", "svg")
    with pytest.raises(ValueError, match="'png,jpg'"):
        parse_formats("png,jpg")
    with pytest.raises(ValueError, match="expected 50..1200, got 5000"):
        PlotOptions(dpi=5000)
    with pytest.raises(ValueError, match="got tiff"):
        PlotOptions(formats=("tiff",))
    assert [unit_of_key(k) for k in ("mpc.step_s", "map.size_m", "biped.v_max_mps",
                                     "assignment.alpha_b", "options.wind",
                                     "sensors.quad_terrain_every_steps")] == [
        "s", "m", "m/s", None, None, "steps"]
