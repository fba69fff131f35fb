"""The Edit folder and the planned items in the scene: `Editor` coordinates its collaborators.

Callbacks (viser's threads) only read their widgets and enqueue an edit command
(`commands.EditCommand`); the tick thread calls `Editor.handle`, which changes the one
server-side `EditState` and redraws it for every browser. `handle` returns a validated scenario
when the app must start a mission on it (`Apply edits`, `Open scenario`); the app reports back
with `applied` / `failed`.

The collaborators, one job each:
- `widgets.EditWidgets`: the folder's controls, what their callbacks send, what they show;
- `picking.Picker`: where a click lands (an item to select, or a point on the terrain estimate);
- `drawing.EditDrawing`: the `/edit/` scene nodes (the items, the keep-out discs of
  `keepout`, the selection, the gizmo);
- `saving.ScenarioFiles`: `Save scenario` (download, write on the server) and `Open scenario`;
- `live.LiveWind`: wind zones a click drops into the running mission.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import viser

from sar_viz.app.commands import (
    ApplyEdits,
    CommandSender,
    DeleteSelected,
    DiscardEdits,
    EditClick,
    EditCommand,
    EditProps,
    MoveItem,
    OpenScenario,
    PositionTyped,
    SaveScenario,
    SetEditMode,
    SetLiveWind,
    UploadRefused,
)
from sar_viz.app.edit.drawing import EditDrawing
from sar_viz.app.edit.editing import (
    PLACE_KINDS,
    EditError,
    EditState,
    loader_problem,
    validated,
)
from sar_viz.app.edit.keepout import legend
from sar_viz.app.edit.live import LiveWind
from sar_viz.app.edit.picking import Picker, click_from_event
from sar_viz.app.edit.saving import ScenarioFiles
from sar_viz.app.edit.widgets import EditStatus, EditWidgets, default_props
from sar_viz.config import Scenario
from sar_viz.record import Command, MissionView
from sar_viz.scenario import ScenarioError


class Editor:
    """What the tick thread does with the Edit folder's commands, and what it shows of them.

    Args:
        server: The viser server.
        enqueue: Puts a command on the app's queue (callbacks only do this).
        scenario, seed: The running scenario (what editing starts from).
        save_dir: Folder `Save scenario` may write into (None: only downloads).
    """

    def __init__(self, server: viser.ViserServer, enqueue: Callable[[Any], None],
                 scenario: Scenario, seed: int, save_dir: Path | None = None) -> None:
        self.server = server
        self._enqueue = enqueue
        self.state = EditState(scenario, seed)
        self.active = False
        """Edit mode is on (the app keeps the mission paused)."""
        self.place: str = PLACE_KINDS[0]
        self.props = default_props(scenario)
        self.selected: str | None = None
        self.status = EditStatus()
        self.mission: MissionView | None = None
        self.apply_command: Callable[[Command], None] | None = None
        """Where live environment edits go (the app sets its recorded command path)."""
        self._clicks_on = False
        self._renamed: dict[str, str] = {}
        """Keys of items that got a new one in the middle of a drag (a drawn belief point)."""
        self._sender = CommandSender(enqueue)
        self.picker = Picker()
        self.live = LiveWind()
        self.files = ScenarioFiles(server, save_dir)
        self.drawing = EditDrawing(server, self.picker.height_at, self._sender.send)
        self.widgets = EditWidgets(server.gui, self._sender, scenario, self.place, self.props,
                                   can_write=self.files.can_write,
                                   save_folder=self.files.folder_name)
        self._refresh_status()
        self.widgets.wire()

    # -- viser's threads: only enqueue ----------------------------------------------------------

    def on_click(self, event: Any) -> None:
        """viser's scene click callback (also what tests call with a ray)."""
        click = click_from_event(event)
        if click is not None:
            self._sender.send(click)

    def upload_refused(self, reason: str) -> None:
        """The guard's listener (viser's event loop): only enqueue."""
        self._enqueue(UploadRefused(reason))

    # -- the tick thread ------------------------------------------------------------------------

    def bind(self, mission: MissionView, seed: int) -> None:
        """A mission was (re)installed: live zones start over; the edit state follows a new
        scenario (after a Reset with the same one, pending edits stay)."""
        self.mission = mission
        self.picker.bind(mission)
        self.live.bind(mission)
        self.drawing.terrain_changed()
        if mission.scenario is not self.state.base:  # another scenario: load, apply, open
            self.state = EditState(mission.scenario, seed)
            self.selected = None
            formula = self.widgets.show_scenario(mission.scenario)
            self.props = replace(self.props, formula=formula)
        else:  # a Reset: drawn subjects and belief points follow its seed
            self.state.seed = seed
        self._redraw()

    def handle(self, command: EditCommand) -> Scenario | None:
        """Apply one Edit command; a scenario to start the mission on, or None."""
        try:
            return self._handle(command)
        except (EditError, ScenarioError) as exc:
            self._problem(command, str(exc))
            return None
        finally:
            self._refresh_status()

    def _handle(self, command: EditCommand) -> Scenario | None:
        if isinstance(command, SetEditMode):
            self.active = command.on
            if not command.on:
                self.selected = None
            self._sync_clicks()
            self._redraw()
        elif isinstance(command, SetLiveWind):
            self.live.on = command.on
            self._sync_clicks()
            self.widgets.show_place(self.place, self.live.on)
        elif isinstance(command, EditProps):
            self._set_props(command)
        elif isinstance(command, EditClick):
            self._click(command)
        elif isinstance(command, MoveItem):
            self._move(command)
        elif isinstance(command, PositionTyped):
            self._typed(command)
        elif isinstance(command, DeleteSelected):
            if self.active and self.selected is not None:
                self.state.delete(self.selected)
                self.selected = None
                self._note(command, "deleted")
                self._redraw()
        elif isinstance(command, ApplyEdits):
            if not self.state.changed:
                self._note(command, "nothing to apply: no edits")
                return None
            return validated(self.state.to_scenario())
        elif isinstance(command, DiscardEdits):
            self.state = EditState(self.state.base, self.state.seed)
            self.selected = None
            self._note(command, "edits discarded")
            self._redraw()
        elif isinstance(command, SaveScenario):
            self._note(command, self.files.save(command, self.state.to_scenario()))
        elif isinstance(command, OpenScenario):
            return self.files.read_upload(command)
        elif isinstance(command, UploadRefused):
            self.status.problem = self.files.refusal(command.reason)
        return None

    # -- what the commands do ------------------------------------------------------------------

    def _set_props(self, command: EditProps) -> None:
        place = command.place if command.place in PLACE_KINDS else self.place
        self.place = place
        self.props = command.props
        self.widgets.show_place(place, self.live.on)
        if self.active and self.selected is not None:
            item = self.state.item(self.selected)
            if item is not None and item.kind == place and not item.drawn:
                self.state.set_props(self.selected, command.props)
                self._redraw()

    def _click(self, command: EditClick) -> None:
        """Editing: select the item clicked on, or place one where the click meets the
        terrain. Live wind (not editing): drop or lift a wind zone there."""
        if not (self.active or self.live.on):
            return
        self.picker.check_ray(command)
        if self.active:
            picked = self.picker.item_under(self.state, command)
            if picked is not None:
                self._select(picked)
                return
        xy = self.picker.terrain_hit(command)
        if self.active:
            key = self.state.place(self.place, xy, self.props)
            self._note(command, f"placed {self.place} at ({xy[0]:.1f}, {xy[1]:.1f})")
            self._select(key)
        else:
            self._live_wind_click(command, xy)

    def _live_wind_click(self, command: EditClick, xy: tuple[float, float]) -> None:
        """Through `Mission.apply`, the command path the Wind checkbox takes (validated there)."""
        assert self.mission is not None
        # the app's own command path (it logs the command for a recording), else the mission's
        apply = self.apply_command or getattr(self.mission, "apply", None)
        if apply is None:
            raise EditError("this mission takes no commands")
        self._note(command, self.live.click(xy, self.props.wind_radius_m, apply))
        self.drawing.draw_live(self.live.zones)

    def _move(self, command: MoveItem) -> None:
        key = self._renamed.get(command.key, command.key)
        if not self.active or key != self.selected:
            return
        self.state.move(key, command.xy)
        if key.startswith("drawn-belief:"):
            # The drawn points became explicit ones: the moved one has a new key, which the
            # rest of this drag (sent under the old one) and its gizmo and frame follow.
            new = list(self.state.belief_points)[int(key.split(":")[1])]
            self._renamed[key] = new
            self.selected = new
            self.drawing.rekey(command.key, new)
            key = new
        if command.final:
            self._renamed.clear()
            moved = self.state.item(key)
            if moved is not None:
                self.widgets.show_position(moved.xy)
            self._redraw()
        else:
            self.drawing.move_frame(key, command.xy)
            self._refresh_status()

    def _typed(self, command: PositionTyped) -> None:
        """The x / y fields: place a new item, or move the selected one, exactly there. What a
        click or a drag may leave for `Apply edits` to report, a typed position may not: it is
        refused, with the loader's own message and nothing changed, when it would give the
        edits a problem they did not have (an earlier problem, still there, does not block
        it: the status line goes on showing that one)."""
        if not self.active:
            raise EditError("x, y: check `Edit mode` first")
        before = self.state.copy()
        had = loader_problem(before.to_scenario())
        if command.place_new:
            key = self.state.place(self.place, command.xy, self.props)  # EditError: no point
            done = f"placed {self.place}"
        else:
            item = self.state.item(self.selected) if self.selected is not None else None
            if item is None:
                raise EditError("x, y: nothing selected to move (click an item, or use "
                                "`Place at x, y`)")
            key, label = item.key, item.label
            self.state.move(key, command.xy)
            if key.startswith("drawn-belief:"):  # the drawn points became explicit ones
                key = list(self.state.belief_points)[int(key.split(":")[1])]
            done = f"moved {label}"
        problem = loader_problem(self.state.to_scenario())
        if problem is not None and problem != had:
            self.state = before
            raise EditError(f"not {done.split()[0]}: {problem}")
        x, y = (float(v) for v in command.xy)
        self._note(command, f"{done} at ({x:.2f}, {y:.2f})")
        self._select(key)

    def _select(self, key: str) -> None:
        self.selected = key
        item = self.state.item(key)
        if item is not None:
            self.props = self.state.props_of(key, self.props)
            self.place = item.kind
            self.widgets.show(self.place, self.props, self.live.on)
            self.widgets.show_position(item.xy)
        self._redraw()

    def _sync_clicks(self) -> None:
        """Scene clicks are listened to only while they do something (editing, live wind)."""
        want = self.active or self.live.on
        if want and not self._clicks_on:
            self.server.scene.on_click()(self.on_click)
        elif not want and self._clicks_on:
            self.server.scene.remove_click_callback(self.on_click)
        self._clicks_on = want

    def _redraw(self) -> None:
        self.drawing.redraw(self.state, self.selected, self.active, self.live.zones)
        self._refresh_status()

    def node_names(self) -> list[str]:
        """The `/edit/` scene nodes now drawn."""
        return self.drawing.node_names()

    # -- reports from the app ------------------------------------------------------------------

    def applied(self, command: EditCommand, label: str) -> None:
        """The app started the mission on the scenario `handle` returned."""
        who = getattr(command, "client_id", -1)
        what = "opened" if isinstance(command, OpenScenario) else "applied"
        self.status.last_applied = (f"`{label}` {what} by client {who} at "
                                    f"{time.strftime('%H:%M:%S')}")
        self.status.problem = ""
        self.active = False
        self.selected = None
        self.widgets.leave_edit_mode()
        self._sync_clicks()
        self._redraw()  # the "(edit)" items are the mission's own now: no second team drawn

    def failed(self, command: EditCommand, message: str) -> None:
        self._problem(command, message)
        self._refresh_status()

    def _problem(self, command: EditCommand, message: str) -> None:
        self.status.problem = message
        self._tell(command, "Edit: not done", message, "red")

    def _note(self, command: EditCommand, message: str) -> None:
        who = getattr(command, "client_id", -1)
        self.status.note = f"{message} (client {who}, {time.strftime('%H:%M:%S')})"
        self.status.problem = ""

    def _tell(self, command: EditCommand, title: str, message: str,
              color: Literal["red", "yellow"]) -> None:
        client = self.server.get_clients().get(getattr(command, "client_id", -1))
        if client is not None:
            client.add_notification(title, message[:300], auto_close_seconds=6.0, color=color)

    def _refresh_status(self) -> None:
        selected = self.state.item(self.selected) if self.selected is not None else None
        self.widgets.show_status(self.status, self.active, len(self.state.changed_parts()),
                                 len(self.live.zones), selected, legend(self.state.base))


__all__ = ["Editor"]
