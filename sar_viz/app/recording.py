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

Everything runs on the tick thread (the checkbox only enqueues `SetRecording`), between steps.
"""

from __future__ import annotations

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


class LiveRun(Observer):
    """One recorded run of the app's mission (a loop observer of the app's tick)."""

    def __init__(self, app: RecordableApp, out_dir: Path) -> None:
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
        try:
            self.recorder = StateRecorder(out_dir, app.seed, options_dict)
            self.commands = CommandLogWriter(out_dir)
            self._take_commands()
            self._events = CommandEvents([WriteRows(self.writer), self.recorder], self.schedule)
            self._events.on_start(mission, app.record)
        except BaseException:
            # Whatever was opened is closed, and the directory's lock released.
            for part in ("commands", "recorder"):
                if hasattr(self, part):
                    getattr(self, part).close()
            self.writer.close(interrupted=True)
            raise
        self.steps_written = 1

    def _take_commands(self) -> None:
        """Commands the app gave since the last look, each taking effect at the step after the
        one the mission stood at (`steering`)."""
        log = self._log
        for stood_at, command in log[self._written:]:
            entry = ScheduledCommand(stood_at + 1, command)
            self.schedule.add(entry)
            self.commands.write(entry)
        self._written = len(log)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        self._take_commands()
        self._events.on_step(mission, record)
        self.steps_written += 1

    def close(self, interrupted: bool = False) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self._take_commands()  # given after the last step: they would have come next
            self.commands.close()
            self.recorder.close(interrupted)
        finally:
            self.writer.close(interrupted=interrupted)


class LiveRecording:
    """The Record folder: a checkbox, where it writes, and the run being written."""

    def __init__(self, app: RecordableApp, root: Path) -> None:
        assert app.server is not None
        self.app, self.root = app, Path(root)
        self.run: LiveRun | None = None
        self.last_dir: Path | None = None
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
            run = LiveRun(app, out)
        except OSError as exc:  # a directory that cannot be created or is taken
            print(f"sar_viz: cannot record: {exc}", file=sys.stderr, flush=True)
            self._uncheck()
            app.show_error(f"cannot record ({type(exc).__name__}; the server's console has "
                           "the details)")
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
        self.last_dir = run.out_dir
        print(f"sar_viz: recorded steps {run.first_step}..{run.first_step + run.steps_written - 1}"
              f" to {run.out_dir}", flush=True)
        self._show()
        return run.out_dir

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
