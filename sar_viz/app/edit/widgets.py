"""The Edit folder's widgets: what they are, what their callbacks send, what they show.

Callbacks run on viser's threads: they only read their widgets and send an edit command
(`commands.CommandSender`). The tick thread sets the widgets (`show`, `show_status`) inside
the sender's `programmatic()`, so showing a value never echoes back as a command.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from sar_viz.app.commands import (
    ApplyEdits,
    CommandSender,
    DeleteSelected,
    DiscardEdits,
    EditCommand,
    EditProps,
    OpenScenario,
    PlaceProps,
    PositionTyped,
    SaveScenario,
    SetEditMode,
    SetLiveWind,
)
from sar_viz.app.edit.editing import MAX_UPLOAD_BYTES, PLACE_KINDS, ItemView
from sar_viz.app.edit.live import LIVE_WIND_NOTE
from sar_viz.app.edit.saving import default_file_name
from sar_viz.app.widgets import set_value
from sar_viz.config import ROBOT_KINDS, Scenario


@dataclass
class EditStatus:
    """What the folder's status line reports besides the edit state itself."""

    last_applied: str = ""
    """Which scenario was last applied or opened, by whom, when."""
    problem: str = ""
    """Why the last edit was not done (empty: it was)."""
    note: str = ""
    """What the last edit did."""


def default_props(scenario: Scenario) -> PlaceProps:
    """What a click places before anyone sets a widget: the next free ids, the first formula."""
    formulas = list(scenario.formulas)
    return PlaceProps(subject_id="", formula=formulas[0] if formulas else "", robot_id="")


def _client(event: Any) -> int:
    return int(event.client_id) if event.client_id is not None else -1


