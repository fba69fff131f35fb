"""The `sar-viz` command as a user runs it: real subprocesses, exit codes, files written."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def sar_viz(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sar_viz", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)


def test_scenarios_lists_every_bundled_file_with_a_description():
    out = sar_viz("scenarios")
    assert out.returncode == 0, out.stderr
    names = {line.split()[0] for line in out.stdout.splitlines() if line.strip()}
    bundled = {p.stem for p in (ROOT / "sar_viz" / "scenarios").glob("*.toml")}
    assert bundled <= names
    assert {"paper_default", "windy", "rugged", "large_team"} <= names
    for line in out.stdout.splitlines():
        assert len(line.split(maxsplit=1)) == 2, f"no description: {line!r}"


def test_check_summarizes_a_valid_scenario():
    out = sar_viz("check", "paper_default")
    assert out.returncode == 0, out.stderr
    assert "ok" in out.stdout and "2 bipeds, 2 quadrotors" in out.stdout


def test_check_reports_a_bad_file_in_one_line_without_traceback(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'description = "bad"\n[mpc]\nhorizon = -3\n'
        '[[robots]]\nid = "b"\nkind = "biped"\nstart = [1.0, 1.0, 0.0]\n'
    )
    out = sar_viz("check", str(bad))
    assert out.returncode == 1
    assert "Traceback" not in out.stderr
    assert "bad.toml" in out.stderr and "mpc.horizon" in out.stderr and "-3" in out.stderr


def test_check_names_a_missing_scenario():
    out = sar_viz("check", "no_such_scenario")
    assert out.returncode == 1
    assert "no_such_scenario" in out.stderr and "Traceback" not in out.stderr


def test_run_writes_a_complete_run_directory(tmp_path: Path):
    out_dir = tmp_path / "run"
    out = sar_viz("run", "--scenario", "tiny", "--steps", "12", "--seed", "3", "--out",
                  str(out_dir), "--quiet", "--plot-format", "svg,png,pdf", "--plot-dpi", "120")
    assert out.returncode == 0, out.stderr
    rows = list(csv.DictReader(open(out_dir / "metrics.csv")))
    assert [int(r["step"]) for r in rows] == list(range(13))
    for col in ("t_s", "avg_belief", "avg_terrain_std", "n_terrain_points", "mpc_ms", "tick_ms"):
        assert col in rows[0]
    assert any(c.startswith("lateral_slope_") for c in rows[0])
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["steps_run"] == 12 and summary["seed"] == 3
    assert summary["interrupted"] is False
    assert set(summary["subjects"]) and "mission_complete" in summary
    for sub in summary["subjects"].values():
        assert {"found_step", "rescued_step", "rescued_by"} <= set(sub)
    assert (out_dir / "scenario.toml").read_text().strip()
    assert (out_dir / "events.jsonl").exists()
    names = ("avg_belief", "terrain_std", "lateral_slopes", "timeline")
    assert sorted(p.name for p in (out_dir / "plots").iterdir()) == sorted(
        f"{n}.{ext}" for n in names for ext in ("png", "pdf", "svg"))
    assert (out_dir / "plots" / "avg_belief.pdf").read_bytes().startswith(b"%PDF")
    png = (out_dir / "plots" / "avg_belief.png").read_bytes()
    assert int.from_bytes(png[16:20], "big") == round(3.5 * 120)  # 3.5 in at 120 dpi
    # each subject's line says only what is true: here nobody is rescued within 12 steps
    lines = out.stdout.splitlines()
    assert lines[0] == f"12 steps, mission not complete; wrote {out_dir}"
    for sid, sub in summary["subjects"].items():
        assert sub["rescued_step"] is None
        expected = ("not found" if sub["found_step"] is None
                    else f"found at step {sub['found_step']}, not rescued")
        assert f"  {sid}: {expected} (run stopped at step 12)" in lines
    assert "None" not in out.stdout


@pytest.mark.parametrize(("info", "expected"), [
    ({"found_step": 22, "picked_up_step": 24, "rescued_step": 30, "rescued_by": "quadrotor"},
     "found at step 22, rescued at step 30 by a quadrotor"),
    ({"found_step": 56, "picked_up_step": 70, "rescued_step": 188, "rescued_by": "biped"},
     "found at step 56, rescued at step 188 by the bipeds"),
    ({"found_step": 38, "picked_up_step": None, "rescued_step": None, "rescued_by": None},
     "found at step 38, not rescued (run stopped at step 60)"),
    ({"found_step": 38, "picked_up_step": 45, "rescued_step": None, "rescued_by": None},
     "found at step 38, picked up at step 45, not rescued (run stopped at step 60)"),
    ({"found_step": None, "picked_up_step": None, "rescued_step": None, "rescued_by": None},
     "not found (run stopped at step 60)"),
    ({"found_step": 12, "rescued_step": None, "unsatisfiable": True},
     "found at step 12, cannot be rescued under the environment observed (run stopped at "
     "step 60)"),
])
def test_run_prints_what_happened_to_each_subject(info: dict[str, object], expected: str):
    from sar_viz.cli import subject_outcome

    assert subject_outcome(info, 60) == expected
    if info["rescued_step"] is None:
        assert subject_outcome(info, 60, interrupted=True) == expected.replace(
            "run stopped", "run interrupted")


def test_run_scenario_toml_is_the_resolved_scenario_and_loads_back(tmp_path: Path):
    from sar_viz.scenario import load_scenario

    out_dir = tmp_path / "run"
    assert sar_viz("run", "--scenario", "tiny", "--steps", "2", "--out", str(out_dir),
                   "--quiet").returncode == 0
    again = load_scenario(out_dir / "scenario.toml")
    original = load_scenario("tiny")
    assert again.robots == original.robots and again.mpc == original.mpc


def test_bench_json_has_the_documented_shape():
    out = sar_viz("bench", "--scenario", "tiny", "--steps", "5", "--json", "--no-components")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert {"stages", "tick", "n_terrain_points", "steps_per_s"} <= set(result)
    assert {"p50_ms", "p99_ms"} == set(result["tick"])
    assert "mpc" in result["stages"] and result["steps_per_s"] > 0
    assert result["mpc_processes"] in (1, 2)  # auto: 2 where there are two cores
    assert result["peak_rss_mb"] == pytest.approx(result["main_peak_rss_mb"]
                                                  + result["helper_peak_rss_mb"])
    assert (result["helper_peak_rss_mb"] > 0) == (result["mpc_processes"] == 2)
    # the tests run with SAR_VIZ_MPC_COMPILE=off (conftest): every shape in the virtual machine
    assert result["mpc_compiled_shapes"] == [] and "2+0" in result["mpc_vm_shapes"]
    assert result["mpc_ipopt_shapes"] == []  # FATROP's, no block of seven bipeds


def test_bench_in_one_process_says_so():
    out = sar_viz("bench", "--scenario", "tiny", "--steps", "3", "--json", "--no-components",
                  "--mpc-processes", "1")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["mpc_processes"] == 1 and result["helper_peak_rss_mb"] == 0


@pytest.mark.parametrize("args", [["run", "--steps", "0"], ["serve", "--port", "70000"],
                                  ["bench", "--mpc-processes", "3"],
                                  ["run", "--mpc-processes", "many"],
                                  ["run", "--plot-format", "png,jpg"],
                                  ["sweep", "s.toml", "--plot-dpi", "5000"],
                                  ["experiment", "--plot-dpi", "0"],
                                  ["run", "--steps", "100000"],
                                  ["experiment", "--seeds", "99999999"],
                                  ["sweep", "s.toml", "--workers", "100000"],
                                  ["export", "d", "--out", "o", "--every", "10000000"]])
def test_bad_arguments_exit_2_with_a_message(args: list[str]):
    out = sar_viz(*args)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    if "--mpc-processes" in args:
        assert "argument --mpc-processes: expected auto or 1 to 2, got" in out.stderr
    if "--plot-format" in args:
        assert ("argument --plot-format: expected a comma-separated list of png, pdf, svg, got "
                "'png,jpg'") in out.stderr
    if "--plot-dpi" in args:
        assert f"argument --plot-dpi: expected 50..1200, got {args[-1]}" in out.stderr
    if args[-1] in ("100000", "99999999", "10000000"):
        assert "expected at most" in out.stderr and f"got {args[-1]}" in out.stderr


def test_ctrl_c_ends_a_run_after_the_current_step_and_the_summary_says_so(tmp_path: Path):
    import signal
    import time

    out_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "sar_viz", "run", "--scenario",
                             "paper_default", "--steps", "600", "--out", str(out_dir), "--quiet"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        metrics = out_dir / "metrics.csv"
        # header + rows of steps 0..8: the run has done at least 8 steps whenever the signal
        # lands (one line fewer raced: the signal could end it at step 7)
        while not (metrics.exists() and len(metrics.read_text().splitlines()) > 9):
            assert proc.poll() is None and time.monotonic() < deadline, "run did not start"
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "Traceback" not in stderr
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["interrupted"] is True
    rows = list(csv.DictReader(open(out_dir / "metrics.csv")))
    assert summary["steps_run"] == int(rows[-1]["step"]) >= 8
    assert "fell back" not in (out_dir / "events.jsonl").read_text()  # no solve was cut short


def test_steps_may_exceed_the_scenario_step_limit(tmp_path: Path):
    text = (ROOT / "sar_viz" / "scenarios" / "tiny.toml").read_text()
    scenario = tmp_path / "short.toml"
    scenario.write_text(text.replace("max_steps = 300", "max_steps = 3"))
    assert "max_steps = 3" in scenario.read_text()
    out_dir = tmp_path / "run"
    out = sar_viz("run", "--scenario", str(scenario), "--steps", "6", "--out", str(out_dir),
                  "--quiet")
    assert out.returncode == 0, out.stderr
    assert json.loads((out_dir / "summary.json").read_text())["steps_run"] == 6


def test_an_unwritable_output_directory_is_one_clear_line(tmp_path: Path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    out = sar_viz("run", "--scenario", "tiny", "--steps", "1", "--out", str(blocker / "run"))
    assert out.returncode == 1 and "Traceback" not in out.stderr and "error:" in out.stderr


def _start_run(out_dir: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sar_viz", "run", "--scenario",
                             "paper_default", "--out", str(out_dir), "--quiet", *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_rows(proc: subprocess.Popen, metrics: Path, rows: int) -> None:
    import time

    deadline = time.monotonic() + 120
    while not (metrics.exists() and len(metrics.read_text().splitlines()) > rows):
        assert proc.poll() is None and time.monotonic() < deadline, "run did not start"
        time.sleep(0.1)


@pytest.mark.parametrize("sig, status", [("SIGTERM", 143), ("SIGHUP", 129)])
def test_sigterm_and_sighup_end_a_run_like_ctrl_c(tmp_path: Path, sig: str, status: int):
    import signal

    out_dir = tmp_path / "run"
    proc = _start_run(out_dir, "--steps", "600")
    try:
        _wait_for_rows(proc, out_dir / "metrics.csv", 6)  # header + steps 0..5: >= 5 steps
        proc.send_signal(getattr(signal, sig))
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == status and "Traceback" not in stderr
    assert f"interrupted by {sig}" in stdout
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["stop_signal"] == sig
    rows = list(csv.DictReader(open(out_dir / "metrics.csv")))
    assert summary["steps_run"] == int(rows[-1]["step"]) >= 5
    assert not (out_dir / ".sar_viz-run.lock").exists()


def test_a_second_run_into_a_directory_in_use_is_refused_and_the_first_completes(tmp_path):
    out_dir = tmp_path / "shared"
    first = _start_run(out_dir, "--steps", "40", "--seed", "1")
    try:
        _wait_for_rows(first, out_dir / "metrics.csv", 2)
        second = sar_viz("run", "--scenario", "tiny", "--steps", "3", "--seed", "2", "--out",
                         str(out_dir), "--quiet", "--overwrite", timeout=60)
        assert second.returncode == 1 and "Traceback" not in second.stderr
        assert "another run" in second.stderr and str(out_dir) in second.stderr
        assert len(second.stderr.strip().splitlines()) == 1
        first.communicate(timeout=180)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["seed"] == 1 and summary["steps_run"] == 40
    rows = list(csv.DictReader(open(out_dir / "metrics.csv")))
    assert [int(r["step"]) for r in rows] == list(range(41))


def test_an_earlier_run_is_kept_unless_overwrite_and_default_folders_are_fresh(tmp_path):
    out_dir = tmp_path / "run"
    assert sar_viz("run", "--scenario", "tiny", "--steps", "2", "--out", str(out_dir),
                   "--quiet").returncode == 0
    again = sar_viz("run", "--scenario", "tiny", "--steps", "3", "--out", str(out_dir), "--quiet")
    assert again.returncode == 1 and "earlier run" in again.stderr and "--overwrite" in again.stderr
    assert json.loads((out_dir / "summary.json").read_text())["steps_run"] == 2
    (out_dir / "notes.txt").write_text("mine")
    forced = sar_viz("run", "--scenario", "tiny", "--steps", "3", "--out", str(out_dir),
                     "--quiet", "--overwrite")
    assert forced.returncode == 0, forced.stderr
    assert json.loads((out_dir / "summary.json").read_text())["steps_run"] == 3
    assert (out_dir / "notes.txt").read_text() == "mine"  # only the run's own files replaced
    # without --out, rerunning the same command writes a fresh folder each time
    for expected in ("tiny-s0", "tiny-s0-2"):
        out = subprocess.run([sys.executable, "-m", "sar_viz", "run", "--scenario", "tiny",
                              "--steps", "1", "--quiet"], cwd=tmp_path, capture_output=True,
                             text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        assert f"wrote {Path('runs') / expected}" in out.stdout


# --- hostile scenarios: `check` and `run` refuse them in one clean line -----------------------


def _toml_value(value: object) -> str:
    """Test-only inline TOML writer."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        items = (f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{" + ", ".join(items) + "}"
    raise TypeError(value)


