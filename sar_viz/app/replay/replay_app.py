"""`sar-viz replay RUN_DIR`: the live server's scene and panels, driven by a recorded run.

`ReplayApp` is a `ViserApp` whose "mission" is the run's state log (`sar_viz.runs.replay.
ReplayMission`): the very same `MissionScene`, `Panels` and `ScenePanels` draw it, from the
records and grids the live mission offered; nothing is planned or estimated again. The tick
thread plays it forward at the playback speed (Play / Pause / Next step / the speed slider of
the Mission folder) and jumps on request:

- the `Step` slider (first .. last recorded step), and `Previous event` / `Next event` (found,
  picked up, delivered, task change, environment, and the GUI commands of a steered run);
- a jump rebuilds what a live session accumulated up to that step: the plots' history, the
  status panel's recent events and solver-fallback count, and the terrain mesh (forced: the
  live rate limit would leave the old one up). `jump_ms` keeps each jump's server-side time.

The widgets that steer a live mission (weights, environment switches, Reset, seed, the scenario
dropdown) are disabled and hidden, and the Mission folder says so; any mission command that
still arrives is refused with a notice (a browser can send anything). A jump to an event says
which one it landed on, under the buttons and in a notification.

The log may be damaged or hand-made (a file the user was sent): at start every step's record is
decoded (the plots' history needs them), and the replay ends before the first one that does not
decode (one warning line); the grids and scores of a step are decoded before it is drawn, and one
that does not decode leaves the scene where it was, with the error in the Mission folder, while
the server goes on serving every client.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from sar_viz.app import guard
from sar_viz.app import gui as gui_mod
from sar_viz.app.commands import CommandSender, LoadScenario, Pause, Play, Reset
from sar_viz.app.server import ServeError, ViserApp, _stop_on_signals, run_until_stopped
from sar_viz.app.status import EVENTS_PER_STEP, RECENT_EVENTS
from sar_viz.app.widgets import set_value
from sar_viz.config import Scenario
from sar_viz.kinds import profile
from sar_viz.record import Command, Event, StepRecord
from sar_viz.runs.replay import ReplayMission
from sar_viz.runs.statelog import (
    EVENT_KINDS,
    FrameError,
    StateLog,
    StateLogError,
    read_state_log,
)
from sar_viz.runs.steering import COMMAND_EVENT, command_types

JUMP_KINDS = (*EVENT_KINDS, COMMAND_EVENT)
"""Event kinds the previous / next event buttons stop at."""
EVENTS_SHOWN = 3
"""Events of a step listed after a jump to it (then "and N more")."""
MESSAGE_CHARS = 160
"""An event message is cut to this many characters when shown (a log can hold anything)."""


@dataclass(frozen=True)
class Seek:
    """Go to a recorded step (the Step slider)."""

    step: int


@dataclass(frozen=True)
class SeekEvent:
    """Go to the previous (-1) or next (+1) step with an event of `JUMP_KINDS`."""

    direction: int


class ReplayDriver(ReplayMission):
    """A recorded run as the app's mission: `step()` moves one recorded step on, `reset()`
    goes back to the first; it takes no commands (nothing is planned again)."""

    def step(self) -> StepRecord:
        return self.seek(self.step_index + 1)

    def reset(self, seed: int | None = None) -> StepRecord:
        return self.seek(self.log.first_step)

    def apply(self, command: Command) -> None:
        raise ValueError("a replay takes no mission commands")


@dataclass(frozen=True)
class _History:
    """Per recorded step (index = step - first step): what the live panels accumulate."""

    steps: np.ndarray
    t_s: np.ndarray
    belief: np.ndarray
    terrain_std: np.ndarray
    slopes: dict[str, np.ndarray]
    fallbacks: np.ndarray
    """Solver fallbacks up to and including each step."""
    last_fallback: np.ndarray
    """The last step with a fallback up to each step (-1: none)."""


def _history(log: StateLog, bipeds: Sequence[str]) -> _History:
    """Every step's record, once: the first one that does not decode ends the log there
    (`StateLog.cut_at`; StateLogError when it is the first step, whose grids must decode too)."""
    k = log.first_step
    try:
        log.decode_step(k)
        for k in log.steps:
            log.record(k)
    except FrameError as exc:
        log.cut_at(k, exc.damage)
    n = len(log.steps)
    steps, t_s = np.zeros(n), np.zeros(n)
    belief, std = np.zeros(n), np.zeros(n)
    slopes = {rid: np.full(n, np.nan) for rid in bipeds}
    fallbacks = np.zeros(n, dtype=np.int64)
    last = np.full(n, -1, dtype=np.int64)
    count, last_step = 0, -1
    for i, k in enumerate(log.steps):
        rec = log.record(k)
        steps[i], t_s[i] = rec.step, rec.t_s
        belief[i], std[i] = rec.metrics.avg_belief, rec.metrics.avg_terrain_std
        for r in rec.robots:
            if r.id in slopes:
                slopes[r.id][i] = r.lateral_slope
        if rec.mpc_status != "ok":
            count, last_step = count + 1, rec.step
        fallbacks[i], last[i] = count, last_step
    return _History(steps, t_s, belief, std, slopes, fallbacks, last)


class ReplayApp(ViserApp):
    """A replay server for one run directory (or an opened `StateLog`).

    Raises StateLogError (one line) for a run directory without a readable state log."""

    def __init__(self, run_dir: Path | str | StateLog, *, host: str = "127.0.0.1",
                 port: int = 8080, steps_per_s: float = 10.0,
                 allow_origins: Sequence[str] = (), token: str | None = None,
                 autoplay: bool = False) -> None:
        self.log = run_dir if isinstance(run_dir, StateLog) else read_state_log(run_dir)
        self.run_dir = self.log.path.parent
        scenario = self.log.scenario
        super().__init__(scenario, seed=self.log.seed, host=host, port=port,
                         mission_factory=self._driver_for, load_scenario=self._no_load,
                         list_scenarios=lambda: [], steps_per_s=steps_per_s, autoplay=autoplay,
                         allow_origins=allow_origins, token=token)
        self.scenario_label = f"{scenario.name}, replay"
        self.driver: ReplayDriver | None = None
        self.jump_ms: list[float] = []
        """Server-side time of every jump (seek, panels, scene update, grids, plots) [ms]."""
        walkers = [r.id for r in scenario.robots if profile(r.kind).walks_on_terrain]
        self._history = _history(self.log, walkers)
        self._pending_seek: int | None = None
        self._sender = CommandSender(self.enqueue)
        self._frame_error = False
        """The error line shows a step that did not decode (the next good jump clears it)."""

    # -- the "mission" -----------------------------------------------------------------------

    def _driver_for(self, scenario: Scenario, seed: int | None) -> ReplayDriver:
        self.driver = ReplayDriver(self.log)
        return self.driver

    def _start_editor(self) -> None:
        """A replay shows a recorded run: nothing to edit (no Edit folder)."""

    @staticmethod
    def _no_load(name: str) -> Scenario:
        raise ServeError("a replay shows one recorded run; it loads no scenario")

    # -- panels ------------------------------------------------------------------------------

    def _add_panels(self, server: viser.ViserServer) -> None:
        panels = self.panels
        assert panels is not None
        log = self.log
        for widget in panels.steering_widgets():
            widget.disabled = True
        for folder in panels.steering_folders():
            folder.visible = False
        # What cannot act in a replay is not shown (the recorded seed is in the note).
        for widget in (panels.reset, panels.seed, panels.scenario_dropdown):
            widget.visible = False
        panels.step.label = "Next step"
        panels.speed.label = "Playback [steps/s]"
        last = max(log.last_step, log.first_step + 1)  # a slider needs min < max
        with panels.mission_folder:
            self.step_slider = server.gui.add_slider(
                "Step", log.first_step, last, 1, log.first_step,
                hint="Jump to any recorded step (the scene, status and plots follow)")
            self.previous_event = server.gui.add_button(
                "Previous event", icon=viser.Icon.PLAYER_SKIP_BACK,
                hint="Found, picked up, delivered, task change, environment or GUI command")
            self.next_event = server.gui.add_button(
                "Next event", icon=viser.Icon.PLAYER_SKIP_FORWARD,
                hint="Found, picked up, delivered, task change, environment or GUI command")
            self.event_line = server.gui.add_markdown("", visible=False)
            """Which event the last previous / next event jump landed on."""
            self.note = server.gui.add_markdown(self._note())
        self.step_slider.on_update(lambda _: self._send(lambda: Seek(int(round(
            gui_mod.clamp(self.step_slider.value, log.first_step, log.last_step,
                          log.first_step))))))
        self.previous_event.on_click(lambda _: self._send(lambda: SeekEvent(-1)))
        self.next_event.on_click(lambda _: self._send(lambda: SeekEvent(+1)))
        self.on_command(Seek, lambda c: self._request_seek(c.step))
        self.on_command(SeekEvent, self._seek_event)
        self.on_command(Play, self._play)
        self.on_command(Pause, self._pause)
        self.on_command(Reset, self._refuse)
        self.on_command(LoadScenario, self._refuse)
        for cls in command_types().values():  # every mission command, also later ones
            self.on_command(cls, self._refuse)

    def _note(self) -> str:
        log = self.log
        lines = [f"**Replay** of `{self.run_dir}`: steps {log.first_step}..{log.last_step} "
                 f"of `{log.scenario.name}`, seed {log.seed}, as recorded ({log.writer}). "
                 "Nothing is planned again."]
        if log.first_step > 0:
            lines.append(f"The recording started at step {log.first_step} (mid-mission).")
        if log.damage is not None:
            lines.append(f"The log is damaged at {log.damage.where()}: it ends at step "
                         f"{log.last_step}.")
        elif log.truncated:
            lines.append(f"The log was cut short: it ends at step {log.last_step}.")
        elif log.interrupted:
            lines.append("The run was interrupted.")
        lines.append("Weights, Environment, Reset, the seed and the scenario dropdown steer a "
                     "live mission: not shown here.")
        return "\n\n".join(lines)

    def _send(self, command: Any) -> None:
        self._sender.send(command)

    def _sync_slider(self, step: int) -> None:
        if int(self.step_slider.value) == step:
            return
        with self._sender.programmatic():
            set_value(self.step_slider, step)

    # -- commands (tick thread) ----------------------------------------------------------------

    def _refuse(self, command: Any) -> None:
        self.status.note(f"refused {type(command).__name__}: this is a replay")
        if self.server is not None:
            for client in self.server.get_clients().values():
                client.add_notification("Replay", "This is a recorded run: it cannot be "
                                        "steered, reset or switched.", auto_close_seconds=4.0,
                                        color="yellow")

    def _apply(self, command: Command) -> None:
        self._refuse(command)

    def _play(self, command: Play) -> None:
        driver = self.driver
        assert driver is not None
        if driver.step_index >= driver.last_step:  # at the end: play it again
            self.jump(driver.log.first_step)
        self.playing = True
        self.show_error(None)

    def _pause(self, command: Pause) -> None:
        self.playing = False
        self._refresh_grids()

    def _request_seek(self, step: int) -> None:
        # Slider drags arrive many to a tick: only the last one of a loop pass is drawn.
        self._pending_seek = int(step)

    def _seek_event(self, command: SeekEvent) -> None:
        driver = self.driver
        assert driver is not None
        if command.direction < 0:
            target = driver.previous_event_step(JUMP_KINDS)
        else:
            target = driver.next_event_step(JUMP_KINDS)
        if target is None:
            none = "no earlier event" if command.direction < 0 else "no later event"
            self.status.note(none)
            self._show_event_line(f"*{none.capitalize()} than step {driver.step_index}.*")
            return
        self.playing = False
        self._pending_seek = None
        if self.jump(target).step != target:
            return  # it did not decode: the error line says so
        events = [e for e in self.log.events_between(target, target) if e.kind in JUMP_KINDS]
        title, body = event_summary(target, events)
        self._show_event_line("\n\n".join([f"**{_plain(title)}**",
                                             *map(_plain, body.splitlines())]))
        if self.server is not None:
            for client in self.server.get_clients().values():
                client.add_notification(title, body, auto_close_seconds=6.0, color="blue")

    def _show_event_line(self, markdown: str) -> None:
        self.event_line.content = markdown
        self.event_line.visible = True

    # -- moving through the run (tick thread) -------------------------------------------------

    def _step_once(self) -> None:
        driver = self.driver
        if driver is None:
            return
        if driver.step_index >= driver.last_step:
            self.playing = False
            return
        if not self._decodes(driver.step_index + 1):
            return
        record = driver.seek(driver.step_index + 1)
        self.ticks += 1
        self._show(record)
        self._sync_slider(record.step)
        if record.step >= driver.last_step:
            self.playing = False
            self._refresh_grids()

    def _refresh_panels(self, now: float) -> None:
        if self._pending_seek is not None:
            step, self._pending_seek = self._pending_seek, None
            self.jump(step)
        super()._refresh_panels(now)

    def _refresh_grids(self) -> None:
        """The terrain mesh of the current step, whatever the live rate limit skipped."""
        if self.scene is not None and self.driver is not None:
            with self._atomic():
                self.scene.refresh_grids(self.driver, None, force=True)

    def _decodes(self, step: int) -> bool:
        """Whether everything drawn at `step` decodes; if not, the run pauses where it is and
        the Mission folder shows the one line (file, frame, step) until a good step is shown."""
        assert self.driver is not None
        try:
            self.log.decode_step(step)
        except StateLogError as exc:
            self.playing = False
            self._frame_error = True
            self.show_error(f"{exc}; still showing step {self.driver.step_index}")
            self.status.note(f"step {step} does not decode")
            if self.record is not None:
                self._sync_slider(self.record.step)
            return False
        if self._frame_error:
            self._frame_error = False
            self.show_error(None)
        return True

    def jump(self, step: int) -> StepRecord:
        """Show recorded step `step` (clamped) as the live server showed it then; a step that
        does not decode leaves the current one shown (and returns its record)."""
        t0 = time.perf_counter()
        driver, panels, scene = self.driver, self.panels, self.scene
        assert driver is not None and panels is not None and scene is not None
        if not self._decodes(driver.clamp(step)):
            return driver.record
        record = driver.seek(step)
        k = record.step
        i = k - driver.log.first_step
        h = self._history
        lo = max(0, i + 1 - gui_mod.PLOT_HISTORY)
        window = slice(lo, i + 1)
        panels.set_history(h.steps[window].tolist(), h.t_s[window].tolist(),
                           h.belief[window].tolist(), h.terrain_std[window].tolist(),
                           {rid: v[window].tolist() for rid, v in h.slopes.items()})
        self.status.fallbacks = int(h.fallbacks[i])
        self.status.last_fallback_step = (int(h.last_fallback[i]) if h.last_fallback[i] >= 0
                                          else None)
        self._rebuild_events(k)
        self.record = record
        with self._atomic():
            # The mesh first (forced), so the scene's own rate-limited refresh skips it.
            scene.refresh_grids(driver, None, force=True)
            scene.update(record, driver)
            if self.scene_panels is not None:
                self.scene_panels.update(record, scene, driver)
        panels.refresh_plots()
        self.status.plots_drawn(time.monotonic())
        self.status.status_dirty = True
        self._sync_slider(k)
        self.jump_ms.append(1e3 * (time.perf_counter() - t0))
        return record

    def _rebuild_events(self, step: int) -> None:
        """The status panel's recent events as a live session would hold them at `step` (the
        last three events of each step, the newest six)."""
        log = self.log
        lo = step
        while True:  # look back far enough for six lines, or to the first step
            lo = max(log.first_step, lo - 50)
            by_step: dict[int, list[str]] = {}
            for e in log.events_between(lo, step):
                by_step.setdefault(e.step, []).append(f"step {e.step}: {e.message}")
            lines = [m for s in sorted(by_step) for m in by_step[s][-EVENTS_PER_STEP:]]
            if len(lines) >= RECENT_EVENTS or lo == log.first_step:
                break
        self.status.events.clear()
        self.status.events.extend(lines[-RECENT_EVENTS:])


# ---------------------------------------------------------------------------------------------


def replay(run_dir: Path | str, host: str = "127.0.0.1", port: int = 8080, *,
           allow_origins: Sequence[str] = (), token: bool | str = False,
           steps_per_s: float = 10.0) -> None:
    """Serve a recorded run until Ctrl-C, SIGTERM or SIGHUP (what `sar-viz replay` calls).
    StateLogError / ServeError (one line) before anything starts when it cannot."""
    log = read_state_log(run_dir)
    token_value = guard.new_token() if token is True else (token or None)
    if guard.is_all_interfaces(host):
        hint = "" if token_value else " (add --token to require the printed URL's token)"
        print(f"warning: listening on all interfaces ({host or '*'}): anyone who can reach "
              f"this machine can open the replay{hint}", file=sys.stderr, flush=True)
    stop = threading.Event()
    with _stop_on_signals(stop):
        app = ReplayApp(log, host=host, port=port, allow_origins=allow_origins,
                        token=token_value, steps_per_s=steps_per_s)
        warning = log.warning("replaying")  # after the app decoded every record
        if warning is not None:
            print(f"warning: {warning}", file=sys.stderr, flush=True)
        run_until_stopped(app, stop, f"replaying {str(app.run_dir)!r} (steps "
                                     f"{log.first_step}..{log.last_step})")


def run_replay(args: argparse.Namespace) -> int:
    """`sar-viz replay`: 0 after Ctrl-C / SIGTERM / SIGHUP; 1 with one line for a run
    directory that cannot be replayed or a server that cannot start."""
    path = Path(args.run_dir)
    try:
        if not path.exists():
            raise StateLogError(f"{path}: no such run directory")
        replay(path, args.host, args.port, allow_origins=args.allow_origin, token=args.token,
               steps_per_s=args.steps_per_s)
    except (StateLogError, ServeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


def event_summary(step: int, events: Sequence[Event]) -> tuple[str, str]:
    """What a jump landed on: a title ("Step 12: found, task_change") and one line per event
    ("found: S1 found by quad_1"), at most EVENTS_SHOWN of them."""
    kinds = list(dict.fromkeys(e.kind for e in events))
    title = f"Step {step}: {', '.join(kinds[:EVENTS_SHOWN]) or 'an event'}"
    if len(kinds) > EVENTS_SHOWN:
        title += ", ..."
    lines = [f"{e.kind}: {_cut(e.message)}" for e in events[:EVENTS_SHOWN]]
    if len(events) > EVENTS_SHOWN:
        lines.append(f"and {len(events) - EVENTS_SHOWN} more")
    return _cut(title), "\n".join(lines)


def _cut(text: str) -> str:
    """One line of at most MESSAGE_CHARS characters."""
    line = " ".join(str(text).split())
    return line if len(line) <= MESSAGE_CHARS else line[:MESSAGE_CHARS - 3] + "..."


def _plain(text: str) -> str:
    """Text from the log shown as markdown, literally (no tags, no formatting)."""
    for ch in "\\`*_[]<>#|~":
        text = text.replace(ch, "\\" + ch)
    return text
