"""Commands the GUI enqueues for the tick thread (besides the mission's own `record.Command`s).

GUI callbacks run on viser's threads; they only build one of these (or a `record.Command`) and
put it on the app's queue. The tick thread applies them between mission steps, so the mission
and the scene are only ever touched by one thread.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from sar_viz.app.edit.editing import EditCommand, MoveItem
from sar_viz.record import Command as MissionCommand
from sar_viz.record import SetAblation, SetAlphas, SetEnvironment, SetWeights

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

    def send(self, make: Any) -> None:
        """`make`: a command, or a thunk that reads the widgets."""
        if not getattr(self._local, "quiet", False):
            send_current(self._enqueue, make)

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