def _paper_default_with(path: str, value: object) -> str:
    import tomllib

    data = tomllib.loads((ROOT / "sar_viz" / "scenarios" / "paper_default.toml").read_text())
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in data.items())


_MANY_ROBOTS = [{"id": f"q{i}", "kind": "quadrotor", "start": [0.5 + i % 19, 0.5 + i // 19, 0.0]}
                for i in range(200)]
_NESTED_F = "F(" * 5000 + "found" + ")" * 5000

# (name, file text, key the error names, value it shows); None: a whole-file problem
HOSTILE = [
    ("substeps", _paper_default_with("quadrotor.plant_substeps", 10**7),
     "quadrotor.plant_substeps", "10000000"),
    ("horizon", _paper_default_with("mpc.horizon", 100000), "mpc.horizon", "100000"),
    ("candidates", _paper_default_with("assignment.n_candidates", 10**8),
     "assignment.n_candidates", "100000000"),
    ("display_grid", _paper_default_with("terrain_gp.display_grid", 100000),
     "terrain_gp.display_grid", "100000"),
    ("200_robots", _paper_default_with("robots", _MANY_ROBOTS), "robots", "200"),
    ("syntax", _paper_default_with("formulas.S1", "F(found & (wind"), "formulas.S1",
     "'F(found & (wind'"),
    ("always", _paper_default_with("formulas.S1", "G(found)"), "formulas.S1", "'G(found)'"),
    ("nested_F", _paper_default_with("formulas.S2", _NESTED_F), "formulas.S2", "15005 characters"),
    ("huge_map", _paper_default_with("map.size_m", [1e308, 1e308]), "map.size_m", "1e+308"),
    ("tiny_lengthscale", _paper_default_with("terrain_gp.lengthscale_m", 1e-300),
     "terrain_gp.lengthscale_m", "1e-300"),
    ("huge_wind", _paper_default_with("environment.wind_zones",
                                      [{"center_m": [9.0, 9.0], "radius_m": 1e308}]),
     "environment.wind_zones[0].radius_m", "1e+308"),
    ("nested_arrays", "description = 'deep'\nx = " + "[" * 5000 + "]" * 5000 + "\n", None, None),
]


@pytest.mark.parametrize("command", ["check", "run"])
@pytest.mark.parametrize(("name", "text", "key", "value"), HOSTILE, ids=[h[0] for h in HOSTILE])
def test_hostile_scenarios_give_one_clean_error_line(tmp_path: Path, command: str, name: str,
                                                     text: str, key: str | None,
                                                     value: str | None):
    import time

    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    args = ["check", str(path)] if command == "check" else [
        "run", "--scenario", str(path), "--steps", "5", "--out", str(tmp_path / "run"), "--quiet"]
    t0 = time.monotonic()
    out = sar_viz(*args, timeout=60)
    elapsed = time.monotonic() - t0
    assert out.returncode == 1, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}: "), out.stderr
    assert "Traceback" not in out.stderr
    if key is not None:
        assert f": {key}: " in lines[0] and value in lines[0], lines[0]
    assert elapsed < 60
    assert not (tmp_path / "run").exists(), "nothing is written for a refused scenario"


# --- bounded work: what each refusal costs the process that refuses it ------------------------

MAX_REFUSAL_CPU_S = 8.0
"""CPU seconds a refusal may take (Python, numpy and the CLI's imports are ~2 of them; the
inputs below took 12 s to hours, or ended in MemoryError, before they were bounded)."""
MAX_REFUSAL_RSS_MB = 300
"""Peak memory of a refusing process (the imports are ~100 MB; the dotted key took 1.6 GB)."""


@dataclass(frozen=True)
class Measured:
    returncode: int
    stdout: str
    stderr: str
    wall_s: float
    cpu_s: float
    """User + system time of the sar-viz process."""
    max_rss_mb: float
    """Its peak resident memory (ru_maxrss, the same figure getrusage(RUSAGE_CHILDREN) gives)."""


# A small launcher between the test and sar-viz: a child's ru_maxrss starts from the RSS of the
# process that forked it (the copied address space counts until exec), and this pytest process
# can hold several hundred MB. The launcher is a fresh interpreter of a few MB, so the peak it
# reports for its own child is sar-viz's.
_LAUNCHER = """
import json, os, subprocess, sys
proc = subprocess.Popen(sys.argv[2:])
pid, status, usage = os.wait4(proc.pid, 0)
proc.returncode = 0
with open(sys.argv[1], "w") as f:
    json.dump([os.waitstatus_to_exitcode(status), usage.ru_utime + usage.ru_stime,
               usage.ru_maxrss / 1024], f)
"""


def measured(tmp_path: Path, *args: str, timeout: float = 120.0) -> Measured:
    """`sar-viz ARGS` as a subprocess with its own exit code, CPU time and peak RSS."""
    out, err, usage = tmp_path / "stdout.txt", tmp_path / "stderr.txt", tmp_path / "usage.json"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    t0 = time.monotonic()
    with open(out, "w") as o, open(err, "w") as e:
        proc = subprocess.Popen([sys.executable, "-c", _LAUNCHER, str(usage), sys.executable,
                                 "-m", "sar_viz", *args], stdout=o, stderr=e, cwd=ROOT, env=env,
                                start_new_session=True)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)  # the launcher and sar-viz under it
        proc.wait()
        pytest.fail(f"sar-viz {' '.join(args)[:200]} still running after {timeout} s")
    assert proc.returncode == 0, f"the launcher failed: {err.read_text()[-2000:]}"
    code, cpu_s, rss_mb = json.loads(usage.read_text())
    return Measured(code, out.read_text(), err.read_text(), time.monotonic() - t0, cpu_s, rss_mb)


