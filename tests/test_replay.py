"""Replay, Record and export, in-process (the browser halves are in test_browser.py).

The references are independent of the code under test: the poses the *live* server put on its
scene nodes (captured step by step while it ran the real mission), the state log read back by
`sar_viz.runs.statelog` itself, the headless rerun of `sar-viz run --commands`, and the .viser file
decoded here by hand (zstd + msgpack, the layout viser documents in `StateSerializer`).
"""

from __future__ import annotations

import csv
import errno
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fake_mission as fm
import hostile_logs as hl
import msgspec
import numpy as np
import pytest
import zstandard

from sar_viz.app import ViserApp
from sar_viz.app.bench.probe import ViserProbe
from sar_viz.app.commands import Pause, Play, Reset, StepOnce
from sar_viz.app.recording import SetRecording, live_run_name
from sar_viz.app.replay.bench import bench_jumps
from sar_viz.app.replay.export import RECORDING_NAME, export_run
from sar_viz.app.replay.replay_app import JUMP_KINDS, ReplayApp, Seek, SeekEvent
from sar_viz.cli import main as cli_main
from sar_viz.record import Command, SetAblation, SetAlphas, SetEnvironment, SetWeights
from sar_viz.runs.command_log import read_commands
from sar_viz.runs.statelog import STATE_LOG_NAME, StateLog, read_state_log
from sar_viz.runs.steering import (
    COMMAND_EVENT,
    ScheduledCommand,
    SteeringError,
    command_from_json,
    command_to_json,
)

STEPS = 40
STEERING: list[tuple[int, Command]] = [
    # given while the mission stands at this step: takes effect at the next one
    (4, SetWeights("biped", 3.0, 0.5, 1.25)),
    (11, SetEnvironment(wind=True)),
    (19, SetAblation(conflict_resolution=False, traversability=True, slope_cost=True)),
    (19, SetAlphas(1.5, 0.25)),
]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def step_app(app: ViserApp, to_step: int, commands: Sequence[tuple[int, Command]],
             on_step: Callable[[int], None] | None = None) -> None:
    """Step the app's mission one StepOnce at a time, giving `commands` (at the step the
    mission stands at) between steps."""
    assert app.record is not None
    while app.record.step < to_step:
        k = app.record.step
        for at, command in commands:
            if at == k:
                app.enqueue(command)
        app.enqueue(StepOnce())
        assert app.wait_idle(60.0)
        assert app.error is None, app.error
        assert app.record.step == k + 1
        if on_step is not None:
            on_step(app.record.step)


@dataclass
class LiveRun:
    run_dir: Path
    poses: dict[int, dict[str, tuple[np.ndarray, np.ndarray]]]
    """Per step, each robot's /robots/<id> position and wxyz as the live scene held them."""


def scene_poses(app: ViserApp) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    assert app.scene is not None
    return {rid: (np.array(h.position), np.array(h.wxyz))
            for rid, h in app.scene.robot_frames.items()}


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> LiveRun:
    """`serve`'s app with the real mission on `tiny`, Record on from step 0, steered by four
    GUI commands at known steps, stepped to STEPS and recorded."""
    root = tmp_path_factory.mktemp("live")
    app = ViserApp("tiny", seed=0, host="127.0.0.1", port=free_port(), record_root=root)
    app.start()
    try:
        poses = {0: scene_poses(app)}
        app.enqueue(SetRecording(True))
        assert app.wait_idle(30.0)
        assert app.recording is not None and app.recording.run is not None
        step_app(app, STEPS, STEERING, lambda k: poses.__setitem__(k, scene_poses(app)))
        app.enqueue(SetRecording(False))
        assert app.wait_idle(30.0)
        run_dir = app.recording.last_dir
        assert run_dir is not None and app.recording.run is None
    finally:
        app.stop()
    return LiveRun(run_dir, poses)


# -- Record ----------------------------------------------------------------------------------------


def test_record_writes_a_run_directory_like_sar_viz_run(live_run: LiveRun) -> None:
    out = live_run.run_dir
    assert out.name.startswith("live-tiny-s0-") and out.parent.name.startswith("live")
    assert {p.name for p in out.iterdir()} == {
        "metrics.csv", "events.jsonl", "summary.json", "scenario.toml", "statelog.bin",
        "commands.jsonl"}  # the lock is gone
    assert len((out / "metrics.csv").read_text().splitlines()) == 1 + STEPS + 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed"] == 0 and summary["steps_run"] == STEPS
    log = read_state_log(out)
    assert (log.first_step, log.last_step) == (0, STEPS) and log.interrupted is False


def test_commands_are_written_with_the_step_they_took_effect(live_run: LiveRun) -> None:
    entries = read_commands(live_run.run_dir / "commands.jsonl")
    expected = [ScheduledCommand(at + 1, c) for at, c in STEERING]
    assert entries == expected
    # ... and as `command` events of those steps, in events.jsonl and in the state log
    lines = [json.loads(x) for x in (live_run.run_dir / "events.jsonl").read_text().splitlines()]
    assert [e["step"] for e in lines if e["kind"] == COMMAND_EVENT] == [5, 12, 20, 20]
    log = read_state_log(live_run.run_dir)
    assert log.event_steps([COMMAND_EVENT]) == (5, 12, 20)
    assert "SetAlphas(alpha_b=1.5, alpha_t=0.25)" in " ".join(
        e.message for e in log.events_between(20, 20))


def _compare_runs(a: StateLog, b: StateLog, steps: range) -> list[int]:
    """Steps whose robots (position, heading, task, target), subjects or events differ."""
    differ = []
    for k in steps:
        ra, rb = a.record(k), b.record(k)
        robots = [(r.id, r.position_m, r.heading_rad, r.task, r.target_m) for r in ra.robots]
        others = [(r.id, r.position_m, r.heading_rad, r.task, r.target_m) for r in rb.robots]
        subjects = [(s.id, s.status, s.position_m, s.automaton_state) for s in ra.subjects]
        other_subjects = [(s.id, s.status, s.position_m, s.automaton_state) for s in rb.subjects]
        if robots != others or subjects != other_subjects or ra.events != rb.events:
            differ.append(k)
    return differ


