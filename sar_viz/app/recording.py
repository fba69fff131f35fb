"""The `Record` toggle of `serve`: the steered mission written as a run directory.

Checked, it opens `<record_root>/live-<scenario>-s<seed>-<UTC timestamp>/` (a fresh name, locked
by `report.RunWriter` with `report.RunDirLock`) and writes there what `sar-viz run` writes —
metrics.csv, events.jsonl, summary.json, scenario.toml, statelog.bin, through the same loop
observers (`report.RunWriter`'s rows, `statelog.StateRecorder`) — and commands.jsonl, the
mission commands the GUI gave (`steering.ScheduledCommand`: each with the step it took effect
at), which also appear as `command` events of their steps. Unchecked (or the server stopping)
closes the run: the summary is written then (no plots: matplotlib would hold up the tick).

Recording may start mid-mission: the rows and the state log then start at the current step
(a replay starts there), while commands.jsonl lists every command since the mission's last
reset, so `sar-viz run --scenario DIR/scenario.toml --seed S --commands DIR/commands.jsonl`
reruns the whole mission from step 0 and passes through the recorded steps as they were lived.
A Reset or another scenario ends the run; while Record stays checked the new mission gets a
new directory of its own.

A write that fails (a full disk, the file size limit) ends the run there, on its own: the step
being written goes from every file (each file takes a step whole or not at all, and the state
log, written first, drops its frame when the rows then fail), so summary.json, metrics.csv and
statelog.bin end at the same step; the summary says `interrupted: true` and the reason
(`stop_reason`). The GUI unchecks Record and shows one line; the mission goes on, unrecorded.

Everything runs on the tick thread (the checkbox only enqueues `SetRecording`), between steps.
"""

from __future__ import annotations

import contextlib
import datetime
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import viser

from sar_viz.app.commands import CommandSender
from sar_viz.app.widgets import set_value
from sar_viz.config import Scenario
from sar_viz.loop import Observer, StepObserver
from sar_viz.record import Command, MissionView, SteerableMission, StepRecord
from sar_viz.runs.command_log import CommandLogWriter
from sar_viz.runs.rundir import RunWriter, fresh_run_dir
from sar_viz.runs.runner import WriteRows
from sar_viz.runs.statelog import StateRecorder
from sar_viz.runs.steering import CommandEvents, CommandSchedule, ScheduledCommand
from sar_viz.scenario import scenario_to_toml


class RecordableApp(Protocol):
    """What the Record panel needs of the app (`sar_viz.app.server.ViserApp` is one): the
    running mission and what steered it, a place in the GUI, and the hooks it plugs into."""

    server: viser.ViserServer | None
    mission: SteerableMission | None
    record: StepRecord | None
    scenario: Scenario
    seed: int
    command_log: list[tuple[int, Command]]
    """The running mission's commands since its reset, each with the step it stood at."""

    def enqueue(self, command: Any) -> None: ...
    def on_command(self, command_type: type, handler: Callable[[Any], None]) -> None: ...
    def on_install(self, hook: Callable[[], None]) -> None: ...
    def add_observer(self, observer: StepObserver) -> None: ...
    def remove_observer(self, observer: StepObserver) -> None: ...
    def show_error(self, message: str | None) -> None: ...


@dataclass(frozen=True)
class SetRecording:
    """The Record checkbox: start (True) or stop (False) recording the running mission."""

    on: bool


def live_run_name(scenario_name: str, seed: int, now: datetime.datetime | None = None) -> str:
    """`live-<scenario>-s<seed>-<YYYYmmdd-HHMMSS>` (UTC), safe as a directory name."""
    stamp = (now or datetime.datetime.now(datetime.UTC)).strftime("%Y%m%d-%H%M%S")
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario_name) or "scenario"
    return f"live-{safe}-s{seed}-{stamp}"


def write_failure(exc: OSError) -> str:
    """A failed write in words, as summary.json's `stop_reason` and the GUI say it."""
    return f"write failed: {exc.strerror or exc}"


