"""Commands the GUI enqueues for the tick thread (besides the mission's own `record.Command`s).

GUI callbacks run on viser's threads; they only build one of these (or a `record.Command`) and
put it on the app's queue. The tick thread applies them between mission steps, so the mission
and the scene are only ever touched by one thread.

Every command the GUI enqueues is defined here, the Edit folder's too (`EditCommand`): this
module is the bottom of the app, below the scene and GUI panels, the edit package and the server,
and imports none of them.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from sar_viz.record import Command as MissionCommand
from sar_viz.record import SetAblation, SetAlphas, SetEnvironment, SetPolicy, SetWeights

GUI_READ_LOCK = threading.Lock()
"""Held while a callback reads widget values and enqueues the command built from them.

viser runs callbacks on a pool of 32 threads, so the callbacks of two quick updates of one
widget (True, then False) can race: each reads the widget, and without the lock the one that
read the older value may enqueue last, leaving the mission on a value the GUI no longer shows.
With it, the last command enqueued was built after the last update was set."""


def send_current(enqueue: Callable[[Any], None], make: Any) -> None:
    """Build the command (`make`, a command or a thunk reading the widgets) and enqueue it,
    both under `GUI_READ_LOCK`."""
    with GUI_READ_LOCK:
        enqueue(make() if callable(make) else make)


class CommandSender:
    """What every panel's callbacks share: `send` builds a command from the widgets and
    enqueues it (`send_current`), unless the tick thread is setting the widgets itself
    (`programmatic`), so that showing a value never echoes back as a command."""

    def __init__(self, enqueue: Callable[[Any], None]) -> None:
        self._enqueue = enqueue
        self._local = threading.local()
        self._last_sent: dict[Hashable, Any] = {}
        """Per `supersedes_key`, the last command the widgets sent."""
        self._sent_in: dict[Hashable, int] = {}
        """Per `supersedes_key`, the `_era` its last command was sent in."""
        self._era = 0
        """Counts `widgets_replaced` calls: a Reset or Load setting every widget at once."""

    def send(self, make: Any) -> None:
        """`make`: a command, or a thunk that reads the widgets."""
        if getattr(self._local, "quiet", False):
            return
        with GUI_READ_LOCK:
            command = make() if callable(make) else make
            key = supersedes_key(command)
            if key is not None:
                self._last_sent[key] = command
                self._sent_in[key] = self._era
            self._enqueue(command)

    def superseded(self, command: Any) -> bool:
        """A newer command of the same key was sent after `command`: the widgets already show
        that one (showing `command` now would move a slider back under the user's hand)."""
        with GUI_READ_LOCK:
            key = supersedes_key(command)
            return key in self._last_sent and self._last_sent[key] != command

    def on_screen(self, command: Any) -> bool:
        """`command` is the last one the widgets sent, and no Reset or Load has set the widgets
        since: they show it, or a value the user set after it whose callback has yet to run
        (viser sets a widget's value before it calls back). Showing `command` then would put
        the older value back before that callback reads the widget, and the user's edit would
        be lost (a clean-clone CI run caught three slider moves collapsing to two)."""
        with GUI_READ_LOCK:
            key = supersedes_key(command)
            return (key in self._last_sent and self._last_sent[key] == command
                    and self._sent_in[key] == self._era)

    def widgets_replaced(self) -> None:
        """The tick thread has just set every widget from a scenario (Reset, Load): a command
        sent before no longer shows unless it is shown again."""
        with GUI_READ_LOCK:
            self._era += 1

    @contextlib.contextmanager
    def programmatic(self) -> Iterator[None]:
        """Widgets set inside (on this thread) enqueue nothing."""
        self._local.quiet = True
        try:
            yield
        finally:
            self._local.quiet = False


@dataclass(frozen=True)
class Play:
    pass


@dataclass(frozen=True)
class Pause:
    pass


@dataclass(frozen=True)
class StepOnce:
    pass


@dataclass(frozen=True)
class Reset:
    seed: int | None = None
    """Seed of the new run (None: keep the current seed)."""


@dataclass(frozen=True)
class LoadScenario:
    name_or_path: str
    seed: int | None = None


@dataclass(frozen=True)
class SetSpeed:
    steps_per_s: float


@dataclass(frozen=True)
class SetDisplay:
    """A display setting of `scene.SceneSettings` (no effect on the mission)."""

    field: str
    value: object


# ---------------------------------------------------------------------------------------------
# Commands the Edit folder enqueues (the tick thread applies them: `edit.panel.Editor.handle`)


@dataclass(frozen=True)
class PlaceProps:
    """The properties the Edit folder gives what a click places (and the selected item)."""

    subject_id: str = "S1"
    """Id of a placed subject (made unique if taken)."""
    formula: str = "S1"
    """Name of the placed subject's formula in the scenario's [formulas]."""
    confidence_m: float = 1.5
    """Confidence radius of a placed belief point [m]."""
    wind_radius_m: float = 2.0
    """Radius of a placed wind zone [m]."""
    robot_id: str = "biped_0"
    """Id of a placed robot (made unique if taken)."""
    robot_kind: str = "biped"
    """`biped` or `quadrotor`."""
    heading_deg: float = 0.0
    """Start heading of a placed robot [deg]."""


@dataclass(frozen=True)
class SetEditMode:
    """`Edit mode` was checked or cleared (the app keeps the mission paused while it is on)."""

    client_id: int
    """The browser that sent it (-1: not known); its notifications go there."""
    on: bool


@dataclass(frozen=True)
class SetLiveWind:
    client_id: int
    on: bool
    """Clicks drop (or lift) wind zones in the running mission."""


@dataclass(frozen=True)
class EditClick:
    """A click on the scene: its ray in world coordinates."""

    client_id: int
    origin: tuple[float, float, float]
    direction: tuple[float, float, float]
    """Not necessarily of unit length (the editor checks it is a ray at all)."""


@dataclass(frozen=True)
class MoveItem:
    """The gizmo of the selected item was dragged to `xy`."""

    client_id: int
    key: str
    """The item's key in the edit state (`robot:3`, `rescue`)."""
    xy: tuple[float, float]
    """Where it was dragged [m]."""
    final: bool
    """The drag ended here (the intermediate poses of a drag supersede each other)."""


@dataclass(frozen=True)
class PositionTyped:
    """The Edit folder's x / y fields: place a new item there (`Place at x, y`) or move the
    selected one there (`Move selected to x, y`), checked by the loader before it is done."""

    client_id: int
    xy: tuple[float, float]
    """As typed [m] (the editor checks it is a point)."""
    place_new: bool
    """Place a new item of the `Place` kind (False: move the selected item)."""


@dataclass(frozen=True)
class EditProps:
    """The Edit folder's widgets changed: what to place next and the selected item's props."""

    client_id: int
    place: str
    """The `Place` dropdown (an unknown kind is ignored)."""
    props: PlaceProps


@dataclass(frozen=True)
class DeleteSelected:
    client_id: int


@dataclass(frozen=True)
class ApplyEdits:
    """Start the mission on the edited scenario (validated by the loader first)."""

    client_id: int


@dataclass(frozen=True)
class DiscardEdits:
    """Back to the running scenario's items."""

    client_id: int


@dataclass(frozen=True)
class SaveScenario:
    """Download the edited scenario as TOML to the asking browser (and maybe write it)."""

    client_id: int
    file_name: str
    """As typed in the browser (checked before anything is written)."""
    write_on_server: bool
    """Also write it into the server's save folder."""
    overwrite: bool
    """Replace a file of that name there."""


@dataclass(frozen=True)
class OpenScenario:
    """A scenario file uploaded from a browser, to run once the loader accepts it."""

    client_id: int
    filename: str
    """As the browser named it (only shown, never opened)."""
    content: bytes


@dataclass(frozen=True)
class UploadRefused:
    """The guard refused an upload (which client sent it is not known there)."""

    reason: str


EditCommand = (SetEditMode | SetLiveWind | EditClick | MoveItem | PositionTyped | EditProps
               | DeleteSelected | ApplyEdits | DiscardEdits | SaveScenario | OpenScenario
               | UploadRefused)
EDIT_COMMANDS = (SetEditMode, SetLiveWind, EditClick, MoveItem, PositionTyped, EditProps,
                 DeleteSelected, ApplyEdits, DiscardEdits, SaveScenario, OpenScenario,
                 UploadRefused)


# ---------------------------------------------------------------------------------------------
# All of them


AppCommand = Play | Pause | StepOnce | Reset | LoadScenario | SetSpeed | SetDisplay
AnyCommand = AppCommand | MissionCommand | EditCommand


def supersedes_key(command: AnyCommand) -> Hashable | None:
    """Commands with equal keys replace each other's effect: only the last one in a batch
    matters. None: the command is a cheap flag (Play, Pause, StepOnce) and is kept."""
    if isinstance(command, Reset):
        return ("reset",)
    if isinstance(command, LoadScenario):
        return ("load",)
    if isinstance(command, SetSpeed):
        return ("speed",)
    if isinstance(command, SetDisplay):
        return ("display", command.field)
    if isinstance(command, SetWeights):
        return ("weights", command.kind)
    if isinstance(command, SetEnvironment):
        return ("environment", command.subject)
    if isinstance(command, (SetAlphas, SetAblation)):
        return (type(command).__name__,)
    if isinstance(command, SetPolicy):  # a search switch and a motion switch both count
        return ("policy", command.search is not None, command.motion is not None)
    if isinstance(command, MoveItem) and not command.final:
        return ("edit-move", command.key)  # a drag's intermediate poses
    return None


def merge_batch(batch: Sequence[AnyCommand]) -> list[AnyCommand]:
    """`batch` without the commands a later one in it supersedes, in the original order.

    A Reset rebuilds the mission and the scene (tens of ms with the real mission), so 200 Reset
    clicks that arrive together must cost one Reset, not 200. The state after the
    merged batch is the state after the whole one: a dropped command only set what a later
    command of the same key sets again (a Reset re-applies the GUI's current settings, a
    LoadScenario replaces the mission).
    """
    last: dict[Hashable, int] = {}
    for i, command in enumerate(batch):
        key = supersedes_key(command)
        if key is not None:
            last[key] = i
    return [c for i, c in enumerate(batch)
            if (key := supersedes_key(c)) is None or last[key] == i]
