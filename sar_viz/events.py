"""The mission's event log: every role emits into the same log, the step's record takes it."""

from __future__ import annotations

from sar_viz.enums import EventKind
from sar_viz.record import Event


class EventLog:
    """Events of the current step, in the order they happened."""

    def __init__(self) -> None:
        self.step = 0
        self._events: list[Event] = []

    def begin(self, step: int) -> None:
        """Start a new step's log."""
        self.step = step
        self._events = []

    def emit(self, kind: EventKind, message: str, robot_id: str | None = None,
             subject_id: str | None = None) -> None:
        self._events.append(Event(self.step, kind, message, robot_id, subject_id))

    def events(self) -> tuple[Event, ...]:
        return tuple(self._events)