def assert_one_bounded_line(m: Measured, starts: str, contains: str = "") -> None:
    lines = m.stderr.strip().splitlines()
    assert m.returncode == 1, (m.returncode, m.stderr[-2000:])
    assert len(lines) == 1 and lines[0].startswith(starts), m.stderr[-2000:]
    assert contains in lines[0] and len(lines[0]) < 400, lines[0]
    assert m.cpu_s < MAX_REFUSAL_CPU_S, f"{m.cpu_s:.1f} s of CPU"
    assert m.max_rss_mb < MAX_REFUSAL_RSS_MB, f"{m.max_rss_mb:.0f} MB"
    print(f"refused in {m.wall_s:.1f} s wall, {m.cpu_s:.1f} s CPU, {m.max_rss_mb:.0f} MB")


def test_a_dotted_key_bomb_is_refused_at_once_naming_the_line(tmp_path: Path):
    """`a.a. ... = 1`: tomllib's time is quadratic in the parts (a 40 kB file: 12 s, 1.6 GB)."""
    bomb = tmp_path / "bomb.toml"
    bomb.write_text("# 40 kB\n" + ".".join(["a"] * 20_000) + " = 1\n")
    m = measured(tmp_path, "check", str(bomb))
    assert_one_bounded_line(m, f"error: {bomb}: line 2: ",
                            "expected a key of at most 4 dotted parts, got 20000")
    upload_sized = tmp_path / "upload_sized.toml"  # 100 000 parts, under the 256 KiB upload
    upload_sized.write_text(".".join(["a"] * 100_000) + " = 1\n")
    m = measured(tmp_path, "run", "--scenario", str(upload_sized), "--out",
                 str(tmp_path / "run"), "--quiet")
    assert_one_bounded_line(m, f"error: {upload_sized}: line 1: ",
                            "expected a line of at most 100000 characters, got 200003")
    assert not (tmp_path / "run").exists()


