"""`ViserApp`: a viser server, one mission, and the tick thread that runs it.

Threads: viser runs its own event loop and calls GUI callbacks on its thread pool; those only put
commands on `ViserApp.commands` (a `queue.Queue`). One tick thread owns the mission and the scene:
it drains the queue, applies the commands between steps, steps the mission when playing, and
sends each tick's scene changes inside `server.atomic()`. Nothing a browser sends can raise in
the tick thread: `guard.py` checks every request, frame and GUI value before viser acts on it,
the callbacks clamp again, commands that arrive together are merged (`commands.merge_batch`),
and an exception from the mission or a failed scenario load is shown in the GUI, pausing the run
instead of ending it. The scenario dropdown offers, and loads, only the scenarios listed at start.

The app works with no browser connected (viser buffers the latest state for late joiners) and with
several (every node is broadcast).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import queue
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import viser

from sar_viz import scenario as scenario_mod
from sar_viz.app import guard
from sar_viz.app import gui as gui_mod
from sar_viz.app.catalog import CatalogError, ScenarioCatalog, scenario_files
from sar_viz.app.commands import (
    EDIT_COMMANDS,
    AnyCommand,
    EditCommand,
    LoadScenario,
    OpenScenario,
    Pause,
    Play,
    Reset,
    SetDisplay,
    SetEditMode,
    SetSpeed,
    StepOnce,
    merge_batch,
)
from sar_viz.app.edit.panel import Editor
from sar_viz.app.recording import LiveRecording
from sar_viz.app.scene.panels import ScenePanels
from sar_viz.app.scene.scene import MissionScene, SceneSettings
from sar_viz.app.scene.settings import COLOUR_MODES
from sar_viz.app.status import StatusBoard
from sar_viz.app.widgets import set_value
from sar_viz.arguments import with_policies
from sar_viz.config import Scenario
from sar_viz.enums import EventKind
from sar_viz.loop import StepObserver, StopRule, advance
from sar_viz.record import Command, SetPolicy, SteerableMission, StepRecord

MissionFactory = Callable[[Scenario, "int | None"], SteerableMission]
"""(scenario, seed) -> an object with the `sar_viz.mission.Mission` interface (the
`SteerableMission` protocol), already reset for that seed (its step-0 record in
`initial_record`)."""

MAX_COMMANDS_PER_TICK = 500
"""Commands taken per loop pass (then merged); a flood of slider events cannot starve the
mission."""


class ServeError(ValueError):
    """A server that cannot start as asked (host, seed, origins, scenarios): one clear line."""


def default_mission_factory(scenario: Scenario, seed: int | None,
                            mpc_processes: int = 1) -> SteerableMission:
    from sar_viz.mission import Mission

    return Mission.on_processes(scenario, mpc_processes, seed=seed)


def close_mission(mission: object) -> None:
    """Stop what a replaced or finished mission still runs (its helper processes: the MPC's,
    the belief map's), if it can say so (`Mission.close`; other factories' missions need not)."""
    close = getattr(mission, "close", None)
    if callable(close):
        close()


def configure_scene(server: viser.ViserServer) -> None:
    """Theme, up direction and lights of every sar_viz scene (live, replay, export)."""
    # viser's Share button asks share.viser.studio for a public tunnel to this server;
    # the guard drops that request, and the button is not shown.
    server.gui.configure_theme(show_share_button=False)
    server.scene.set_up_direction("+z")
    # Shadows cost more than they show on a 20 m map (and software-rendered browsers,
    # e.g. CI's or a laptop without GPU, crawl with them).
    server.scene.configure_default_lights(True, cast_shadow=False)
    # No HDRI environment map: a software renderer stalls for seconds building it. An
    # ambient light keeps the meshes as bright as the map would.
    server.scene.configure_environment_map(None)
    server.scene.add_light_ambient("/lights/ambient", intensity=1.2)


class ViserApp:
    """The interactive server. `start()` returns once the server listens and step 0 is shown.

    What a browser sees and does is in collaborators: the scene (`MissionScene`), the panels
    (`gui.Panels`, `ScenePanels`), the Edit folder (`Editor`), the Record toggle
    (`LiveRecording`, through the hooks below), the scenario catalog and the status board. What
    stays here is one state machine: the running mission and its play / pause / step / reset /
    switch transitions, driven by the one tick thread. It is one class (about 500 lines) so that
    every transition reads and writes the same state on the same thread.

    Args:
        scenario: A loaded `Scenario`, or a bundled name / path for `load_scenario`.
        seed: Mission seed (None: the scenario's).
        host, port: Where to listen; port 0 picks a free port (see `port` after `start()`).
        mission_factory: `(scenario, seed) -> Mission`; defaults to `sar_viz.mission.Mission`.
        load_scenario, list_scenarios: default to `sar_viz.scenario`'s.
        steps_per_s: Initial play speed.
        autoplay: Start playing right away.
        extra_scenarios: Scenario files the dropdown offers besides the listed (bundled) ones
            and the one served; nothing else can be loaded from the GUI.
        allow_origins: Origins (`http://host:port`) accepted besides the server's own.
        token: When set, every request must carry it (the printed URL does).
        save_dir: The one folder the Edit folder's `Save scenario` may also write into (only
            when a browser asks; created on the first save; None: downloads only).
            `sar-viz serve` gives `--save-dir` (default `scenarios` under its working
            directory).
        record_root: Where the `Record` toggle writes its run directories (None: no `Record`
            panel; `serve` passes `runs` under the working directory).
    """

    def __init__(self, scenario: Scenario | str, seed: int | None = None, *,
                 host: str = "127.0.0.1", port: int = 8080,
                 mission_factory: MissionFactory | None = None,
                 load_scenario: Callable[[str], Scenario] | None = None,
                 list_scenarios: Callable[[], list[tuple[str, str]]] | None = None,
                 steps_per_s: float = 5.0, autoplay: bool = False,
                 extra_scenarios: Sequence[str] = (), allow_origins: Sequence[str] = (),
                 token: str | None = None, save_dir: Path | None = None,
                 record_root: Path | str | None = None) -> None:
        self._factory = mission_factory or default_mission_factory
        self.catalog = ScenarioCatalog(load_scenario, list_scenarios, extra_scenarios)
        """The scenarios the dropdown offers, and the only ones the GUI may load."""
        if isinstance(scenario, str):
            self.scenario_label = scenario
            self.scenario = self.catalog.load(scenario)
        else:
            self.scenario_label = scenario.name
            self.scenario = scenario
        self.seed = int(self.scenario.seed if seed is None else seed)
        lo, hi = gui_mod.SEED_RANGE
        if not lo <= self.seed <= hi:
            raise ServeError(f"seed {self.seed} is outside {lo}..{hi}")
        self.scenario_choices: dict[str, str] = {}
        """Dropdown label -> what `load_scenario` is given: the only scenarios the GUI loads."""
        try:
            self.policy = guard.OriginPolicy(host, tuple(allow_origins), token)
        except ValueError as exc:
            raise ServeError(str(exc)) from None
        self.guard: guard.Guard | None = None
        self.host, self._requested_port = host, port
        self.steps_per_s = gui_mod.clamp(steps_per_s, *gui_mod.SPEED_RANGE, 5.0)
        self.playing = bool(autoplay)
        self.commands: queue.Queue[AnyCommand] = queue.Queue()
        self.settings = SceneSettings()
        self.server: viser.ViserServer | None = None
        self.mission: SteerableMission | None = None
        self.observers: list[StepObserver] = []
        """Loop observers of the running mission besides the scene (e.g. a recorder)."""
        self.command_log: list[tuple[int, Command]] = []
        """Mission commands given to the running mission since its reset, each with the step
        the mission stood at (it takes effect at the next one): what a recording replays."""
        self.command_handlers: dict[type, Callable[[Any], None]] = {}
        """Handlers (run on the tick thread) of commands this class does not know, by type:
        how the Record toggle and the replay's controls plug in."""
        self.install_hooks: list[Callable[[], None]] = []
        """Called on the tick thread whenever a mission is (re)installed (start, Reset,
        another scenario): a recording closes the old mission's run and opens the new one's."""
        self.record_root = None if record_root is None else Path(record_root)
        self.recording: LiveRecording | None = None
        """The `Record` panel (`recording.LiveRecording`), when `record_root` is set."""
        self.scene: MissionScene | None = None
        self.panels: gui_mod.Panels | None = None
        self.scene_panels: ScenePanels | None = None
        if save_dir is not None and save_dir.exists() and not save_dir.is_dir():
            raise ServeError(f"save folder {save_dir}: expected a folder, got a file")
        self.save_dir = save_dir
        self.editor: Editor | None = None
        """The Edit folder and the edit state."""
        self.record: StepRecord | None = None
        self.error: str | None = None
        self.ticks = 0
        """Mission steps taken by the tick thread (reset with the mission)."""
        self.commands_applied = 0
        self.status = StatusBoard()
        """Fallbacks, recent events and when the Status panel and plots are due."""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._step_requested = False
        self.idle = threading.Event()
        """Set whenever the tick thread has drained the queue and is waiting (for tests)."""

    # -- lifecycle ---------------------------------------------------------------------------

    @property
    def port(self) -> int:
        assert self.server is not None, "start() first"
        return self.server.get_port()

    @property
    def url(self) -> str:
        """The URL to open (an all-interfaces bind shows the loopback address; with a token)."""
        return guard.browse_url(self.host, self.port, self.policy.token)

    def start(self) -> ViserApp:
        try:
            guard.resolve_listen_host(self.host)
        except ValueError as exc:
            raise ServeError(str(exc)) from None
        self.scenario_choices = self.catalog.choices(self.scenario_label)
        mission = self._factory(self.scenario, self.seed)
        record = mission.initial_record  # the factory reset it: no second world / GP build
        server, self.guard = guard.start_guarded_server(self.host, self._requested_port,
                                                        self.policy, label="sar_viz")
        self.server = server
        try:
            configure_scene(server)
            # The opening camera frames the map: MissionScene sets it for each mission.
            # Only a flag: the status line shows the count at its next refresh.
            server.on_client_connect(lambda _: self._mark_status_dirty())
            server.on_client_disconnect(lambda _: self._mark_status_dirty())
            self.panels = gui_mod.Panels(server, self.commands.put, self.scenario,
                                         self.scenario_label, list(self.scenario_choices),
                                         self.seed, self.steps_per_s)
            self.scene_panels = ScenePanels(server, self.commands.put,
                                            after_order=self.panels.status.order,
                                            view_folder=self.panels.view_folder,
                                            selected_order=self.panels.status_folder.order - 0.5)
            self._start_editor()
            self._add_panels(server)
            self._install(mission, record)
        except BaseException:
            server.stop()
            raise
        self._thread = threading.Thread(target=self._loop, name="sar_viz-tick", daemon=True)
        self._thread.start()
        return self

    def _add_panels(self, server: viser.ViserServer) -> None:
        """More panels after the standard ones (a subclass, e.g. the replay, adds its own)."""
        if self.record_root is not None:
            self.recording = LiveRecording(self, self.record_root)

    def stop(self) -> None:
        self._stop.set()
        self.commands.put(Pause())  # wake the loop
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        if self.recording is not None:  # the tick thread is gone: nothing else writes it
            self.recording.close()
        close_mission(self.mission)
        if self.server is not None:
            self.server.stop()

    def __enter__(self) -> ViserApp:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def enqueue(self, command: Any) -> None:
        """Queue an `AnyCommand`, or a command a `command_handlers` entry takes."""
        self.commands.put(command)

    # -- hooks for panels that plug in (the Record toggle, the replay's controls) -------------

    def on_command(self, command_type: type, handler: Callable[[Any], None]) -> None:
        """Run `handler(command)` on the tick thread for every queued `command_type` (it
        replaces the app's own handling of that type, if any)."""
        self.command_handlers[command_type] = handler

    def on_install(self, hook: Callable[[], None]) -> None:
        """Call `hook()` on the tick thread whenever a mission is (re)installed: at start, on a
        Reset, on another scenario."""
        self.install_hooks.append(hook)

    def add_observer(self, observer: StepObserver) -> None:
        """Tell `observer` about every step the tick thread takes (`sar_viz.loop`)."""
        self.observers.append(observer)

    def remove_observer(self, observer: StepObserver) -> None:
        if observer in self.observers:
            self.observers.remove(observer)

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Block until the tick thread has applied everything queued so far (tests)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.idle.clear()
            if self.commands.empty() and self.idle.wait(timeout=0.2) and self.commands.empty():
                return True
        return False

    # -- the tick thread ---------------------------------------------------------------------

    def _loop(self) -> None:
        next_step_s = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if self.playing or self._step_requested:
                timeout = max(0.0, next_step_s - now)
            else:
                timeout = 0.25
            batch: list[AnyCommand] = []
            try:
                if self.commands.empty():
                    self.idle.set()
                batch.append(self.commands.get(timeout=timeout))
                while len(batch) < MAX_COMMANDS_PER_TICK:
                    batch.append(self.commands.get_nowait())
            except queue.Empty:
                pass
            if self._stop.is_set():
                break
            for command in merge_batch(batch):
                self._guarded(self._handle, command)
            now = time.monotonic()
            if self._step_requested or (self.playing and now >= next_step_s):
                self.status.pace.stepped(now, playing=self.playing and not self._step_requested)
                self._step_requested = False
                self._guarded(self._step_once)
                period = 1.0 / self.steps_per_s
                next_step_s = max(next_step_s + period, now) if self.playing else now
            self._guarded(self._refresh_panels, now)

    def _guarded(self, fn: Callable[..., None], *args: object) -> None:
        """Run `fn`; any exception pauses the run and is shown in the GUI (never ends the loop)."""
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - the loop must survive anything
            self.playing = False
            self.show_error(f"{type(exc).__name__}: {exc}")
            traceback.print_exc(file=sys.stderr)

    def _handle(self, command: AnyCommand) -> None:
        self.commands_applied += 1
        if isinstance(command, EDIT_COMMANDS):
            self._edit(command)
            self._mark_status_dirty()
            return
        if self._edit_blocks(command):
            return
        handler = self.command_handlers.get(type(command))
        if handler is not None:
            handler(command)
        elif isinstance(command, Play):
            if self.mission is not None and self.mission.done:
                self.show_error("the mission is complete: press Reset to run it again")
                return
            self.playing = True
            self.show_error(None)
        elif isinstance(command, Pause):
            self.playing = False
        elif isinstance(command, StepOnce):
            self.playing = False
            self._step_requested = True
        elif isinstance(command, SetSpeed):
            self.steps_per_s = gui_mod.clamp(command.steps_per_s, *gui_mod.SPEED_RANGE, 5.0)
        elif isinstance(command, Reset):
            self._reset(command.seed)
        elif isinstance(command, LoadScenario):
            self._load_scenario(command.name_or_path, command.seed)
        elif isinstance(command, SetDisplay):
            self._set_display(command.field, command.value)
        else:
            self._apply(command)
            if self.panels is not None:
                self.panels.show_command(command)
            self.status.note(f"applied {type(command).__name__}")
        self._mark_status_dirty()

    def _apply(self, command: Command) -> None:
        """Give the mission a command (it takes effect at its next step) and log it."""
        assert self.mission is not None
        self.mission.apply(command)
        self.command_log.append((self.mission.step_index, command))

    def _set_display(self, name: str, value: object) -> None:
        if name == "terrain_colour" and value in COLOUR_MODES:
            self.settings.terrain_colour = str(value)
        elif name == "show_truth":
            self.settings.show_truth = bool(value)
        elif name == "score_robot":
            self.settings.score_robot = str(value)
        elif name in ("follow", "selected"):
            setattr(self.settings, name, None if value in (None, "", "none") else str(value))
        else:
            return
        if self.scene is not None and self.record is not None and self.mission is not None:
            with self._atomic():
                self.scene.update(self.record, self.mission)
                if name == "terrain_colour":
                    self.scene.refresh_grids(self.mission, None, force=True)
                if self.scene_panels is not None:
                    self.scene_panels.update(self.record, self.scene, self.mission)

    def _step_once(self) -> None:
        if self.mission is None:
            return
        # the loop's stop rule, as every headless run uses it (`sar_viz.loop`)
        if StopRule.of(self.mission).finished(self.mission):
            self.playing = False
            return
        try:
            # A copy: an observer may leave the list during the step (a recording whose
            # write failed closes itself).
            record = advance(self.mission, tuple(self.observers))
        except Exception as exc:
            self.playing = False
            step = self.record.step + 1 if self.record is not None else "?"
            traceback.print_exc(file=sys.stderr)
            self.show_error(f"mission step {step} failed ({type(exc).__name__}: {exc}); "
                            "paused. Press Play to try again or Reset.")
            return
        self.ticks += 1
        self._show(record)
        if StopRule.of(self.mission).finished(self.mission):
            self.playing = False
        failed = next((e for e in record.events if e.kind == EventKind.POLICY_ERROR), None)
        if failed is not None:  # the step completed (targets kept, or a stop); the user decides
            self.playing = False
            policies = getattr(self.mission, "policies", None)
            if policies is not None and self.panels is not None:  # a switch may have failed
                self.panels.show_command(SetPolicy(*policies))
            self.show_error(f"step {record.step}: {failed.message}; paused. Choose another "
                            "policy under Planner, or press Play to try again.")

    def _show(self, record: StepRecord) -> None:
        self.record = record
        self.status.on_record(record)
        assert self.panels is not None and self.scene is not None and self.mission is not None
        self.panels.record_history(record)
        with self._atomic():
            self.scene.update(record, self.mission)
            if self.scene_panels is not None:
                self.scene_panels.update(record, self.scene, self.mission)

    def _refresh_panels(self, now: float) -> None:
        if self.panels is None:
            return
        if self.scene_panels is not None and self.scene is not None:
            self.scene_panels.track_cameras(self.scene)
        status = self.status
        achieved = status.achieved_rate(self.playing)  # every pass: a pause ends the run
        if status.status_due(now):
            done = bool(self.mission is not None and self.mission.done)
            self.panels.refresh_status(gui_mod.status_markdown(
                self.record, playing=self.playing, steps_per_s=self.steps_per_s,
                scenario_label=self.scenario_label, seed=self.seed, fallbacks=status.fallbacks,
                last_fallback_step=status.last_fallback_step, done=done,
                recent_events=list(status.events),
                n_clients=len(self.server.get_clients()) if self.server is not None else 0,
                achieved_steps_per_s=achieved, policies=getattr(self.mission, "policies", None),
                propositions=self.mission.scenario.propositions if self.mission is not None
                else ()))
        # Only when a step added to the history: a paused server sends idle clients nothing.
        if status.plots_due(now):
            self.panels.refresh_plots()

    def _mark_status_dirty(self) -> None:
        self.status.status_dirty = True

    def _atomic(self) -> contextlib.AbstractContextManager[None]:
        assert self.server is not None
        return self.server.atomic()

    def show_error(self, message: str | None) -> None:
        """Show `message` in the GUI's error line (None clears it)."""
        self.error = message
        if self.panels is not None:
            self.panels.show_error(message)
        self._mark_status_dirty()

    # -- reset and scenario switching ---------------------------------------------------------

    def _install(self, mission: SteerableMission, record: StepRecord) -> None:
        """Make `mission` the current one and (re)build the scene for it."""
        assert self.server is not None
        if self.scene is not None:
            self.scene.remove()
            self.scene = None
        self.settings.score_robot = None
        self.mission = mission
        self.settings.selected = None
        self.scene = MissionScene(
            self.server, mission, self.settings,
            on_select=lambda what: self.commands.put(SetDisplay("selected", what)))
        if self.scene_panels is not None:
            self.scene_panels.bind(mission.scenario, mission, self.settings.follow)
        self.ticks = 0
        self.status.clear()
        self._show(record)
        if self.editor is not None:
            self.editor.bind(mission, self.seed)
        for hook in self.install_hooks:
            hook()

    def _reset(self, seed: int | None) -> None:
        """The mission a fresh start gives for this scenario and seed (what `sar-viz run`
        runs): the panels go back to the scenario's own settings and no command is applied.
        (Re-applying the panels' values, even unchanged ones, made the first assignment after
        a reset differ: every command triggers a re-assignment.)"""
        self.playing = False
        seed = self.seed if seed is None else int(seed)
        assert self.mission is not None and self.panels is not None
        record = self.mission.reset(seed)
        self.seed = seed
        self.command_log = []
        self.panels.bind_scenario(self.scenario, self.scenario_label)
        self._install(self.mission, record)
        self.show_error(None)

    def _load_scenario(self, name: str, seed: int | None) -> None:
        assert self.panels is not None
        if name == self.scenario_label:
            return
        source = self.scenario_choices.get(name)
        if source is None:
            # Never reaches the filesystem: only what was listed at start can be loaded.
            self.panels.revert_scenario_choice(self.scenario_label)
            self.show_error(f"{name[:80]!r} is not one of the listed scenarios "
                            f"(still running {self.scenario_label!r})")
            return
        try:
            scenario = self.catalog.load(source)
            seed = int(scenario.seed if seed is None else seed)
            mission, record = self._start_mission(scenario, seed)
        except Exception as exc:  # noqa: BLE001 - any failure keeps the running mission
            self.panels.revert_scenario_choice(self.scenario_label)
            # The full message (which may quote the file) only on the server's console; every
            # browser sees a short one.
            print(f"sar_viz: could not load scenario {name!r}: {exc}", file=sys.stderr,
                  flush=True)
            self.show_error(f"could not load scenario {name!r} ({type(exc).__name__}; the "
                            f"server's console has the details). Still running "
                            f"{self.scenario_label!r}.")
            return
        self._switch_to(scenario, name, seed, mission, record, frame=True)

    def _start_mission(self, scenario: Scenario, seed: int
                       ) -> tuple[SteerableMission, StepRecord]:
        """A mission for (scenario, seed) from the factory, reset, with its step-0 record."""
        lo, hi = gui_mod.SEED_RANGE
        if not lo <= seed <= hi:
            raise ServeError(f"seed {seed} is outside {lo}..{hi}")
        mission = self._factory(scenario, seed)
        return mission, mission.initial_record

    def _switch_to(self, scenario: Scenario, label: str, seed: int,
                   mission: SteerableMission, record: StepRecord, frame: bool) -> None:
        """Make `mission` (on another scenario) the running one and close the previous one;
        if installing it fails, the previous mission comes back, reset, and the error rises.
        `frame`: point every camera at the whole (new) map."""
        assert self.panels is not None
        old = (self.scenario, self.scenario_label, self.mission, self.seed)
        self.playing = False
        try:
            self.scenario, self.scenario_label, self.seed = scenario, label, seed
            self.command_log = []  # what a recording of the new mission replays starts here
            self._install(mission, record)
            self.panels.bind_scenario(scenario, label)
        except Exception:
            self.scenario, self.scenario_label, self.mission, self.seed = old
            self.panels.revert_scenario_choice(self.scenario_label)
            self.command_log = []
            assert self.mission is not None  # a scenario loads only over a running mission
            self._install(self.mission, self.mission.reset(self.seed))
            close_mission(mission)
            raise
        close_mission(old[2])
        with self.panels.programmatic():
            set_value(self.panels.seed, seed)
        if frame and self.scene is not None:
            self.scene.frame_clients()
        self.show_error(None)

    # -- editing -------------------------------------------------------------------------------

    def _start_editor(self) -> None:
        assert self.server is not None
        self.editor = Editor(self.server, self.commands.put, self.scenario, self.seed,
                             self.save_dir)
        self.editor.apply_command = self._apply  # live wind zones are recorded like the GUI's
        if self.guard is not None:
            self.guard.on_upload_refused = self.editor.upload_refused

    def _edit_blocks(self, command: AnyCommand) -> bool:
        """Play and Step wait while Edit mode is on (the mission is paused for editing)."""
        if isinstance(command, (Play, StepOnce)) and self.editor is not None \
                and self.editor.active:
            self.show_error("Edit mode is on: apply or discard the edits, or uncheck Edit "
                            "mode, to run the mission")
            return True
        return False

    def _edit(self, command: EditCommand) -> None:
        assert self.editor is not None
        if isinstance(command, SetEditMode) and command.on:
            self.playing = False
        scenario = self.editor.handle(command)
        if scenario is not None:
            self._run_edited(command, scenario)

    def _run_edited(self, command: EditCommand, scenario: Scenario) -> None:
        """Start the mission on an edited or uploaded (already validated) scenario; on any
        failure the running mission is kept and the editor shows why."""
        assert self.panels is not None and self.editor is not None
        if isinstance(command, OpenScenario):
            label = f"upload: {scenario.source}"
        else:
            label = self.scenario_label.removesuffix(" (edited)") + " (edited)"
        seed = int(scenario.seed)
        try:
            mission, record = self._start_mission(scenario, seed)
        except Exception as exc:  # noqa: BLE001 - any failure keeps the running mission
            print(f"sar_viz: could not start the mission on {label!r}: {exc}", file=sys.stderr,
                  flush=True)
            self.editor.failed(command, f"could not start the mission on {label!r} "
                               f"({type(exc).__name__}: {str(exc)[:200]}); still running "
                               f"{self.scenario_label!r}")
            return
        other_map = scenario.map.size_m != self.scenario.map.size_m
        self._switch_to(scenario, label, seed, mission, record, frame=other_map)
        self.editor.applied(command, label)