def test_headless_rerun_with_the_commands_reproduces_the_live_mission(
        live_run: LiveRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = live_run.run_dir
    rerun, unsteered = tmp_path / "rerun", tmp_path / "unsteered"
    assert cli_main(["run", "--scenario", str(src / "scenario.toml"), "--seed", "0",
                     "--commands", str(src / "commands.jsonl"), "--steps", str(STEPS),
                     "--out", str(rerun), "--quiet"]) == 0
    live, again = read_state_log(src), read_state_log(rerun)
    assert again.steps == live.steps
    assert _compare_runs(live, again, live.steps) == []  # bit for bit, events included
    assert read_commands(rerun) == read_commands(src)  # the rerun is rerunnable too
    # The control: without the commands the same scenario and seed go elsewhere (the
    # comparison above can fail).
    assert cli_main(["run", "--scenario", str(src / "scenario.toml"), "--seed", "0",
                     "--steps", str(STEPS), "--out", str(unsteered), "--quiet"]) == 0
    differ = _compare_runs(live, read_state_log(unsteered), live.steps)
    assert differ and min(differ) >= 5  # identical until the first command took effect


def test_recording_mid_mission_starts_the_log_there_and_reruns_from_step_0(
        tmp_path: Path) -> None:
    app = ViserApp("tiny", seed=3, host="127.0.0.1", port=free_port(),
                   record_root=tmp_path / "runs")
    app.start()
    try:
        step_app(app, 6, [(2, SetEnvironment(wind=True))])  # before recording
        app.enqueue(SetRecording(True))
        assert app.wait_idle(30.0)
        step_app(app, 14, [(9, SetWeights("quadrotor", 0.5, 1.0, 2.0))])
        assert app.recording is not None
        run_dir = app.recording.stop()
        assert run_dir is not None
    finally:
        app.stop()
    log = read_state_log(run_dir)
    assert (log.first_step, log.last_step) == (6, 14)
    # every command since the reset, also the one given before the recording started
    assert [e.step for e in read_commands(run_dir)] == [3, 10]
    assert cli_main(["run", "--scenario", str(run_dir / "scenario.toml"), "--seed", "3",
                     "--commands", str(run_dir / "commands.jsonl"), "--steps", "14",
                     "--out", str(tmp_path / "rerun"), "--quiet"]) == 0
    assert _compare_runs(log, read_state_log(tmp_path / "rerun"), log.steps) == []
    with ReplayApp(run_dir, port=free_port()) as replay:
        assert (replay.step_slider.min, replay.step_slider.value) == (6, 6)
        assert "started at step 6" in replay.note.content


def test_reset_while_recording_closes_the_run_and_opens_a_new_one(tmp_path: Path) -> None:
    app = ViserApp(fm.fake_scenario(), seed=1, host="127.0.0.1", port=free_port(),
                   mission_factory=fm.make_mission, load_scenario=fm.load_scenario,
                   list_scenarios=fm.list_scenarios, record_root=tmp_path)
    app.start()
    try:
        assert app.recording is not None
        app.recording.checkbox.value = True  # what a click does: enqueue SetRecording(True)
        assert app.wait_idle()
        step_app(app, 5, [])
        first = app.recording.run
        assert first is not None
        app.enqueue(Reset(2))
        assert app.wait_idle()
        second = app.recording.run
        assert second is not None and second.out_dir != first.out_dir and first.closed
        step_app(app, 3, [])
    finally:
        app.stop()  # closes the second run
    a, b = read_state_log(first.out_dir), read_state_log(second.out_dir)
    assert (a.first_step, a.last_step, a.seed) == (0, 5, 1)
    assert (b.first_step, b.last_step, b.seed) == (0, 3, 2)
    # A reset is a fresh start: the new mission got no command.
    assert read_commands(second.out_dir) == []
    assert "Last run" in app.recording.note.content


# -- Record on a full disk ------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]
FILE_SIZE_LIMIT = 48_000
"""Bytes (`ulimit -f`): the fake mission's state log (about 3 kB a step) outgrows it near
step 10, its other files stay far below."""
LIMITED_SERVE = (
    "import resource, runpy, signal, sys\n"
    # Ignored, SIGXFSZ would kill the process; so a write beyond the limit fails with EFBIG.
    "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
    "resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]), int(sys.argv[1])))\n"
    "sys.argv = ['sar_viz.app', *sys.argv[2:]]\n"
    "runpy.run_module('sar_viz.app', run_name='__main__')\n")


def run_dir_steps(run_dir: Path) -> tuple[dict[str, object], list[int], StateLog]:
    """summary.json, the steps of metrics.csv's rows, and the state log of `run_dir`."""
    summary = json.loads((run_dir / "summary.json").read_text())
    with open(run_dir / "metrics.csv", newline="") as f:
        rows = [int(row["step"]) for row in csv.DictReader(f)]
    return summary, rows, read_state_log(run_dir)


def test_a_full_disk_closes_the_recording_consistently_and_the_mission_goes_on(
        tmp_path: Path) -> None:
    """`serve` under a real file size limit: the state log's write fails mid-run. The run
    directory ends at one step in every file, marked interrupted with the reason; the browser
    sees Record unchecked and one line; Step and Play go on; the console has no traceback."""
    root = tmp_path / "runs"
    env = dict(os.environ, PYTHONUNBUFFERED="1", OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(ROOT / "tests"), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen(
        [sys.executable, "-c", LIMITED_SERVE, str(FILE_SIZE_LIMIT), "--backend", "fake_mission",
         "--scenario", "fake_tiny", "--host", "127.0.0.1", "--port", str(free_port()),
         "--record-dir", str(root)],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out: list[str] = []
    err: list[str] = []
    for stream, sink in ((proc.stdout, out), (proc.stderr, err)):
        threading.Thread(target=lambda s=stream, k=sink: k.extend(s), daemon=True).start()
    try:
        assert _wait(lambda: any("serving" in line for line in out) or proc.poll() is not None,
                     120.0), "".join(err)
        url = re.search(r"serving .* at (http://\S+)", "".join(out))
        assert url is not None, "".join(out + err)
        with ViserProbe(url.group(1)).connect() as probe:
            assert probe.read_until(lambda: probe.markdown_containing("**Step") is not None)
            status = probe.markdown_containing("**Step")
            assert status is not None

            def step_once(to: int) -> None:
                probe.click("Step")
                assert probe.read_until(lambda: f"**Step {to}**" in status.markdown, 30.0), \
                    status.markdown

            record = probe.widget("Record", "GuiCheckboxMessage")
            probe.set_widget(record, True)
            assert _wait(lambda: any("recording to" in line for line in out), 30.0)
            step = 0
            while record.value and step < 40:
                step += 1
                step_once(step)
            failed_at = step  # the step whose state log frame did not fit
            assert 5 <= failed_at < 40, "".join(out + err)
            line = probe.markdown_containing("Recording stopped")
            assert line is not None and "write failed: File too large" in line.markdown
            assert f"after step {failed_at - 1}" in line.markdown
            # The mission goes on, unrecorded, and the page keeps up.
            for _ in range(3):
                step += 1
                step_once(step)
            probe.click("Play")
            assert probe.read_until(
                lambda: (m := re.search(r"\*\*Step (\d+)\*\*", status.markdown)) is not None
                and int(m.group(1)) >= step + 3, 30.0), status.markdown
            probe.click("Pause")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    console = "".join(out + err)
    assert "Traceback" not in console and "Error" not in "".join(err), console[-3000:]
    assert "".join(err).count("recording stopped") == 1, console[-3000:]
    (run_dir,) = root.iterdir()
    summary, rows, log = run_dir_steps(run_dir)
    last = failed_at - 1
    assert summary["interrupted"] is True
    assert summary["stop_reason"] == "write failed: File too large"
    assert summary["steps_run"] == last and rows == list(range(last + 1))
    assert (log.first_step, log.last_step, log.truncated, log.interrupted) == (0, last, False, True)
    assert all(json.loads(e)["step"] <= last
               for e in (run_dir / "events.jsonl").read_text().splitlines())
    assert (run_dir / STATE_LOG_NAME).stat().st_size <= FILE_SIZE_LIMIT
    assert not (run_dir / ".sar_viz-run.lock").exists()


def test_rows_that_fail_after_the_state_log_took_the_step_take_its_frame_back(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
        ) -> None:
    """The other order: the state log's frame of the step is written, then the disk is full
    for metrics.csv. The frame goes, so the files still end at one step."""
    app = ViserApp(fm.fake_scenario(), seed=1, host="127.0.0.1", port=free_port(),
                   mission_factory=fm.make_mission, load_scenario=fm.load_scenario,
                   list_scenarios=fm.list_scenarios, record_root=tmp_path)
    app.start()
    try:
        assert app.recording is not None
        app.recording.checkbox.value = True
        assert app.wait_idle()
        run = app.recording.run
        assert run is not None
        step_app(app, 4, [])
        frames_at = run.recorder.bytes_written

        def full_disk(record: object) -> None:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        monkeypatch.setattr(run.writer, "write", full_disk)
        app.enqueue(StepOnce())
        assert app.wait_idle()
        assert run.recorder.bytes_written < frames_at + 100  # the frame went; the end frame came
        assert app.recording.run is None and app.recording.checkbox.value is False
        assert app.error is not None and "Recording stopped (write failed: No space left on " \
            "device) after step 4" in app.error
        for k in (6, 7, 8):  # the mission goes on, unrecorded
            app.enqueue(StepOnce())
            assert app.wait_idle() and app.record is not None and app.record.step == k
    finally:
        app.stop()
    summary, rows, log = run_dir_steps(run.out_dir)
    assert summary["interrupted"] is True
    assert summary["stop_reason"] == "write failed: No space left on device"
    assert summary["steps_run"] == 4 and rows == [0, 1, 2, 3, 4]
    assert (log.last_step, log.truncated, log.interrupted) == (4, False, True)
    captured = capfd.readouterr()
    assert "Traceback" not in captured.err and captured.err.count("recording stopped") == 1


def test_a_piece_that_does_not_fit_leaves_the_file_as_it_was(tmp_path: Path) -> None:
    """Under a real file size limit, a write stops part way; the file is cut back to its last
    whole piece."""
    script = ("import resource, signal, sys\n"
              "from sar_viz.runs.append_file import AppendFile\n"
              "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
              "resource.setrlimit(resource.RLIMIT_FSIZE, (1000, 1000))\n"
              "f = AppendFile(sys.argv[1])\n"
              "try:\n"
              "    for i in range(100):\n"
              "        f.append(bytes([65 + i % 26]) * 300)\n"
              "except OSError as exc:\n"
              "    print(exc.errno, f.size)\n")
    path = tmp_path / "pieces"
    done = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True,
                          text=True, timeout=60, cwd=ROOT)
    assert done.stdout.split() == [str(errno.EFBIG), "900"], done.stdout + done.stderr
    assert path.read_bytes() == b"A" * 300 + b"B" * 300 + b"C" * 300


def test_a_command_that_does_not_fit_leaves_commands_jsonl_readable(tmp_path: Path) -> None:
    """Under a real file size limit commands.jsonl keeps its whole lines only, so the run
    directory stays rerunnable (`read_commands` reads what was written)."""
    script = ("import resource, signal, sys\n"
              "from pathlib import Path\n"
              "from sar_viz.record import SetAlphas\n"
              "from sar_viz.runs.command_log import CommandLogWriter\n"
              "from sar_viz.runs.steering import ScheduledCommand\n"
              "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
              "resource.setrlimit(resource.RLIMIT_FSIZE, (300, 300))\n"
              "log = CommandLogWriter(Path(sys.argv[1]))\n"
              "try:\n"
              "    for k in range(1, 100):\n"
              "        log.write(ScheduledCommand(k, SetAlphas(alpha_b=1.5, alpha_t=0.25)))\n"
              "except OSError as exc:\n"
              "    print(exc.errno, log.count)\n")
    done = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True,
                          text=True, timeout=60, cwd=ROOT)
    errno_text, count = done.stdout.split()
    assert errno_text == str(errno.EFBIG) and int(count) >= 1, done.stdout + done.stderr
    entries = read_commands(tmp_path / "commands.jsonl")
    assert [e.step for e in entries] == list(range(1, int(count) + 1))


def test_a_step_whose_events_do_not_fit_leaves_no_row_either(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    from sar_viz.runs.rundir import RunWriter
    from sar_viz.scenario import scenario_to_toml

    scenario = fm.fake_scenario()
    mission = fm.make_mission(scenario, 1)
    writer = RunWriter(tmp_path, scenario, scenario_to_toml(scenario), 1, {})
    writer.write(mission.initial_record)
    record = mission.step()
    while not record.events:
        writer.write(record)
        record = mission.step()
    rows, events = ((tmp_path / n).read_bytes() for n in ("metrics.csv", "events.jsonl"))

    def full_disk(data: bytes) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(writer._events, "append", full_disk)
    with pytest.raises(OSError):
        writer.write(record)
    assert (tmp_path / "metrics.csv").read_bytes() == rows
    assert (tmp_path / "events.jsonl").read_bytes() == events
    summary = writer.close(interrupted=True, stop_reason="write failed: No space left on device")
    assert summary.steps_run == record.step - 1
    assert json.loads((tmp_path / "summary.json").read_text())["steps_run"] == record.step - 1


def test_a_recording_around_a_reset_reruns_headless_to_the_same_rows(tmp_path: Path) -> None:
    """Record on, steer, Reset, steer again, Record off: each of the two run directories is
    rerun by `sar-viz run --commands` to the same states, and the one after the Reset is the
    mission a fresh start gives plus its own commands."""
    app = ViserApp("tiny", seed=0, host="127.0.0.1", port=free_port(),
                   record_root=tmp_path / "runs")
    app.start()
    try:
        app.enqueue(SetRecording(True))
        assert app.wait_idle(30.0)
        step_app(app, 12, [(4, SetWeights("biped", 2.0, 0.5, 1.0))])
        assert app.recording is not None and app.recording.run is not None
        before = app.recording.run.out_dir
        app.enqueue(Reset(0))
        assert app.wait_idle(30.0)
        step_app(app, 15, [(7, SetAlphas(alpha_b=1.5, alpha_t=0.25))])
        after = app.recording.stop()
        assert after is not None and after != before
    finally:
        app.stop()
    assert [e.step for e in read_commands(before)] == [5]
    assert [e.step for e in read_commands(after)] == [8]
    for run_dir, steps in ((before, 12), (after, 15)):
        rerun = tmp_path / f"rerun-{run_dir.name}"
        assert cli_main(["run", "--scenario", str(run_dir / "scenario.toml"), "--seed", "0",
                         "--commands", str(run_dir / "commands.jsonl"), "--steps", str(steps),
                         "--out", str(rerun), "--quiet"]) == 0
        live, again = read_state_log(run_dir), read_state_log(rerun)
        assert live.steps == again.steps == range(0, steps + 1)
        assert _compare_runs(live, again, live.steps) == []


def test_live_run_names_are_safe_directory_names() -> None:
    import datetime

    when = datetime.datetime(2026, 3, 4, 5, 6, 7, tzinfo=datetime.UTC)
    assert live_run_name("paper_default", 17, when) == "live-paper_default-s17-20260304-050607"
    assert live_run_name("../x y", 0, when) == "live-.._x_y-s0-20260304-050607"
    assert "/" not in live_run_name("a/b", 0, when)


# -- the commands file -------------------------------------------------------------------------


def test_commands_round_trip_bit_for_bit() -> None:
    for command in (SetWeights("biped", 0.1 + 0.2, 1e-300, 7.0), SetAlphas(1 / 3, 2.0),
                    SetEnvironment(wind=None, untraversable=True, subject="S2"),
                    SetAblation(False, False, True)):
        entry = ScheduledCommand(7, command)
        back = command_from_json(command_to_json(entry))
        assert back == entry and type(back.command) is type(command)


@pytest.mark.parametrize(("line", "problem"), [
    ('{"step": 3, "command": "SetWeights", "args": {"kind": "biped", "w_b": "x", '
     '"w_t": 1, "w_d": 1}}', "line 2: args of SetWeights: Expected `float`, got `str`"),
    ('{"step": 3, "command": "Teleport", "args": {}}', "line 2: command: expected one of"),
    ('{"step": 0, "command": "SetAlphas", "args": {"alpha_b": 1, "alpha_t": 1}}',
     "line 2: step: expected an integer in [1, 2147483647], got 0"),
    ('{"step": 3, "command": "SetAlphas", "args": {"alpha_b": 1, "alpha_t": 1, "z": 2}}',
     "line 2: args of SetAlphas: unknown field 'z'"),
    ("not json", "line 2: not JSON"),
    ('{"step": 1, "command": "SetAlphas", "args": {"alpha_b": 1, "alpha_t": 1}}',
     "line 2: step 1 comes after step 2"),
])
def test_bad_commands_files_give_one_line(tmp_path: Path, line: str, problem: str) -> None:
    path = tmp_path / "commands.jsonl"
    first = '{"step": 2, "command": "SetAlphas", "args": {"alpha_b": 1.0, "alpha_t": 1.0}}'
    path.write_text(first + "\n" + line + "\n")
    with pytest.raises(SteeringError) as info:
        read_commands(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and problem in message and "\n" not in message


def _line(step: int, command: str, args: str) -> str:
    return f'{{"step": {step}, "command": "{command}", "args": {args}}}'


_WEIGHTS = '{"kind": "biped", "w_b": %s, "w_t": 1.0, "w_d": 1.0}'
_DEEP = _line(2, "SetAlphas", '{"alpha_b": %s, "alpha_t": 1}' % ("[" * 100_000 + "]" * 100_000))
_HUGE = _line(2, "SetWeights", '{"kind": "%s", "w_b": 1, "w_t": 1, "w_d": 1}' % ("x" * 5_000_000))
# (a line, what the one-line message says after "<file>: line 1: "); each is what no viewer
# could have recorded, and each once raised a traceback, ran, or echoed itself whole
BOUNDED_LINES = [
    (_line(2, "SetWeights", _WEIGHTS % "NaN"), "not JSON (NaN is not a JSON number)"),
    (_line(2, "SetWeights", _WEIGHTS % "-Infinity"), "not JSON (-Infinity is not a JSON number)"),
    (_line(2, "SetWeights", _WEIGHTS % "1e999"),
     "args of SetWeights: w_b: expected a finite number, got inf"),
    (_line(2, "SetWeights", _WEIGHTS % "20"),  # the GUI's sliders and the loader stop at 10
     "args of SetWeights: w_b: expected a non-negative number <= 10, got 20.0"),
    (_line(2, "SetAlphas", '{"alpha_b": -1, "alpha_t": 1}'),
     "args of SetAlphas: alpha_b: expected a non-negative number, got -1.0"),
    (_DEEP, f"expected a line of at most 1000 characters, got {len(_DEEP)}"),
    (_line(2, "SetAlphas", '{"alpha_b": %s, "alpha_t": 1}' % ("[" * 400 + "]" * 400)),
     "expected JSON nested at most 3 deep (an object, its args, an array in them), got more"),
    (_line(2, "AddWindZone", '{"center_m": [5.0, 5.0], "radius_m": 1e308}'),
     "args of AddWindZone: radius_m: expected a positive number <= 5000, got 1e+308"),
    (_line(2, "AddWindZone", '{"center_m": [1e308, 5.0], "radius_m": 1.0}'),
     "args of AddWindZone: center_m: expected numbers in [-5000, 5000], got [1e+308, 5.0]"),
    (_line(2, "RemoveWindZone", f'{{"index": {10**30}}}'),
     f"args of RemoveWindZone: index: expected an index of a wind zone (0 to 63), got {10**30}"),
    (_line(10**30, "SetAblation", "{}"),
     f"step: expected an integer in [1, 2147483647], got {10**30}"),
    (_line(2, "SetEnvironment", '{"subject": "%s"}' % ("S" * 65)),
     f"args of SetEnvironment: subject: expected a non-empty string of at most 64 characters, "
     f"got '{'S' * 65}'"),
    (_HUGE, f"expected a line of at most 1000 characters, got {len(_HUGE)}"),
    # a long value within a line is cut in the message, as the loaders cut theirs
    (_line(2, "SetWeights", '{"kind": "%s", "w_b": 1, "w_t": 1, "w_d": 1}' % ("x" * 900)),
     "args of SetWeights: kind: expected one of biped, quadrotor, got '" + "x" * 76 + "..."),
    (_line(2, "x" * 900, "{}"), "command: expected one of AddWindZone, RemoveWindZone, "
     "SetAblation, SetAlphas, SetEnvironment, SetPolicy, SetWeights, got '" + "x" * 76 + "..."),
]


@pytest.mark.parametrize(("line", "problem"), BOUNDED_LINES,
                         ids=[f"{i}-{p[:20]}" for i, (_, p) in enumerate(BOUNDED_LINES)])
def test_commands_beyond_what_a_viewer_can_send_are_one_short_line(tmp_path: Path, line: str,
                                                                   problem: str) -> None:
    path = tmp_path / "commands.jsonl"
    path.write_text(line + "\n")
    with pytest.raises(SteeringError) as info:
        read_commands(path)
    assert str(info.value) == f"{path}: line 1: {problem}"


def test_the_size_of_a_commands_file_is_bounded_before_it_is_parsed(tmp_path: Path) -> None:
    from sar_viz.runs.command_log import MAX_COMMANDS, MAX_COMMANDS_FILE_BYTES

    sparse = tmp_path / "sparse.jsonl"
    with open(sparse, "wb") as f:  # no byte of it is read
        f.truncate(MAX_COMMANDS_FILE_BYTES + 1)
    with pytest.raises(SteeringError) as info:
        read_commands(sparse)
    assert str(info.value) == (f"{sparse}: expected a file of at most {MAX_COMMANDS_FILE_BYTES} "
                               f"bytes, got {MAX_COMMANDS_FILE_BYTES + 1}")
    many = tmp_path / "many.jsonl"
    many.write_text('{"step": 1, "command": "SetAblation"}\n' * (MAX_COMMANDS + 1))
    t0 = time.process_time()
    with pytest.raises(SteeringError) as info:
        read_commands(many)
    assert time.process_time() - t0 < 1.0, "counted, not parsed"
    assert str(info.value) == (f"{many}: expected at most {MAX_COMMANDS} commands (lines), got "
                               f"{MAX_COMMANDS + 1}")
    zones = tmp_path / "zones.jsonl"
    zones.write_text("".join(
        _line(2, "AddWindZone", '{"center_m": [5.0, 5.0], "radius_m": 1.0}') + "\n"
        for _ in range(20_000)))
    with pytest.raises(SteeringError) as info:
        read_commands(zones)
    assert str(info.value) == (f"{zones}: line 65: AddWindZone: expected at most 64 wind zones "
                               "at once (config.MAX_WIND_ZONES), got 65 added and not removed")


def test_a_commands_file_with_a_byte_order_mark_reads_as_without(tmp_path: Path) -> None:
    entries = [ScheduledCommand(2, SetAlphas(1.0, 2.0)), ScheduledCommand(5, SetWeights(
        "quadrotor", 0.5, 0.0, 2.0))]
    text = "".join(command_to_json(e) + "\n" for e in entries)
    path = tmp_path / "commands.jsonl"
    path.write_text("\ufeff" + text.replace("\n", "\r\n"), encoding="utf-8")
    assert read_commands(path) == entries


def test_the_mission_refuses_zones_beyond_its_map_and_its_count_naming_the_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Within the file's own bounds, but not this scenario's: `tiny` is 10 x 10 m (a 14.14 m
    diagonal) and `windy` has wind zones of its own, so 64 added zones are too many."""
    from sar_viz.config import MAX_WIND_ZONES
    from sar_viz.scenario import load_scenario

    wide = tmp_path / "wide.jsonl"
    wide.write_text(_line(1, "SetAblation", "{}") + "\n"
                    + _line(2, "AddWindZone", '{"center_m": [5.0, 5.0], "radius_m": 500}') + "\n")
    assert cli_main(["run", "--scenario", "tiny", "--commands", str(wide), "--quiet",
                     "--no-record", "--steps", "4", "--out", str(tmp_path / "a")]) == 1
    assert capsys.readouterr().err == (
        f"error: {wide}: line 2: AddWindZone at step 2: AddWindZone.radius_m: expected a number "
        "in (0, 14.14] (the map's diagonal), got 500.0\n")
    own = len(load_scenario("windy").environment.wind_zones)
    assert own > 0
    many = tmp_path / "many.jsonl"
    many.write_text("".join(_line(1, "AddWindZone", '{"center_m": [5.0, 5.0], "radius_m": 1}')
                            + "\n" for _ in range(MAX_WIND_ZONES)))
    assert cli_main(["run", "--scenario", "windy", "--commands", str(many), "--quiet",
                     "--no-record", "--steps", "2", "--out", str(tmp_path / "b")]) == 1
    assert capsys.readouterr().err == (
        f"error: {many}: line {MAX_WIND_ZONES - own + 1}: AddWindZone at step 1: AddWindZone: "
        f"expected at most {MAX_WIND_ZONES} wind zones, the mission has {MAX_WIND_ZONES} "
        "already\n")


def test_run_with_bad_commands_says_so_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.jsonl"
    assert cli_main(["run", "--scenario", "tiny", "--commands", str(missing), "--quiet",
                     "--out", str(tmp_path / "a")]) == 1
    err = capsys.readouterr().err
    assert err == f"error: {missing}: no such file\n"
    # Well-formed, but naming a subject `tiny` does not have: refused at its step.
    bad = tmp_path / "bad.jsonl"
    bad.write_text(command_to_json(ScheduledCommand(2, SetEnvironment(wind=True,
                                                                      subject="S9"))) + "\n")
    assert cli_main(["run", "--scenario", "tiny", "--commands", str(bad), "--quiet",
                     "--steps", "5", "--out", str(tmp_path / "b")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "SetEnvironment at step 2" in err and "S9" in err
    assert "Traceback" not in err
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["interrupted"] is True


# -- replay -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def replay_app(live_run: LiveRun) -> Iterator[ReplayApp]:
    app = ReplayApp(live_run.run_dir, port=free_port(), steps_per_s=30.0)
    app.start()
    try:
        yield app
    finally:
        app.stop()


def seek(app: ReplayApp, command: object) -> None:
    app.enqueue(command)
    assert app.wait_idle(30.0)
    assert app.error is None, app.error


def test_replay_puts_the_live_poses_on_the_robots_bit_for_bit(
        live_run: LiveRun, replay_app: ReplayApp) -> None:
    app = replay_app
    # no Mission: no planning
    assert type(app.mission).__module__ == "sar_viz.app.replay.replay_app"
    log = read_state_log(live_run.run_dir)
    for k in (17, 3, STEPS, 0, 29, 12, 29):
        seek(app, Seek(k))
        assert app.record is not None and app.record.step == k
        got = scene_poses(app)
        for rid, (position, wxyz) in live_run.poses[k].items():
            assert np.array_equal(got[rid][0], position), (k, rid, got[rid][0], position)
            assert np.array_equal(got[rid][1], wxyz), (k, rid)
        for robot in log.record(k).robots:  # and they are the recorded ones
            assert tuple(got[robot.id][0]) == robot.position_m
        assert app.step_slider.value == k


def test_a_jump_rebuilds_the_plots_and_the_status(replay_app: ReplayApp) -> None:
    app = replay_app
    log = app.log
    seek(app, Seek(25))
    history = app.panels.history
    assert list(history.steps) == list(range(0, 26))
    assert list(history.belief) == [log.record(k).metrics.avg_belief for k in range(26)]
    slope = {r.id: r.lateral_slope for r in log.record(25).robots}["biped_0"]
    assert history.slopes["biped_0"][-1] == slope
    seek(app, Seek(8))  # back: the history is the shorter one
    assert list(app.panels.history.steps) == list(range(0, 9))
    assert _wait(lambda: "**Step 8**" in app.panels.status.content)
    # the status' recent events are the log's up to step 8, as the live server listed them
    last = log.events_between(0, 8)[-1]
    assert f"step {last.step}: {last.message}" in app.panels.status.content
    assert not any(f"step {e.step}:" in app.panels.status.content
                   for e in log.events_between(9, STEPS) if e.step > 9)


def _wait(predicate: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_next_and_previous_event_land_on_event_steps(replay_app: ReplayApp) -> None:
    app = replay_app
    steps = app.log.event_steps(JUMP_KINDS)
    assert 5 in steps and 12 in steps  # the GUI commands are events to jump to
    seek(app, Seek(0))
    visited = []
    for _ in range(len(steps)):
        seek(app, SeekEvent(+1))
        visited.append(app.record.step)
    assert visited == [s for s in steps if s > 0]
    seek(app, SeekEvent(+1))  # no later event: stays
    assert app.record.step == steps[-1]
    assert "No later event than step" in app.event_line.content
    seek(app, SeekEvent(-1))
    assert app.record.step == steps[-2]


def test_a_jump_to_an_event_says_which_one(replay_app: ReplayApp) -> None:
    """Under the buttons and in a notification to every browser: the step, each event's kind
    and its message, as the log holds them."""
    app = replay_app
    seek(app, Seek(0))
    with ViserProbe(app.url).connect() as probe:
        for _ in range(3):
            seek(app, SeekEvent(+1))
            k = app.record.step
            events = [e for e in app.log.events_between(k, k) if e.kind in JUMP_KINDS]
            assert events
            line = app.event_line.content.replace("\\", "")  # markdown escapes
            assert app.event_line.visible and f"Step {k}: " in line
            for e in events[:3]:
                assert f"{e.kind}: {e.message}" in line, (line, e)
            assert probe.read_until(lambda k=k: any(
                n.get("title", "").startswith(f"Step {k}: ") for n in probe.notifications))
            note = next(n for n in probe.notifications if n["title"].startswith(f"Step {k}: "))
            assert events[0].kind in note["title"] and events[0].message in note["body"]


def test_event_summary_is_bounded_and_literal() -> None:
    from sar_viz.app.replay.replay_app import _plain, event_summary
    from sar_viz.record import Event

    evil = [Event(7, "found", "<img src=x onerror=alert(1)> **bold** " + "x" * 500)] * 5
    title, body = event_summary(7, evil)
    assert title == "Step 7: found"
    lines = body.splitlines()
    assert len(lines) == 4 and lines[-1] == "and 2 more"
    assert all(len(line) <= 7 + 160 for line in lines[:3]) and lines[0].endswith("...")
    shown = _plain(lines[0])
    assert "<" not in shown.replace("\\<", "") and "**" not in shown.replace("\\*", "")


def test_play_advances_and_stops_at_the_end(replay_app: ReplayApp) -> None:
    app = replay_app
    seek(app, Seek(STEPS - 5))
    seek(app, Play())
    assert _wait(lambda: app.record.step == STEPS and not app.playing, 10.0)
    assert app.step_slider.value == STEPS
    seek(app, Play())  # at the end, Play starts over
    assert _wait(lambda: 0 < app.record.step < STEPS, 5.0)
    seek(app, Pause())
    assert not app.playing


def test_steering_is_hidden_disabled_and_refused(replay_app: ReplayApp) -> None:
    app = replay_app
    panels = app.panels
    assert not panels.weights_folder.visible and not panels.environment_folder.visible
    assert not panels.reset.visible and not panels.scenario_dropdown.visible
    assert not panels.seed.visible  # nothing in a replay uses it
    assert all(w.disabled for w in panels.steering_widgets())
    assert "not shown here" in app.note.content and "seed 0" in app.note.content
    seek(app, Seek(10))
    for command in (SetWeights("biped", 9.0, 9.0, 9.0), SetEnvironment(wind=True), Reset(5)):
        seek(app, command)
    assert app.record.step == 10 and app.command_log == [] and app.error is None
    assert _wait(lambda: "refused Reset: this is a replay" in app.panels.status.content)


def test_jump_benchmark_prints_its_figures(live_run: LiveRun) -> None:
    result = bench_jumps(live_run.run_dir, jumps=20)
    assert result["jumps"] == 20
    print(f"replay jump on tiny: p50 {result['jump']['p50_ms']:.1f} ms, "
          f"p99 {result['jump']['p99_ms']:.1f} ms")


# -- export -------------------------------------------------------------------------------------


def read_viser(path: Path) -> dict[str, object]:
    """A .viser file by hand: u64 size, zstd(u64 msgpack length, msgpack, buffers)."""
    raw = path.read_bytes()
    size = struct.unpack("<Q", raw[:8])[0]
    inner = zstandard.ZstdDecompressor().decompress(raw[8:], max_output_size=size)
    n = struct.unpack("<Q", inner[:8])[0]
    data: dict[str, object] = msgspec.msgpack.decode(inner[8:8 + n])
    return data


def test_export_records_every_frame_at_its_time(live_run: LiveRun, tmp_path: Path) -> None:
    out = tmp_path / "export"
    result = export_run(live_run.run_dir, out, every=3, fps=5.0)
    assert {p.name for p in out.iterdir()} == {"index.html", RECORDING_NAME}
    page = (out / "index.html").read_text()
    assert "playbackPath" in page.split("</head>")[0] and len(page) > 100_000  # viser's client
    data = read_viser(out / RECORDING_NAME)
    frames = [*range(0, STEPS + 1, 3), STEPS] if STEPS % 3 else list(range(0, STEPS + 1, 3))
    assert result.frames == len(frames)
    assert data["durationSeconds"] == pytest.approx(STEPS / 5.0 + 1.0)
    log = read_state_log(live_run.run_dir)
    messages = data["messages"]
    assert isinstance(messages, list)
    for rid in ("biped_0", "quad_1"):
        moves = [(t, tuple(m["position"])) for t, m in messages
                 if m["type"] == "SetPositionMessage" and m["name"] == f"/robots/{rid}"]
        sent = 0
        for i, k in enumerate(frames[1:], 1):
            # frame k plays at k / fps (the sleeps add up); a pose that did not change since
            # the previous frame is not sent again
            want = next(r.position_m for r in log.record(k).robots if r.id == rid)
            before = next(r.position_m for r in log.record(frames[i - 1]).robots if r.id == rid)
            at_k = [p for t, p in moves if abs(t - k / 5.0) < 1e-9]
            assert at_k == ([want] if want != before else at_k), (rid, k)
            assert want == before or at_k
            sent += bool(at_k)
        assert sent > 0.8 * (len(frames) - 1)
    # at 5 steps a second the player's clock is not the step: the label gives both
    labels = _label_texts(messages)
    assert [k for _, k, _ in labels] == frames
    for t, k, text in labels:
        assert t == pytest.approx(k / 5.0) and f"step {k} (player {k / 5.0:.1f} s) · " in text


def _label_texts(messages: list[object]) -> list[tuple[float, int, str]]:
    """(time, step, text) of the corner label at each frame."""
    out = []
    for t, m in messages:  # type: ignore[misc]
        text = (m.get("props", {}).get("text") if m["type"] == "LabelMessage"
                else m.get("updates", {}).get("text"))
        if m.get("name") == "/export/status" and text:
            out.append((float(t), int(text.split()[1]), str(text)))
    return out


def test_the_exported_players_clock_counts_steps(live_run: LiveRun, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """By default one second of the player is one step: its time box and slider read the
    step the corner label names (the mission time beside it); the printed command serves on
    loopback only."""
    out = tmp_path / "export"
    assert cli_main(["export", str(live_run.run_dir), "--out", str(out), "--every", "4"]) == 0
    printed = capsys.readouterr().out
    assert f"python -m http.server --bind 127.0.0.1 --directory {out} 8000" in printed
    data = read_viser(out / RECORDING_NAME)
    assert data["durationSeconds"] == pytest.approx(STEPS + 1.0)
    log = read_state_log(live_run.run_dir)
    labels = _label_texts(data["messages"])  # type: ignore[arg-type]
    assert [k for _, k, _ in labels] == list(range(0, STEPS + 1, 4))
    for t, k, text in labels:
        assert t == k and "player" not in text
        assert f"step {k} · t = {log.record(k).t_s:.1f} s · " in text


def test_export_refuses_a_folder_with_other_files(live_run: LiveRun, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "thesis.tex").write_text("keep me")
    assert cli_main(["export", str(live_run.run_dir), "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "thesis.tex" in err and "Traceback" not in err
    assert (tmp_path / "thesis.tex").read_text() == "keep me"


# -- bad run directories -------------------------------------------------------------------------


def _bad_run_dirs(root: Path, good: Path) -> dict[str, tuple[Path, str]]:
    """name -> (path, what the one error line must say)."""
    log = (good / STATE_LOG_NAME).read_bytes()
    cases: dict[str, tuple[Path, str]] = {}
    cases["missing"] = (root / "does-not-exist", "no such run directory")
    other = root / "other-program"
    other.mkdir()
    (other / "data.csv").write_text("a,b\n1,2\n")
    cases["foreign folder"] = (other, "no state log here")
    text = root / "text"
    text.mkdir()
    (text / STATE_LOG_NAME).write_text("hello, I am a text file\n" * 10)
    cases["text file"] = (text, "not a sar_viz state log")
    empty = root / "empty"
    empty.mkdir()
    (empty / STATE_LOG_NAME).write_bytes(b"")
    cases["empty"] = (empty, "empty file")
    head = root / "cut-in-header"
    head.mkdir()
    (head / STATE_LOG_NAME).write_bytes(log[:200])
    cases["cut in its header"] = (head, "the file was cut short")
    flipped = root / "flipped"
    flipped.mkdir()
    damaged = bytearray(log)
    head = 16  # MAGIC and the version byte; then the header frame's u32 meta_len, body_len, crc
    meta_len = struct.unpack_from("<I", log, head)[0]
    damaged[head + 12 + meta_len + 10] ^= 0xFF  # a byte of the header frame's body
    (flipped / STATE_LOG_NAME).write_bytes(bytes(damaged))
    cases["corrupt byte"] = (flipped, "checksum mismatch")
    folder = root / "log-is-a-folder"
    (folder / STATE_LOG_NAME).mkdir(parents=True)
    cases["log is a folder"] = (folder, "is a directory")
    bomb = root / "bomb-at-step-0"
    bomb.mkdir()
    (bomb / STATE_LOG_NAME).write_bytes(log)
    hl.edit_log(bomb / STATE_LOG_NAME,
                lambda fr: hl.put_blob(fr[1], ("grids", "belief", "layers", "mean"),
                                       hl.zeros_bomb()))
    cases["a bomb in the first step"] = (bomb, "frame 1 (step 0) is damaged (corrupt belief/"
                                               "mean grid layer: a blob declares 3221225472 "
                                               "bytes, at most ")
    return cases


@pytest.mark.parametrize("command", ["replay", "export"])
def test_bad_run_directories_give_one_clear_line(
        live_run: LiveRun, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        command: str) -> None:
    for name, (path, problem) in _bad_run_dirs(tmp_path, live_run.run_dir).items():
        extra = ["--out", str(tmp_path / f"out-{name}")] if command == "export" else [
            "--port", str(free_port())]
        assert cli_main([command, str(path), *extra]) == 1, name
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1, (name, err)
        assert problem in err and str(path) in err, (name, err)
        assert "Traceback" not in err
        assert "no intact step before it" in err or name != "a bomb in the first step"
        assert not (tmp_path / f"out-{name}").exists()


def test_a_log_cut_mid_run_exports_what_it_holds(live_run: LiveRun, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    log = (live_run.run_dir / STATE_LOG_NAME).read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / STATE_LOG_NAME).write_bytes(log[:int(len(log) * 0.6)])
    last = read_state_log(cut).last_step
    assert 0 < last < STEPS
    assert cli_main(["export", str(cut), "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert captured.err == (f"warning: {cut / STATE_LOG_NAME}: the file was cut short; "
                            f"exporting steps 0..{last}\n")
    assert f"steps 0..{last}" in captured.out


# -- hostile logs: a file the user was sent ------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]
RSS_LIMIT_MB = 400
"""Peak RSS of a `sar-viz export` / `replay` process on a hostile log (a healthy export of
the same log peaks at ~130 MB; the 3 GiB bomb took 3.2 GB before it was bounded)."""
WALL_LIMIT_S = 30.0
"""The process' whole life (its imports take 2-6 s on the shared machine)."""
HOSTILE = ("flipped byte", "1 TiB record", "3 GiB grid bomb")
DAMAGED_STEP = 23


def _hostile(live_run: LiveRun, root: Path, case: str) -> tuple[Path, int, int, str]:
    """A copy of the live run's log made hostile at DAMAGED_STEP (the grid bomb: at the first
    terrain update from there): (run directory, damaged frame, its step, what the line says
    the problem is)."""
    run = root / case.replace(" ", "-")
    run.mkdir()
    path = run / STATE_LOG_NAME
    path.write_bytes((live_run.run_dir / STATE_LOG_NAME).read_bytes())
    frames = hl.read_frames(path.read_bytes())
    if case == "flipped byte":
        index = hl.step_frame(frames, DAMAGED_STEP)
        hl.flip_byte(path, index)
        return run, index, DAMAGED_STEP, "checksum mismatch"
    if case == "1 TiB record":
        index = hl.step_frame(frames, DAMAGED_STEP)
        hl.edit_log(path, lambda fr: hl.put_blob(fr[index], ("record",),
                                                 hl.tebibyte_declaration()))
        return run, index, DAMAGED_STEP, f"corrupt record: a blob declares {hl.TIB} bytes"
    step = next(f.meta["step"] for f in frames if f.meta.get("type") == "step"
                and f.meta["step"] >= DAMAGED_STEP and "terrain" in f.meta.get("grids", {}))
    index = hl.step_frame(frames, step)
    hl.edit_log(path, lambda fr: hl.put_blob(fr[index], ("grids", "terrain", "layers", "mean"),
                                             hl.zeros_bomb()))
    return run, index, step, f"corrupt terrain/mean grid layer: a blob declares {hl.BOMB_ZEROS}"


_MEASURED = """
import resource, signal, subprocess, sys
child = subprocess.Popen(sys.argv[2:])
signal.signal(signal.SIGTERM, lambda *_: child.send_signal(signal.SIGTERM))
code = child.wait()
with open(sys.argv[1], "w") as f:
    f.write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))
sys.exit(code)
"""
"""Runs a command and writes its peak RSS [KiB]: from a small process whose only child it is
(a child forked straight from pytest would count pytest's own pages, mapped until its exec,
in its peak; and pytest's RUSAGE_CHILDREN is the largest child of the whole session)."""


class _Measured:
    """`python -m sar_viz ARGS` under the launcher above; SIGTERM goes on to it."""

    def __init__(self, args: list[str], rss_file: Path, **popen: Any) -> None:
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
        self.rss_file = rss_file
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _MEASURED, str(rss_file), sys.executable, "-m", "sar_viz",
             *args], cwd=ROOT, env=env, **popen)

    def reap(self, timeout_s: float) -> tuple[int, float]:
        """Its exit code and peak RSS [MB] (killed after `timeout_s`)."""
        try:
            code = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise
        return code, int(self.rss_file.read_text()) / 1024  # KiB on Linux


@pytest.mark.parametrize("case", HOSTILE)
def test_export_of_a_hostile_log_exports_the_intact_steps(
        live_run: LiveRun, tmp_path: Path, case: str) -> None:
    run, frame, step, problem = _hostile(live_run, tmp_path, case)
    out = tmp_path / "out"
    with tempfile.TemporaryFile() as stdout, tempfile.TemporaryFile() as stderr:
        t0 = time.monotonic()
        code, rss_mb = _Measured(["export", str(run), "--out", str(out)], tmp_path / "rss",
                                 stdout=stdout, stderr=stderr).reap(120.0)
        seconds = time.monotonic() - t0
        stdout.seek(0)
        stderr.seek(0)
        printed, err = stdout.read().decode(), stderr.read().decode()
    print(f"export, {case}: {seconds:.1f} s, peak RSS {rss_mb:.0f} MB")
    assert code == 0, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"warning: {run / STATE_LOG_NAME}: frame {frame} (step {step}) is "
                          f"damaged ({problem}"), err
    assert err.endswith(f"); exporting steps 0..{step - 1}\n"), err
    assert f"(steps 0..{step - 1})" in printed
    labels = _label_texts(read_viser(out / RECORDING_NAME)["messages"])  # type: ignore[arg-type]
    assert labels[-1][1] == step - 1  # the recording ends at the last intact step
    assert seconds < WALL_LIMIT_S and rss_mb < RSS_LIMIT_MB, (seconds, rss_mb)