_TEN = "[" + ", ".join(str(k / 10) for k in range(10)) + "]"
_GRID_KEYS = ("assignment.alpha_b", "assignment.alpha_t", "assignment.biped.w_b",
              "assignment.biped.w_t", "assignment.biped.w_d", "assignment.quadrotor.w_b",
              "assignment.quadrotor.w_t", "assignment.quadrotor.w_d", "mpc.target_weight")
HUGE_SWEEPS = [
    ("seeds", 'seeds = { count = 1000000000 }\n', "seeds.count: expected an integer in [1, "
     "1000000]"),
    ("grid", "seeds = [0]\n[axes]\n" + "".join(f'"{k}" = {_TEN}\n' for k in _GRID_KEYS),
     "axes: expected a grid of at most 10000 cells"),
    ("draws", 'seeds = [0]\nrandom = { n = 1000000000 }\n[axes]\n'
     '"assignment.alpha_b" = { range = [0.0, 3.0] }\n', "random.n: expected an integer in [1, "
     "10000]"),
    ("steps", "seeds = [0]\nsteps = 1000000000000\n", "steps: expected an integer in [1, 20000]"),
    ("seed", "seeds = [9223372036854775808]\n", "seeds[0]: expected a seed (an integer in [0, "
     "2147483647])"),
]