# ---------------------------------------------------------------------------------------------


def _wait_for_stop(stop: threading.Event) -> None:
    """Block until `stop` is set (SIGTERM / SIGHUP) or Ctrl-C (KeyboardInterrupt)."""
    while not stop.wait(0.5):
        pass


@contextlib.contextmanager
def _stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """SIGTERM and SIGHUP set `stop` while inside (a service manager's or a closed terminal's
    way of ending the server); the previous handlers come back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    signals = [signal.SIGTERM] + ([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in signals}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def serve(scenario_name_or_path: str | Scenario, seed: int | None = None, host: str = "127.0.0.1",
          port: int = 8080, mission_factory: MissionFactory | None = None, *,
          load_scenario: Callable[[str], Scenario] | None = None,
          list_scenarios: Callable[[], list[tuple[str, str]]] | None = None,
          steps_per_s: float = 5.0, autoplay: bool = False,
          extra_scenarios: Sequence[str] = (), allow_origins: Sequence[str] = (),
          token: bool | str = False, record_root: Path | str | None = "runs",
          save_dir: Path | str | None = "scenarios") -> None:
    """Run the interactive server until Ctrl-C, SIGTERM or SIGHUP (what `sar-viz serve` calls).

    Each of them stops the tick thread and the server and returns normally (the command then
    exits 0: stopping is how a server ends, nothing is lost). `token=True` makes a random token.
    `save_dir` (relative: to the working directory) is where `Save scenario` may write.
    """
    token_value = guard.new_token() if token is True else (token or None)
    if guard.is_all_interfaces(host):
        hint = "" if token_value else " (add --token to require the printed URL's token)"
        print(f"warning: listening on all interfaces ({host or '*'}): anyone who can reach "
              f"this machine can open and drive the planner{hint}", file=sys.stderr, flush=True)
    stop = threading.Event()
    with _stop_on_signals(stop):
        app = ViserApp(scenario_name_or_path, seed, host=host, port=port,
                       mission_factory=mission_factory, load_scenario=load_scenario,
                       list_scenarios=list_scenarios, steps_per_s=steps_per_s,
                       autoplay=autoplay, extra_scenarios=extra_scenarios,
                       allow_origins=allow_origins, token=token_value,
                       save_dir=None if save_dir is None else Path(save_dir).absolute(),
                       record_root=record_root)
        run_until_stopped(app, stop,
                          f"serving {app.scenario_label!r} (seed {app.seed})")


def run_until_stopped(app: ViserApp, stop: threading.Event, what: str) -> None:
    """Start `app`, print its URL, block until `stop` is set or Ctrl-C, stop it."""
    app.start()
    try:
        print(f"sar_viz: {what} at {app.url}", flush=True)
        print("open that URL in a browser; Ctrl-C stops the server", flush=True)
        try:
            _wait_for_stop(stop)
        except KeyboardInterrupt:
            pass
    finally:
        app.stop()
    print("sar_viz: server stopped", flush=True)


def run_serve(args: argparse.Namespace, mission_factory: MissionFactory | None = None,
              **kwargs: Any) -> int:
    scenarios = args.scenario if isinstance(args.scenario, list) else [args.scenario]
    scenarios = [s for s in scenarios if s] or ["paper_default"]
    try:
        files = scenario_files(scenarios, getattr(args, "scenarios_dir", None))
    except CatalogError as exc:
        raise ServeError(str(exc)) from None
    search, motion = getattr(args, "search", None), getattr(args, "motion", None)
    if search is not None or motion is not None:  # every scenario the catalog loads by name
        load = kwargs.pop("load_scenario", None) or scenario_mod.load_scenario
        kwargs["load_scenario"] = lambda name: with_policies(load(name), search, motion)
    if mission_factory is None:
        processes = getattr(args, "mpc_processes", 1)
        mission_factory = functools.partial(default_mission_factory, mpc_processes=processes)
    serve(scenarios[0], seed=args.seed, host=args.host, port=args.port,
          mission_factory=mission_factory, extra_scenarios=files,
          allow_origins=getattr(args, "allow_origin", ()), token=getattr(args, "token", False),
          record_root=getattr(args, "record_dir", "runs"),
          save_dir=getattr(args, "save_dir", "scenarios"), **kwargs)
    return 0