class _ReplayProcess:
    """`sar-viz replay RUN_DIR` on 127.0.0.1 and a free port, its output collected."""

    def __init__(self, run_dir: Path) -> None:
        self.measured = _Measured(["replay", str(run_dir), "--host", "127.0.0.1", "--port",
                                   str(free_port())], run_dir / "rss",
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.proc = self.measured.proc
        self.out: list[str] = []
        self.err: list[str] = []
        self.url: str | None = None
        for stream, sink in ((self.proc.stdout, self.out), (self.proc.stderr, self.err)):
            threading.Thread(target=self._read, args=(stream, sink), daemon=True).start()

    def _read(self, stream: Any, sink: list[str]) -> None:
        for raw in stream:
            line = raw.decode()
            sink.append(line)
            found = re.search(r"replaying .* at (http://\S+)", line)
            if found:
                self.url = found.group(1)

    def wait_url(self) -> str:
        assert _wait(lambda: self.url is not None or self.proc.poll() is not None,
                     WALL_LIMIT_S), "".join(self.err)
        assert self.url is not None, "".join(self.out + self.err)
        return self.url

    def stop(self) -> tuple[int, float]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.measured.reap(30.0)


def _visible_markdown(probe: ViserProbe, text: str) -> bool:
    w = probe.markdown_containing(text)
    return w is not None and w.props.get("visible", True) is not False


def _status_says_step(probe: ViserProbe, k: int) -> bool:
    return probe.markdown_containing(f"**Step {k}**") is not None


@pytest.mark.parametrize("case", HOSTILE)
def test_replay_of_a_hostile_log_keeps_serving_every_client(
        live_run: LiveRun, tmp_path: Path, case: str) -> None:
    """A damaged record ends the replay before it (one warning line at start); a grid that
    does not decode, met while scrubbing, is one error line in the GUI: the scene stays, and
    another browser still scrubs and gets its updates."""
    run, frame, step, problem = _hostile(live_run, tmp_path, case)
    path = run / STATE_LOG_NAME
    t0 = time.monotonic()
    server = _ReplayProcess(run)
    try:
        url = server.wait_url()
        ready_s = time.monotonic() - t0
        with ViserProbe(url).connect() as a, ViserProbe(url).connect() as b:
            if case == "3 GiB grid bomb":
                assert server.err == []  # the records all decode: nothing to say at start
                a.set_value("Step", step)
                said = f"{path}: frame {frame} (step {step}) is damaged ({problem}"
                for probe in (a, b):  # every browser sees the one line, and the scene stays
                    assert probe.read_until(lambda p=probe: _visible_markdown(p, said)), said
                    assert probe.wait_value("Step", lambda v: v == 0)
                w = b.markdown_containing(said)
                assert w is not None and w.markdown.count("\n") == 0
                assert "still showing step 0" in w.markdown
                good = step - 2
            else:
                said = f"warning: {path}: frame {frame} (step {step}) is damaged ({problem}"
                assert len(server.err) == 1 and server.err[0].startswith(said), server.err
                assert server.err[0].endswith(f"); replaying steps 0..{step - 1}\n")
                assert a.widget("Step").props["max"] == step - 1
                good = step - 1
            b.set_value("Step", good)  # the other browser goes on
            for probe in (a, b):
                assert probe.wait_value("Step", lambda v: v == good)
                assert probe.read_until(lambda p=probe: _status_says_step(p, good))
            if case == "3 GiB grid bomb":  # a good step clears the error line
                assert a.read_until(lambda: not _visible_markdown(a, "is damaged"))
    finally:
        code, rss_mb = server.stop()
    print(f"replay, {case}: ready in {ready_s:.1f} s, peak RSS {rss_mb:.0f} MB")
    err = "".join(server.err)
    assert code == 0 and "Traceback" not in err, err
    assert ready_s < WALL_LIMIT_S and rss_mb < RSS_LIMIT_MB, (ready_s, rss_mb)