@pytest.mark.parametrize(("name", "text", "message"), HUGE_SWEEPS, ids=[h[0] for h in HUGE_SWEEPS])
def test_a_sweep_too_large_is_refused_before_it_is_expanded(tmp_path: Path, name: str,
                                                            text: str, message: str):
    path = tmp_path / f"{name}.toml"
    path.write_text('scenario = "tiny"\n' + ("" if name == "steps" else "steps = 5\n") + text)
    m = measured(tmp_path, "sweep", str(path), "--out", str(tmp_path / "out"), "--quiet")
    assert_one_bounded_line(m, f"error: {path}: ", message)
    assert not (tmp_path / "out").exists()


def _command(step: int, name: str, args: str) -> str:
    return f'{{"step": {step}, "command": "{name}", "args": {args}}}\n'


_ZONE = '{"center_m": [5.0, 5.0], "radius_m": %s}'
HOSTILE_COMMANDS = [
    ("nan", _command(2, "SetAlphas", '{"alpha_b": NaN, "alpha_t": 1.0}'),
     "line 1: not JSON (NaN is not a JSON number)"),
    ("nested", _command(2, "SetAlphas", '{"alpha_b": %s, "alpha_t": 1.0}' % (
        "[" * 100_000 + "]" * 100_000)), "line 1: expected a line of at most 1000 characters"),
    ("radius", _command(2, "AddWindZone", _ZONE % "1e308"),
     "line 1: args of AddWindZone: radius_m: expected a positive number <= 5000, got 1e+308"),
    ("string", _command(2, "SetWeights", '{"kind": "%s", "w_b": 1, "w_t": 1, "w_d": 1}' % (
        "x" * 5_000_000)), "line 1: expected a line of at most 1000 characters"),
    ("million", '{"step": 1, "command": "SetAblation"}\n' * 1_000_000,
     "expected a file of at most 16777216 bytes, got 38000000"),
    ("wind_zones", _command(2, "AddWindZone", _ZONE % "1.0") * 20_000,
     "line 65: AddWindZone: expected at most 64 wind zones at once"),
]