class LiveRun(Observer):
    """One recorded run of the app's mission (a loop observer of the app's tick)."""

    def __init__(self, app: RecordableApp, out_dir: Path,
                 on_failed: Callable[[LiveRun], None] | None = None) -> None:
        """`on_failed` is called (on the tick thread, within the step) once a failed write
        has closed the run; `failure` then says why."""
        assert app.mission is not None and app.record is not None
        mission = app.mission
        self.app, self.out_dir = app, out_dir
        self.first_step = app.record.step
        options: Any = getattr(mission, "options", None)
        options_dict = options.as_dict() if hasattr(options, "as_dict") else {}
        self.writer = RunWriter(out_dir, app.scenario, scenario_to_toml(app.scenario),
                                app.seed, options_dict)
        self.closed = False
        self.schedule = CommandSchedule()
        # This mission's list: a Reset gives the app a new one before the run is closed.
        self._log = app.command_log
        self._written = 0
        self.steps_written = 0
        self.on_failed = on_failed
        self.failure: str | None = None
        """Why the run closed on its own (a write failed), or None."""
        self.close_problems: list[str] = []
        """Files that could not be completed when the run closed (e.g. no room for the
        summary)."""
        self.commands: CommandLogWriter | None = None
        try:
            self.recorder = StateRecorder(out_dir, app.seed, options_dict)
            state_log_at = self.recorder.bytes_written
            self.commands = CommandLogWriter(out_dir)
            self._take_commands()
            # The state log first: its frame, the largest write, failing leaves no row to undo.
            self._events = CommandEvents([self.recorder, WriteRows(self.writer)], self.schedule)
            self._events.on_start(mission, app.record)
        except BaseException as exc:
            # Whatever was opened is closed, consistently, and the directory's lock released.
            if isinstance(exc, OSError):
                self.failure = write_failure(exc)
            if hasattr(self, "recorder"):
                with contextlib.suppress(OSError):
                    self.recorder.drop_frames_after(state_log_at)  # no row: no frame
            self.close(interrupted=True)
            raise
        self.steps_written = 1

    @property
    def last_step(self) -> int:
        """The last step every file of the run holds (first_step - 1: none)."""
        return self.first_step + self.steps_written - 1

    def _take_commands(self) -> None:
        """Commands the app gave since the last look, each taking effect at the step after the
        one the mission stood at (`steering`)."""
        log = self._log
        assert self.commands is not None
        for stood_at, command in log[self._written:]:
            entry = ScheduledCommand(stood_at + 1, command)
            self.schedule.add(entry)
            self.commands.write(entry)
        self._written = len(log)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        if self.closed:
            return
        state_log_at = self.recorder.bytes_written
        try:
            self._take_commands()
            self._events.on_step(mission, record)
        except OSError as exc:
            # This step goes from every file: the state log holds its frame when the rows
            # were what failed. The mission itself is not touched: it goes on unrecorded.
            self.failure = write_failure(exc)
            with contextlib.suppress(OSError):
                self.recorder.drop_frames_after(state_log_at)
            self.close(interrupted=True)
            if self.on_failed is not None:
                self.on_failed(self)
            return
        self.steps_written += 1

    def close(self, interrupted: bool = False) -> None:
        """Close every file (the summary last: it counts the steps the rows hold). Never
        raises OSError: what could not be completed is in `close_problems`."""
        if self.closed:
            return
        self.closed = True

        def attempt(what: str, close: Callable[[], object]) -> None:
            try:
                close()
            except OSError as exc:
                self.close_problems.append(f"{what}: {exc.strerror or exc}")

        try:
            if self.commands is not None:
                if self.failure is None:  # given after the last step: they would come next
                    attempt("commands.jsonl", self._take_commands)
                attempt("commands.jsonl", self.commands.close)
            if hasattr(self, "recorder"):
                attempt("the state log's end frame", lambda: self.recorder.close(interrupted))
        finally:
            attempt("summary.json", lambda: self.writer.close(
                interrupted=interrupted, stop_reason=self.failure))