class EditWidgets:
    """The Edit folder (built in the GUI's current container).

    Args:
        gui: The server's GUI.
        sender: Sends the commands the callbacks build (and keeps the programmatic ones quiet).
        scenario: The running scenario (its formulas and name).
        place, props: What the widgets show first.
        can_write: `Save scenario` may write on the server (else those checkboxes are off).
        save_folder: The server's save folder as browsers are told of it (`scenarios/`).
    """

    def __init__(self, gui: viser.GuiApi, sender: CommandSender, scenario: Scenario,
                 place: str, props: PlaceProps, can_write: bool,
                 save_folder: str = "") -> None:
        self._sender = sender
        p = props
        with gui.add_folder("Edit", expand_by_default=False):
            self.mode = gui.add_checkbox(
                "Edit mode", False, hint="Plan the mission on the terrain: the mission pauses; "
                "a click places what `Place` says, or selects an item (drag its gizmo)")
            self.place = gui.add_dropdown("Place", PLACE_KINDS, initial_value=place)
            self.subject_id = gui.add_text("Subject id", p.subject_id,
                                           hint="Empty or taken: the next free S<n>")
            self.formula = gui.add_dropdown("Formula", list(scenario.formulas) or [""],
                                            initial_value=p.formula or None)
            self.confidence = gui.add_number("Belief radius [m]", p.confidence_m, min=0.1,
                                             max=100.0, step=0.1)
            self.wind_radius = gui.add_number("Wind radius [m]", p.wind_radius_m, min=0.1,
                                              max=100.0, step=0.1)
            self.robot_id = gui.add_text("Robot id", p.robot_id,
                                         hint="Empty or taken: the next free biped_<n> / "
                                              "quad_<n>")
            self.robot_kind = gui.add_dropdown("Robot kind", ROBOT_KINDS,
                                               initial_value=p.robot_kind)
            self.heading = gui.add_number("Heading [deg]", p.heading_deg, min=-180.0,
                                          max=180.0, step=5.0)
            self.x = gui.add_number("x [m]", 0.0, step=0.01,
                                    hint="Where `Place at x, y` places and `Move selected to "
                                         "x, y` moves (shows the selected item's x)")
            self.y = gui.add_number("y [m]", 0.0, step=0.01,
                                    hint="Where `Place at x, y` places and `Move selected to "
                                         "x, y` moves (shows the selected item's y)")
            self.place_at = gui.add_button(
                "Place at x, y", icon=viser.Icon.MAP_PIN,
                hint="Place what `Place` says exactly there (refused, with the loader's "
                     "message, where a file could not say it)")
            self.move_to = gui.add_button(
                "Move selected to x, y", icon=viser.Icon.ARROWS_MOVE, disabled=True,
                hint="Move the selected item exactly there (refused, with the loader's "
                     "message, where a file could not say it)")
            self.selected = gui.add_markdown("*Nothing selected*")
            self.delete = gui.add_button("Delete selected", icon=viser.Icon.TRASH,
                                         disabled=True)
            self.apply = gui.add_button("Apply edits", icon=viser.Icon.CHECK)
            self.discard = gui.add_button("Discard edits", icon=viser.Icon.X)
            self.status = gui.add_markdown("")
            self.keep_out = gui.add_markdown("")
            self.live = gui.add_checkbox("Live wind", False, hint=LIVE_WIND_NOTE)
            self.save = gui.add_button("Save scenario", icon=viser.Icon.DOWNLOAD,
                                       hint="Download the edited scenario as TOML")
            self.file_name = gui.add_text("File name", default_file_name(scenario))
            self.write = gui.add_checkbox(
                "Also write on the server", False, disabled=not can_write,
                hint=f"Write the file into the server's save folder {save_folder} too"
                if can_write else "This server writes no files")
            self.overwrite = gui.add_checkbox("Overwrite an existing file", False,
                                              disabled=not can_write)
            self.open = gui.add_upload_button(
                "Open scenario", icon=viser.Icon.UPLOAD, mime_type=".toml",
                hint=f"Run a scenario file from this computer (at most "
                     f"{MAX_UPLOAD_BYTES // 1024} KiB)")
        self.show_place(place, live_wind=False)

    # -- viser's threads: read the widgets, send a command ------------------------------------

    def _send(self, command: EditCommand | Callable[[], EditCommand]) -> None:
        self._sender.send(command)

    def read_props(self) -> PlaceProps:
        """The properties the widgets say (a number widget left non-finite: its default)."""
        def number(widget: Any, default: float) -> float:
            v = widget.value
            return float(v) if isinstance(v, int | float) and math.isfinite(v) else default

        return PlaceProps(
            subject_id=str(self.subject_id.value), formula=str(self.formula.value),
            confidence_m=number(self.confidence, 1.5),
            wind_radius_m=number(self.wind_radius, 2.0),
            robot_id=str(self.robot_id.value), robot_kind=str(self.robot_kind.value),
            heading_deg=number(self.heading, 0.0))

    @staticmethod
    def read_number(widget: Any) -> float:
        """A number field's value (NaN when it holds none: the editor refuses it)."""
        v = widget.value
        return float(v) if isinstance(v, int | float) else math.nan

    def typed(self, event: Any, *, place_new: bool) -> PositionTyped:
        """The x / y fields' position, to place a new item at or move the selected one to."""
        return PositionTyped(_client(event), (self.read_number(self.x),
                                              self.read_number(self.y)), place_new)

    def wire(self) -> None:
        """Give every widget its callback (each builds its command from the widgets' values)."""
        self.mode.on_update(lambda e: self._send(
            lambda: SetEditMode(_client(e), bool(self.mode.value))))
        self.live.on_update(lambda e: self._send(
            lambda: SetLiveWind(_client(e), bool(self.live.value))))
        for w in (self.place, self.subject_id, self.formula, self.confidence,
                  self.wind_radius, self.robot_id, self.robot_kind, self.heading):
            w.on_update(lambda e: self._send(lambda: EditProps(
                _client(e), str(self.place.value), self.read_props())))
        self.place_at.on_click(lambda e: self._send(lambda: self.typed(e, place_new=True)))
        self.move_to.on_click(lambda e: self._send(lambda: self.typed(e, place_new=False)))
        self.delete.on_click(lambda e: self._send(lambda: DeleteSelected(_client(e))))
        self.apply.on_click(lambda e: self._send(lambda: ApplyEdits(_client(e))))
        self.discard.on_click(lambda e: self._send(lambda: DiscardEdits(_client(e))))
        self.save.on_click(lambda e: self._send(lambda: SaveScenario(
            _client(e), str(self.file_name.value), bool(self.write.value),
            bool(self.overwrite.value))))
        self.open.on_upload(lambda e: self._send(lambda: OpenScenario(
            _client(e), str(self.open.value.name), bytes(self.open.value.content))))

    # -- the tick thread: show values (quietly) ---------------------------------------------

    def show(self, place: str, props: PlaceProps, live_wind: bool) -> None:
        """Show `place` and `props` (the selected item's), and only the widgets of its kind."""
        p = props
        with self._sender.programmatic():
            set_value(self.place, place)
            set_value(self.subject_id, p.subject_id)
            if p.formula in self.formula.options:
                set_value(self.formula, p.formula)
            set_value(self.confidence, p.confidence_m)
            set_value(self.wind_radius, p.wind_radius_m)
            set_value(self.robot_id, p.robot_id)
            set_value(self.robot_kind, p.robot_kind)
            set_value(self.heading, float(np.clip(round(p.heading_deg, 3), -180.0, 180.0)))
        self.show_place(place, live_wind)

    def show_position(self, xy: tuple[float, float]) -> None:
        """The x / y fields show `xy` (the selected item's position)."""
        with self._sender.programmatic():
            set_value(self.x, round(float(xy[0]), 3))
            set_value(self.y, round(float(xy[1]), 3))

    def show_place(self, place: str, live_wind: bool) -> None:
        """Only the property widgets of what `place` places (and the wind radius while
        live wind drops zones)."""
        with self._sender.programmatic():
            self.subject_id.visible = self.formula.visible = place == "subject"
            self.confidence.visible = place == "belief point"
            self.wind_radius.visible = place == "wind zone" or live_wind
            for w in (self.robot_id, self.robot_kind, self.heading):
                w.visible = place == "robot start"

    def show_scenario(self, scenario: Scenario) -> str:
        """Another scenario is being edited: its formulas and file name. Returns the formula
        now shown."""
        options = list(scenario.formulas) or [""]
        with self._sender.programmatic():
            self.formula.options = options
            if self.formula.value not in options:
                set_value(self.formula, options[0])
            set_value(self.file_name, default_file_name(scenario))
        return str(self.formula.value)

    def leave_edit_mode(self) -> None:
        """`Edit mode` cleared by the app (the edits were applied)."""
        with self._sender.programmatic():
            set_value(self.mode, False)

    def show_status(self, status: EditStatus, active: bool, n_changes: int, n_live_zones: int,
                    selected: ItemView | None, keep_out: str = "") -> None:
        """The status line, the selected item's line (and whether it can be deleted or
        moved) and, while editing, what the keep-out discs mean (`keep_out`)."""
        s = "s" if n_changes != 1 else ""
        lines = []
        if active:
            lines.append(f"**Editing** - the mission is paused. {n_changes} change{s} "
                         "not applied yet.")
        elif n_changes:
            lines.append(f"{n_changes} change{s} not applied (check `Edit mode` to see them).")
        else:
            lines.append("Not editing.")
        if n_live_zones:
            lines.append(f"{n_live_zones} wind zone(s) dropped into this mission.")
        if status.last_applied:
            lines.append(f"Last applied: {status.last_applied}.")
        if status.note:
            lines.append(f"Last edit: {_escape(status.note)}.")
        if status.problem:
            lines.append(f"**Problem:** {_escape(status.problem)}")
        self.status.content = "\n\n".join(lines)
        legend = _escape(keep_out) if active else ""
        if self.keep_out.content != legend:
            self.keep_out.content = legend
        self.move_to.disabled = selected is None
        if selected is not None:
            self.selected.content = (f"**Selected:** {selected.kind} `{_escape(selected.label)}`"
                                     f" at ({selected.xy[0]:.2f}, {selected.xy[1]:.2f}) m")
            self.delete.disabled = selected.key == "rescue"
        else:
            self.selected.content = "*Nothing selected*"
            self.delete.disabled = True


def _escape(text: str) -> str:
    """Text shown in markdown: no HTML, no code spans (a name typed in a browser)."""
    return text.replace("<", "&lt;").replace(">", "&gt;").replace("`", "'")