@pytest.mark.parametrize(("name", "text", "message"), HOSTILE_COMMANDS,
                         ids=[h[0] for h in HOSTILE_COMMANDS])
def test_hostile_commands_files_are_refused_before_the_run(tmp_path: Path, name: str, text: str,
                                                           message: str):
    path = tmp_path / f"{name}.jsonl"
    path.write_text(text)
    m = measured(tmp_path, "run", "--scenario", "tiny", "--steps", "40", "--commands", str(path),
                 "--out", str(tmp_path / "run"), "--quiet")
    assert_one_bounded_line(m, f"error: {path}: ", message)
    assert not (tmp_path / "run").exists(), "refused before the run directory is claimed"


@pytest.mark.parametrize("lock", ["99999999999999999999", "1"])
def test_a_lock_no_live_run_holds_is_taken_over(tmp_path: Path, lock: str):
    """A pid out of range (an OverflowError once), and the pid of a live process that is no
    sar-viz run (1: refused for ever once): the run takes the directory over."""
    out = tmp_path / "run"
    out.mkdir()
    lock_path = out / ".sar_viz-run.lock"
    lock_path.write_text(lock + "\n")
    m = measured(tmp_path, "run", "--scenario", "tiny", "--steps", "1", "--out", str(out),
                 "--quiet", "--no-record")
    assert m.returncode == 0, m.stderr[-2000:]
    assert "Traceback" not in m.stderr
    assert json.loads((out / "summary.json").read_text())["steps_run"] == 1
    assert not lock_path.exists()