class LiveRecording:
    """The Record folder: a checkbox, where it writes, and the run being written."""

    def __init__(self, app: RecordableApp, root: Path) -> None:
        assert app.server is not None
        self.app, self.root = app, Path(root)
        self.run: LiveRun | None = None
        self.last_dir: Path | None = None
        self.last_failure: str | None = None
        """Why the last run closed on its own (a write failed), or None."""
        self._sender = CommandSender(app.enqueue)
        gui = app.server.gui
        where = self.root if self.root.is_absolute() else Path.cwd() / self.root
        self.where = where
        with gui.add_folder("Record", expand_by_default=False) as self.folder:
            self.checkbox = gui.add_checkbox(
                "Record", False,
                hint="Write this mission as a run directory (what `sar-viz run` writes, plus "
                     "the GUI commands); replay it with `sar-viz replay DIR`")
            self.note = gui.add_markdown(self._idle_text())
        self.checkbox.on_update(
            lambda _: self._send(lambda: SetRecording(bool(self.checkbox.value))))
        app.on_command(SetRecording, self._set)
        app.on_install(self._on_install)

    def _send(self, command: SetRecording | Callable[[], SetRecording]) -> None:
        self._sender.send(command)  # only what the checkbox says

    def _idle_text(self) -> str:
        last = f"\n\nLast run: `{self.last_dir}`" if self.last_dir is not None else ""
        if self.last_dir is not None and self.last_failure is not None:
            last += f" (stopped: {self.last_failure})"
        return (f"Writes `live-<scenario>-s<seed>-<time>/` under `{self.where}`: metrics, "
                "events, summary, scenario, state log and `commands.jsonl`. Started "
                "mid-mission, the log starts at that step; the commands cover the whole "
                f"mission, so `sar-viz run --commands` reruns it.{last}")

    def _show(self) -> None:
        if self.run is None:
            self.note.content = self._idle_text()
        else:
            self.note.content = (f"**Recording** to `{self.run.out_dir}` from step "
                                 f"{self.run.first_step}. Uncheck to close it (a Reset or "
                                 "another scenario starts a new directory).")

    def _set(self, command: Any) -> None:
        if command.on and self.run is None:
            self.start()
        elif not command.on and self.run is not None:
            self.stop()

    def start(self) -> Path | None:
        """Open a run directory for the running mission (on the tick thread)."""
        app = self.app
        out = fresh_run_dir(self.root / live_run_name(app.scenario.name, app.seed))
        try:
            run = LiveRun(app, out, on_failed=self._failed)
        except OSError as exc:  # a directory that cannot be created or is taken, a full disk
            print(f"sar_viz: cannot record: {exc}", file=sys.stderr, flush=True)
            self._uncheck()
            app.show_error(f"cannot record ({exc.strerror or type(exc).__name__}; the "
                           "server's console has the details)")
            return None
        self.run = run
        app.add_observer(run)
        print(f"sar_viz: recording to {out}", flush=True)
        self._show()
        return out

    def stop(self, interrupted: bool = False) -> Path | None:
        """Close the run being written (on the tick thread, or once the tick thread ended)."""
        run, self.run = self.run, None
        if run is None:
            return None
        self.app.remove_observer(run)
        run.close(interrupted)
        self.last_dir, self.last_failure = run.out_dir, None
        print(f"sar_viz: recorded {_steps(run)} to {run.out_dir}{_problems(run)}", flush=True)
        self._show()
        return run.out_dir

    def _failed(self, run: LiveRun) -> None:
        """A write failed and `run` closed itself (on the tick thread, within the step; the
        app steps over a copy of its observers, so the run may leave the list now)."""
        if self.run is run:
            self.run = None
            self.app.remove_observer(run)
        self.last_dir, self.last_failure = run.out_dir, run.failure
        print(f"sar_viz: recording stopped ({run.failure}): {run.out_dir} holds "
              f"{_steps(run)}, marked interrupted{_problems(run)}; the mission goes on "
              "unrecorded", file=sys.stderr, flush=True)
        self._uncheck()
        self.app.show_error(f"Recording stopped ({run.failure}) after step {run.last_step}; "
                            "the mission goes on unrecorded")
        self._show()

    def _uncheck(self) -> None:
        with self._sender.programmatic():
            set_value(self.checkbox, False)

    def _on_install(self) -> None:
        # The recorded mission was reset or replaced: its run ends here, the new one (if Record
        # is still on) gets a directory of its own, starting at its step 0.
        if self.run is not None:
            self.stop()
            self.start()

    def close(self) -> None:
        """The server stops: close the run being written."""
        self.stop()


def _steps(run: LiveRun) -> str:
    if run.last_step < run.first_step:
        return "no step"
    return f"steps {run.first_step}..{run.last_step}"


def _problems(run: LiveRun) -> str:
    return f" (not written: {'; '.join(run.close_problems)})" if run.close_problems else ""
