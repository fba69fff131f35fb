"""The Edit folder and the planned items in the scene; the state is `editing.py`'s.

Callbacks (viser's threads) only read their widgets and enqueue a `commands.EditCommand`; the
tick thread calls `Editor.handle`, which changes the one server-side `EditState` and redraws
it for every browser. `handle` returns a validated scenario when the app must start a mission
on it (`Apply edits`, `Open scenario`); the app reports back with `applied` / `failed`.

Drawn under `/edit/`: `/edit/items/<key>` (a frame on the terrain estimate at each item, with
its symbol: subjects as violet spheres where they hide, belief points as orange circles of their
confidence radius, wind zones as blue discs, robots as their meshes at their start poses, R as
a ring and pole), `/edit/selected` (a yellow ring), `/edit/gizmo` (the transform controls that
drag the selected item) and `/edit/live/wind_<k>` (wind zones dropped into the running mission).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import viser
import viser.transforms as vtf

from sar_viz.app.commands import CommandSender
from sar_viz.app.edit.editing import (
    EDITED_SOURCE,
    MAX_UPLOAD_BYTES,
    PLACE_KINDS,
    ApplyEdits,
    DeleteSelected,
    DiscardEdits,
    EditClick,
    EditCommand,
    EditError,
    EditProps,
    EditState,
    ItemView,
    MoveItem,
    OpenScenario,
    PlaceProps,
    SaveScenario,
    SetEditMode,
    SetLiveWind,
    UploadRefused,
    ray_hit_heightfield,
    save_name_problem,
    scenario_from_upload,
    validated,
)
from sar_viz.app.scene.meshes import mesh_for
from sar_viz.app.scene.scene import circle_segments
from sar_viz.app.widgets import set_value
from sar_viz.config import ROBOT_KINDS, Scenario, WindZoneConfig
from sar_viz.grids import bilinear
from sar_viz.kinds import profile
from sar_viz.record import AddWindZone, Command, MissionView, RemoveWindZone
from sar_viz.scenario import ScenarioError, scenario_to_toml

SUBJECT_RGB = (190, 75, 230)
DRAWN_SUBJECT_RGB = (215, 160, 240)
BELIEF_RGB = (255, 150, 40)
WIND_RGB = (90, 170, 255)
LIVE_WIND_RGB = (40, 110, 230)
ROBOT_RGB = (230, 230, 235)
RESCUE_RGB = (120, 230, 150)
SELECTED_RGB = (255, 212, 59)
LIVE_WIND_NOTE = "Live wind: a click drops a wind zone of this radius into the running " \
                 "mission (clicking inside one you dropped lifts it)"


@dataclass
class _Status:
    last_applied: str = ""
    problem: str = ""
    note: str = ""


def _disc_mesh(radius_m: float, n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """A flat disc as a triangle fan: vertices (n + 1, 3), faces (n, 3)."""
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ring = np.stack([radius_m * np.cos(a), radius_m * np.sin(a), np.zeros(n)], 1)
    verts = np.vstack([[0.0, 0.0, 0.0], ring]).astype(np.float32)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)], dtype=np.uint32)
    return verts, faces


def _node(key: str) -> str:
    return key.replace(":", "_")


class Editor:
    """The Edit folder, the drawing of the edit state, and what the tick thread does with the
    folder's commands.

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
        self.save_dir = save_dir
        self.state = EditState(scenario, seed)
        self.active = False
        """Edit mode is on (the app keeps the mission paused)."""
        self.live_wind = False
        self.place: str = PLACE_KINDS[0]
        self.props = self._default_props(scenario)
        self.selected: str | None = None
        self.status = _Status()
        self.mission: MissionView | None = None
        self.apply_command: Callable[[Command], None] | None = None
        """Where live environment edits go (the app sets its recorded command path)."""
        self.live_zones: list[WindZoneConfig] = []
        """Wind zones dropped into the running mission, in the order `World.wind_zones` has
        them after the scenario's own (indices of `RemoveWindZone` follow from it)."""
        self._n_scenario_zones = 0
        self._item_nodes: dict[str, list[Any]] = {}
        self._item_frames: dict[str, Any] = {}
        self._live_nodes: list[Any] = []
        self._selected_ring: Any = None
        self._gizmo: Any = None
        self._gizmo_key: str | None = None
        self._clicks_on = False
        self._renamed: dict[str, str] = {}
        """Keys of items that got a new one in the middle of a drag (a drawn belief point)."""
        self._sender = CommandSender(enqueue)
        self._build_gui(scenario)

    # -- widgets --------------------------------------------------------------------------------

    @staticmethod
    def _default_props(scenario: Scenario) -> PlaceProps:
        formulas = list(scenario.formulas)
        return PlaceProps(subject_id="", formula=formulas[0] if formulas else "", robot_id="")

    def _build_gui(self, scenario: Scenario) -> None:
        gui = self.server.gui
        p = self.props
        with gui.add_folder("Edit", expand_by_default=False):
            self.w_mode = gui.add_checkbox(
                "Edit mode", False, hint="Plan the mission on the terrain: the mission pauses; "
                "a click places what `Place` says, or selects an item (drag its gizmo)")
            self.w_place = gui.add_dropdown("Place", PLACE_KINDS, initial_value=self.place)
            self.w_subject_id = gui.add_text("Subject id", p.subject_id,
                                             hint="Empty or taken: the next free S<n>")
            self.w_formula = gui.add_dropdown("Formula", list(scenario.formulas) or [""],
                                              initial_value=p.formula or None)
            self.w_confidence = gui.add_number("Belief radius [m]", p.confidence_m, min=0.1,
                                               max=100.0, step=0.1)
            self.w_wind_radius = gui.add_number("Wind radius [m]", p.wind_radius_m, min=0.1,
                                                max=100.0, step=0.1)
            self.w_robot_id = gui.add_text("Robot id", p.robot_id,
                                           hint="Empty or taken: the next free biped_<n> / "
                                                "quad_<n>")
            self.w_robot_kind = gui.add_dropdown("Robot kind", ROBOT_KINDS,
                                                 initial_value=p.robot_kind)
            self.w_heading = gui.add_number("Heading [deg]", p.heading_deg, min=-180.0,
                                            max=180.0, step=5.0)
            self.w_selected = gui.add_markdown("*Nothing selected*")
            self.w_delete = gui.add_button("Delete selected", icon=viser.Icon.TRASH,
                                           disabled=True)
            self.w_apply = gui.add_button("Apply edits", icon=viser.Icon.CHECK)
            self.w_discard = gui.add_button("Discard edits", icon=viser.Icon.X)
            self.w_status = gui.add_markdown("")
            self.w_live = gui.add_checkbox("Live wind", False, hint=LIVE_WIND_NOTE)
            self.w_save = gui.add_button("Save scenario", icon=viser.Icon.DOWNLOAD,
                                         hint="Download the edited scenario as TOML")
            self.w_file = gui.add_text("File name", f"{scenario.name}_edited.toml")
            can_write = self.save_dir is not None
            self.w_write = gui.add_checkbox(
                "Also write on the server", False, disabled=not can_write,
                hint="Write the file into the server's working directory too" if can_write
                else "This server writes no files")
            self.w_overwrite = gui.add_checkbox("Overwrite an existing file", False,
                                                disabled=not can_write)
            self.w_open = gui.add_upload_button(
                "Open scenario", icon=viser.Icon.UPLOAD, mime_type=".toml",
                hint=f"Run a scenario file from this computer (at most "
                     f"{MAX_UPLOAD_BYTES // 1024} KiB)")
        self._show_place_widgets()
        self._refresh_status()
        self._wire()

    def _send(self, command: EditCommand | Callable[[], EditCommand]) -> None:
        self._sender.send(command)

    def _programmatic(self) -> contextlib.AbstractContextManager[None]:
        return self._sender.programmatic()

    def _widget_props(self) -> PlaceProps:
        def number(widget: Any, default: float) -> float:
            v = widget.value
            return float(v) if isinstance(v, int | float) and math.isfinite(v) else default

        return PlaceProps(
            subject_id=str(self.w_subject_id.value), formula=str(self.w_formula.value),
            confidence_m=number(self.w_confidence, 1.5),
            wind_radius_m=number(self.w_wind_radius, 2.0),
            robot_id=str(self.w_robot_id.value), robot_kind=str(self.w_robot_kind.value),
            heading_deg=number(self.w_heading, 0.0))

    def _wire(self) -> None:
        def cid(event: Any) -> int:
            return int(event.client_id) if event.client_id is not None else -1

        self.w_mode.on_update(lambda e: self._send(
            lambda: SetEditMode(cid(e), bool(self.w_mode.value))))
        self.w_live.on_update(lambda e: self._send(
            lambda: SetLiveWind(cid(e), bool(self.w_live.value))))
        for w in (self.w_place, self.w_subject_id, self.w_formula, self.w_confidence,
                  self.w_wind_radius, self.w_robot_id, self.w_robot_kind, self.w_heading):
            w.on_update(lambda e: self._send(lambda: EditProps(cid(e), str(self.w_place.value),
                                                       self._widget_props())))
        self.w_delete.on_click(lambda e: self._send(lambda: DeleteSelected(cid(e))))
        self.w_apply.on_click(lambda e: self._send(lambda: ApplyEdits(cid(e))))
        self.w_discard.on_click(lambda e: self._send(lambda: DiscardEdits(cid(e))))
        self.w_save.on_click(lambda e: self._send(lambda: SaveScenario(
            cid(e), str(self.w_file.value), bool(self.w_write.value),
            bool(self.w_overwrite.value))))
        self.w_open.on_upload(lambda e: self._send(lambda: OpenScenario(
            cid(e), str(self.w_open.value.name), bytes(self.w_open.value.content))))

    def on_click(self, event: Any) -> None:
        """viser's scene click callback (also what tests call with a ray)."""
        try:
            origin = tuple(float(v) for v in event.ray_origin)
            direction = tuple(float(v) for v in event.ray_direction)
        except (TypeError, ValueError):
            return
        if len(origin) == 3 and len(direction) == 3:
            self._send(EditClick(int(event.client_id), (origin[0], origin[1], origin[2]),
                                 (direction[0], direction[1], direction[2])))

    def upload_refused(self, reason: str) -> None:
        """The guard's listener (viser's event loop): only enqueue."""
        self._enqueue(UploadRefused(reason))

    # -- the tick thread ------------------------------------------------------------------------

    def bind(self, mission: MissionView, seed: int) -> None:
        """A mission was (re)installed: live zones start over; the edit state follows a new
        scenario (after a Reset with the same one, pending edits stay)."""
        self.mission = mission
        self._n_scenario_zones = len(mission.scenario.environment.wind_zones)
        self.live_zones = []
        if mission.scenario is not self.state.base:  # another scenario: load, apply, open
            self.state = EditState(mission.scenario, seed)
            self.selected = None
            self._rebind_formulas(mission.scenario)
        else:  # a Reset: drawn subjects and belief points follow its seed
            self.state.seed = seed
        self._redraw()

    def _rebind_formulas(self, scenario: Scenario) -> None:
        options = list(scenario.formulas) or [""]
        with self._programmatic():
            self.w_formula.options = options
            if self.w_formula.value not in options:
                set_value(self.w_formula, options[0])
            set_value(self.w_file, f"{scenario.name}_edited.toml")
        self.props = replace(self.props, formula=str(self.w_formula.value))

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
            self.live_wind = command.on
            self._sync_clicks()
            self._show_place_widgets()
        elif isinstance(command, EditProps):
            self._set_props(command)
        elif isinstance(command, EditClick):
            return self._click(command)
        elif isinstance(command, MoveItem):
            self._move(command)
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
            self._save(command)
        elif isinstance(command, OpenScenario):
            return scenario_from_upload(command.filename, command.content)
        elif isinstance(command, UploadRefused):
            reason = command.reason
            if "size_bytes" in reason or "part_count" in reason or "wrong size" in reason:
                reason = f"expected a file of at most {MAX_UPLOAD_BYTES // 1024} KiB"
            self.status.problem = f"Open scenario: {reason}"
        return None

    # -- what the commands do ------------------------------------------------------------------

    def _set_props(self, command: EditProps) -> None:
        place = command.place if command.place in PLACE_KINDS else self.place
        self.place = place
        self.props = command.props
        self._show_place_widgets()
        if self.active and self.selected is not None:
            item = self.state.item(self.selected)
            if item is not None and item.kind == place and not item.drawn:
                self.state.set_props(self.selected, command.props)
                self._redraw()

    def _terrain(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        if self.mission is None:
            return None
        grid = self.mission.terrain_grid()
        return grid.xs, grid.ys, grid.layers["mean"]

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """Terrain estimate (GP mean) at xy (M, 2): where items stand and clicks land."""
        terrain = self._terrain()
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if terrain is None:
            return np.zeros(len(xy))
        return bilinear(*terrain, xy)

    @property
    def map_scale_m(self) -> float:
        return float(max(self.state.base.map.size_m))

    def _marker(self, size_on_20_m_map: float) -> float:
        return size_on_20_m_map * max(1.0, self.map_scale_m / 20.0)

    def _click(self, command: EditClick) -> Scenario | None:
        if not (self.active or self.live_wind):
            return None
        ray = np.array([*command.origin, *command.direction], dtype=np.float64)
        if not (np.all(np.isfinite(ray)) and np.all(np.abs(ray) <= 1e15)
                and np.any(ray[3:] != 0.0)):
            raise EditError("the click's ray is not a ray (non-finite, huge or zero)")
        terrain = self._terrain()
        if self.active:
            picked = self.state.pick(command.origin, command.direction, self.height_at,
                                     self.map_scale_m)
            if picked is not None:
                self._select(picked)
                return None
        hit = None if terrain is None else ray_hit_heightfield(command.origin,
                                                               command.direction, *terrain)
        if hit is None:
            raise EditError("the click missed the terrain")
        xy = (float(hit[0]), float(hit[1]))
        if self.active:
            key = self.state.place(self.place, xy, self.props)
            self._note(command, f"placed {self.place} at ({xy[0]:.1f}, {xy[1]:.1f})")
            self._select(key)
        else:
            self._live_wind_click(command, xy)
        return None

    def _live_wind_click(self, command: EditClick, xy: tuple[float, float]) -> None:
        """Drop a wind zone into the running mission, or lift one dropped before: through
        `Mission.apply`, the command path the Wind checkbox takes (validated there)."""
        assert self.mission is not None
        # the app's own command path (it logs the command for a recording), else the mission's
        apply = self.apply_command or getattr(self.mission, "apply", None)
        if apply is None:
            raise EditError("this mission takes no commands")
        for k, zone in enumerate(self.live_zones):
            if math.dist(zone.center_m, xy) <= zone.radius_m:
                try:
                    apply(RemoveWindZone(self._n_scenario_zones + k))
                except ValueError as exc:
                    raise EditError(str(exc)) from None
                del self.live_zones[k]
                self._note(command, f"wind zone at ({zone.center_m[0]:.1f}, "
                                    f"{zone.center_m[1]:.1f}) lifted (from the next step)")
                self._draw_live()
                return
        radius = float(self.props.wind_radius_m)
        try:
            apply(AddWindZone(xy, radius))
        except ValueError as exc:
            raise EditError(str(exc)) from None
        self.live_zones.append(WindZoneConfig(xy, radius))
        self._note(command, f"wind zone of {radius:g} m dropped at ({xy[0]:.1f}, {xy[1]:.1f}) "
                            "(observed from the next step)")
        self._draw_live()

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
            self.selected = self._gizmo_key = key = new
            if command.key in self._item_frames:
                self._item_frames[new] = self._item_frames.pop(command.key)
        if command.final:
            self._renamed.clear()
            self._redraw()
        else:
            self._move_frame(key, command.xy)

    def _select(self, key: str) -> None:
        self.selected = key
        item = self.state.item(key)
        if item is not None:
            self.props = self.state.props_of(key, self.props)
            self.place = item.kind
            self._set_widgets()
        self._redraw()

    def _set_widgets(self) -> None:
        p = self.props
        with self._programmatic():
            set_value(self.w_place, self.place)
            set_value(self.w_subject_id, p.subject_id)
            if p.formula in self.w_formula.options:
                set_value(self.w_formula, p.formula)
            set_value(self.w_confidence, p.confidence_m)
            set_value(self.w_wind_radius, p.wind_radius_m)
            set_value(self.w_robot_id, p.robot_id)
            set_value(self.w_robot_kind, p.robot_kind)
            set_value(self.w_heading, float(np.clip(round(p.heading_deg, 3), -180.0, 180.0)))
        self._show_place_widgets()

    def _show_place_widgets(self) -> None:
        place = self.place
        with self._programmatic():
            self.w_subject_id.visible = self.w_formula.visible = place == "subject"
            self.w_confidence.visible = place == "belief point"
            self.w_wind_radius.visible = place == "wind zone" or self.live_wind
            for w in (self.w_robot_id, self.w_robot_kind, self.w_heading):
                w.visible = place == "robot start"

    def _save(self, command: SaveScenario) -> None:
        scenario = validated(self.state.to_scenario())
        text = scenario_to_toml(replace(scenario, source=EDITED_SOURCE))
        name = command.file_name.strip() or f"{scenario.name}_edited.toml"
        problem = save_name_problem(name)
        if problem is not None:
            raise EditError(f"Save scenario: {problem}")
        client = self.server.get_clients().get(command.client_id)
        if client is not None:
            client.send_file_download(name, text.encode("utf-8"), save_immediately=True)
        done = f"sent {name} to client {command.client_id}"
        if command.write_on_server:
            done += "; " + self._write(name, text, command.overwrite)
        self._note(command, done)

    def _write(self, name: str, text: str, overwrite: bool) -> str:
        from sar_viz.runs.report import write_text_in

        if self.save_dir is None:
            raise EditError("Save scenario: this server writes no files")
        path = self.save_dir / name
        if path.is_symlink():
            raise EditError(f"Save scenario: {name!r} is a symbolic link; not written")
        if path.exists() and not overwrite:
            raise EditError(f"Save scenario: {name!r} exists on the server; check `Overwrite "
                            "an existing file` to replace it")
        try:
            write_text_in(self.save_dir, name, text, overwrite=overwrite)
        except (OSError, ValueError) as exc:
            raise EditError(f"Save scenario: could not write {name!r} "
                            f"({type(exc).__name__}: {exc})") from None
        return f"wrote {name} in the server's working directory"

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
        with self._programmatic():
            set_value(self.w_mode, False)
        self._sync_clicks()
        self._refresh_status()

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
        n = sum(1 for _ in self._differences())
        lines = []
        if self.active:
            lines.append(f"**Editing** - the mission is paused. {n} change"
                         f"{'s' if n != 1 else ''} not applied yet.")
        elif n:
            lines.append(f"{n} change{'s' if n != 1 else ''} not applied (check `Edit mode` "
                         "to see them).")
        else:
            lines.append("Not editing.")
        if self.live_zones:
            lines.append(f"{len(self.live_zones)} wind zone(s) dropped into this mission.")
        if self.status.last_applied:
            lines.append(f"Last applied: {self.status.last_applied}.")
        if self.status.note:
            lines.append(f"Last edit: {_escape(self.status.note)}.")
        if self.status.problem:
            lines.append(f"**Problem:** {_escape(self.status.problem)}")
        self.w_status.content = "\n\n".join(lines)
        if self.selected is not None and (item := self.state.item(self.selected)) is not None:
            self.w_selected.content = (f"**Selected:** {item.kind} `{_escape(item.label)}` at "
                                       f"({item.xy[0]:.2f}, {item.xy[1]:.2f}) m")
            self.w_delete.disabled = item.key == "rescue"
        else:
            self.w_selected.content = "*Nothing selected*"
            self.w_delete.disabled = True

    def _differences(self) -> Iterator[str]:
        base, now = self.state.base, self.state.to_scenario()
        for name in ("robots", "subjects"):
            if getattr(base, name) != getattr(now, name):
                yield name
        if base.belief != now.belief:
            yield "belief"
        if base.environment.wind_zones != now.environment.wind_zones:
            yield "wind"
        if base.map.rescue_xy_m != now.map.rescue_xy_m:
            yield "R"

    def _sync_clicks(self) -> None:
        """Scene clicks are listened to only while they do something (editing, live wind)."""
        want = self.active or self.live_wind
        if want and not self._clicks_on:
            self.server.scene.on_click()(self.on_click)
        elif not want and self._clicks_on:
            self.server.scene.remove_click_callback(self.on_click)
        self._clicks_on = want

    # -- drawing --------------------------------------------------------------------------------

    def _clear_items(self) -> None:
        for nodes in self._item_nodes.values():
            for node in reversed(nodes):  # children first
                node.remove()
        self._item_nodes.clear()
        self._item_frames.clear()
        if self._selected_ring is not None:
            self._selected_ring.remove()
            self._selected_ring = None

    def _redraw(self) -> None:
        with self.server.atomic():
            self._clear_items()
            if self.active:
                items = self.state.items()
                if items:
                    heights = self.height_at(np.array([i.xy for i in items]))
                    for item, h in zip(items, heights, strict=True):
                        self._draw_item(item, float(h))
            self._draw_gizmo()
            self._draw_live()
        self._refresh_status()

    def _draw_item(self, item: ItemView, ground_m: float) -> None:
        sc = self.server.scene
        base = f"/edit/items/{_node(item.key)}"
        frame = sc.add_frame(base, show_axes=False, position=(item.xy[0], item.xy[1], ground_m))
        nodes: list[Any] = [frame]
        m = self._marker
        if item.kind == "subject":
            rgb = DRAWN_SUBJECT_RGB if item.drawn else SUBJECT_RGB
            nodes.append(sc.add_icosphere(f"{base}/body", radius=m(0.3), color=rgb,
                                          position=(0.0, 0.0, m(0.3))))
        elif item.kind == "belief point":
            nodes.append(sc.add_line_segments(
                f"{base}/radius", self._draped(circle_segments(item.radius_m), item.xy,
                                               ground_m, 0.08), BELIEF_RGB, thickness=0.08))
            nodes.append(sc.add_icosphere(f"{base}/body", radius=m(0.12), color=BELIEF_RGB,
                                          position=(0.0, 0.0, 0.12)))
        elif item.kind == "wind zone":
            verts, faces = _disc_mesh(item.radius_m)
            verts = self._draped(verts, item.xy, ground_m, 0.06).astype(np.float32)
            nodes.append(sc.add_mesh_simple(f"{base}/disc", verts, faces, color=WIND_RGB,
                                            opacity=0.35, cast_shadow=False,
                                            receive_shadow=False))
            nodes.append(sc.add_line_segments(
                f"{base}/edge", self._draped(circle_segments(item.radius_m), item.xy, ground_m,
                                             0.07), WIND_RGB, thickness=0.06))
        elif item.kind == "robot start":
            b = self.state.base
            kind = profile(item.robot_kind)
            lift = kind.body_height_m(b)
            pose = sc.add_frame(f"{base}/pose", show_axes=False, position=(0.0, 0.0, lift),
                                wxyz=vtf.SO3.from_z_radians(item.heading_rad).wxyz)
            mesh = mesh_for(kind.mesh, b)
            nodes += [pose, sc.add_mesh_trimesh(f"{base}/pose/body", mesh)]
            heading = np.array([[[0.0, 0.0, 0.05], [m(0.9), 0.0, 0.05]]])
            nodes.append(sc.add_line_segments(f"{base}/pose/heading", heading, ROBOT_RGB,
                                              thickness=0.08, position=(0.0, 0.0, -lift)))
        else:  # R
            nodes.append(sc.add_line_segments(f"{base}/ring", circle_segments(m(1.0)),
                                              RESCUE_RGB, thickness=0.1,
                                              position=(0.0, 0.0, 0.06)))
            nodes.append(sc.add_line_segments(f"{base}/pole",
                                              np.array([[[0, 0, 0], [0, 0, 2.4]]]),
                                              RESCUE_RGB, thickness=0.08))
        nodes.append(sc.add_label(f"{base}/label", f"{item.label} (edit)",
                                  position=(0.0, 0.0, m(0.9)), anchor="bottom-center",
                                  font_screen_scale=0.8))
        self._item_nodes[item.key] = nodes
        self._item_frames[item.key] = frame
        if item.key == self.selected:
            self._selected_ring = sc.add_line_segments(
                "/edit/selected", circle_segments(max(m(0.75), item.radius_m + 0.2)),
                SELECTED_RGB, thickness=0.12, position=(item.xy[0], item.xy[1], ground_m + 0.1))

    def _draped(self, local: np.ndarray, xy: tuple[float, float], ground_m: float,
                lift_m: float) -> np.ndarray:
        """Points (..., 3) around an item at `xy` (whose frame stands at `ground_m`) laid on
        the terrain estimate `lift_m` above it: a disc or circle is not cut by a hill."""
        pts = np.array(local, dtype=np.float64)
        flat = pts.reshape(-1, 3)
        flat[:, 2] = self.height_at(flat[:, :2] + np.asarray(xy)) - ground_m + lift_m
        return flat.reshape(pts.shape)

    def _move_frame(self, key: str, xy: tuple[float, float]) -> None:
        frame = self._item_frames.get(key)
        z = float(self.height_at(np.array([xy]))[0])
        if frame is not None:
            frame.position = (xy[0], xy[1], z)
        if self._selected_ring is not None:
            self._selected_ring.position = (xy[0], xy[1], z + 0.1)
        self._refresh_status()

    def _draw_gizmo(self) -> None:
        key = self.selected if self.active else None
        item = self.state.item(key) if key is not None else None
        if item is None:
            if self._gizmo is not None:
                self._gizmo.remove()
                self._gizmo, self._gizmo_key = None, None
            return
        z = float(self.height_at(np.array([item.xy]))[0]) + 0.3
        if self._gizmo is not None and self._gizmo_key == key:
            return  # the one being dragged: leave it where the browser holds it
        if self._gizmo is not None:
            self._gizmo.remove()
        gizmo = self.server.scene.add_transform_controls(
            "/edit/gizmo", scale=self._marker(1.5), active_axes=(True, True, False),
            disable_rotations=True, depth_test=False, position=(item.xy[0], item.xy[1], z))
        moved_key: str = item.key

        async def moved(event: Any) -> None:  # on viser's loop, in phase order: only enqueue
            p = event.target.position
            cid = int(event.client_id) if event.client_id is not None else -1
            self._send(MoveItem(cid, moved_key, (float(p[0]), float(p[1])),
                                event.phase == "end"))

        gizmo.on_update(moved)
        self._gizmo, self._gizmo_key = gizmo, key

    def _draw_live(self) -> None:
        for node in reversed(self._live_nodes):  # children first
            node.remove()
        self._live_nodes = []
        sc = self.server.scene
        for k, zone in enumerate(self.live_zones):
            z = float(self.height_at(np.array([zone.center_m]))[0])
            verts, faces = _disc_mesh(zone.radius_m)
            verts = self._draped(verts, zone.center_m, z, 0.08).astype(np.float32)
            pos = (zone.center_m[0], zone.center_m[1], z)
            self._live_nodes.append(sc.add_mesh_simple(
                f"/edit/live/wind_{k}", verts, faces, color=LIVE_WIND_RGB, opacity=0.3,
                position=pos, cast_shadow=False, receive_shadow=False))
            self._live_nodes.append(sc.add_label(
                f"/edit/live/wind_{k}/label", "wind (dropped live)", position=(0.0, 0.0, 0.5),
                anchor="bottom-center", font_screen_scale=0.8))

    def node_names(self) -> list[str]:
        return [n for n in self.server.scene._handle_from_node_name if n.startswith("/edit/")]


def _escape(text: str) -> str:
    return text.replace("<", "&lt;").replace(">", "&gt;").replace("`", "'")


__all__ = ["Editor"]