def test_a_lock_names_its_writer_by_pid_start_time_and_token(tmp_path: Path):
    from sar_viz.runs.rundir import LOCK_NAME, RunDirError, RunDirLock

    lock_path = tmp_path / LOCK_NAME
    held = RunDirLock(tmp_path)
    held.acquire()
    pid, start, token = lock_path.read_text().split()
    assert int(pid) == os.getpid() and len(token) == 16
    assert start == Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    with pytest.raises(RunDirError, match=f"another run \\(pid {pid}\\) is writing"):
        RunDirLock(tmp_path).acquire()  # the live writer, this very process
    # Someone else's lock in its place: releasing ours must leave it.
    lock_path.write_text(f"{pid} {start} someone-elses-token\n")
    held.release()
    assert lock_path.exists()
    old = time.time() - 3600
    stale = [f"{pid} 999999999999 {token}",  # this pid, but a process started at another time
             "", "garbage \x00\xff", "-5", "0", "1 2"]
    for text in stale:
        lock_path.write_text(text)
        os.utime(lock_path, (old, old))
        taker = RunDirLock(tmp_path)
        taker.acquire()
        assert lock_path.read_text().split()[2] != token, text
        taker.release()
        assert not lock_path.exists()
    lock_path.write_text("")  # created a moment ago, not yet written: respected
    with pytest.raises(RunDirError, match="another run \\(starting\\)"):
        RunDirLock(tmp_path).acquire()
    # A bare pid (as older versions wrote): held only by a process that runs sar-viz.
    sleeper = subprocess.Popen(["sleep", "60"])
    named = subprocess.Popen(["sar-viz", "60"], executable="/bin/sleep")  # argv[0]: sar-viz
    try:
        # Popen can return while the child's exec is still under way, its cmdline empty
        # (seen in 22 of 300 starts here): wait until the process shows as sar-viz.
        deadline = time.monotonic() + 10
        while not Path(f"/proc/{named.pid}/cmdline").read_bytes().startswith(b"sar-viz\0"):
            assert time.monotonic() < deadline, "the sleeper named sar-viz never exec'd"
            time.sleep(0.01)
        lock_path.write_text(f"{named.pid}\n")
        with pytest.raises(RunDirError, match=f"another run \\(pid {named.pid}\\)"):
            RunDirLock(tmp_path).acquire()
        lock_path.write_text(f"{sleeper.pid}\n")
        taker = RunDirLock(tmp_path)
        taker.acquire()
        taker.release()
    finally:
        for proc in (sleeper, named):
            proc.kill()
            proc.wait()
