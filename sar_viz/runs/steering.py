"""A steered mission's commands as data: which `record.Command` took effect at which step.

A viewer's command (`SetWeights`, `SetAlphas`, `SetEnvironment`, `SetAblation`, and any command
added to `record.Command` later) given to `Mission.apply` while the mission stands at step k
takes effect at the start of step k + 1 (`Mission.step` applies its pending commands first).
A `ScheduledCommand` carries that step, so a live session's commands, applied again at their
steps to the same scenario and seed, steer a headless run the same way (`sar-viz run
--commands DIR/commands.jsonl`).

- `ApplyCommands` is the loop observer that applies a schedule: after step k (or the step-0
  record) it gives the mission the commands of step k + 1.
- `CommandEvents` wraps the observers that write a run: each record they see carries, after its
  own events, one `command` event per command that took effect at its step, so events.jsonl and
  the state log say when the mission was steered (a replay can jump to it).
- `command_to_json` / `command_from_json` are the JSON form of one command (a line of
  commands.jsonl); `report.CommandLogWriter` and `report.read_commands` do the file part.

Nothing here touches files or knows the app.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import msgspec

from sar_viz.loop import Observer, StepObserver
from sar_viz.record import Command, Event, MissionView, SteerableMission, StepRecord

COMMAND_EVENT = "command"
"""`Event.kind` of a command that took effect at the event's step."""


class SteeringError(ValueError):
    """A command schedule that cannot be used: one line naming the command (or line) and why."""


def command_types() -> dict[str, type[Any]]:
    """Every command a mission accepts, by class name: the members of `record.Command`."""
    return {cls.__name__: cls for cls in typing.get_args(Command)}


@dataclass(frozen=True)
class ScheduledCommand:
    """A command and the step at whose start it took (or takes) effect."""

    step: int
    """The step that first ran with it (>= 1: a command given before step 1 takes effect at 1)."""
    command: Command
    """The command, as `Mission.apply` takes it."""


def command_args(command: Command) -> dict[str, Any]:
    """The command's fields as plain JSON values."""
    args = msgspec.to_builtins(command)
    if not isinstance(args, dict):
        raise SteeringError(f"{type(command).__name__} is not a dataclass command")
    return args


def command_to_json(entry: ScheduledCommand) -> str:
    """One line of commands.jsonl: `{"step": 13, "command": "SetWeights", "args": {...}}`.

    Floats are written by `json` (shortest repr), so they read back bit for bit."""
    if not dataclasses.is_dataclass(entry.command):
        raise SteeringError(f"not a command: {entry.command!r}")
    return json.dumps({"step": int(entry.step), "command": type(entry.command).__name__,
                       "args": command_args(entry.command)}, allow_nan=False)


def command_from_json(text: str) -> ScheduledCommand:
    """Inverse of `command_to_json`; SteeringError (one line, without the position) otherwise."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SteeringError(f"not JSON ({exc.msg} at column {exc.colno})") from None
    if not isinstance(data, dict):
        raise SteeringError("expected a JSON object with step, command and args")
    unknown = sorted(set(data) - {"step", "command", "args"})
    if unknown:
        raise SteeringError(f"unknown key {unknown[0]!r} (expected step, command, args)")
    step, name, args = data.get("step"), data.get("command"), data.get("args", {})
    if not isinstance(step, int) or isinstance(step, bool) or step < 1:
        raise SteeringError(f"step: expected an integer >= 1, got {step!r}")
    types = command_types()
    cls = types.get(name) if isinstance(name, str) else None
    if cls is None:
        raise SteeringError(f"command: expected one of {', '.join(sorted(types))}, "
                            f"got {name!r}")
    if not isinstance(args, dict):
        raise SteeringError(f"args of {name}: expected an object, got {args!r}")
    fields = [f.name for f in dataclasses.fields(cls)]
    extra = sorted(set(args) - set(fields))
    if extra:
        raise SteeringError(f"args of {name}: unknown field {extra[0]!r} (fields: "
                            f"{', '.join(fields)})")
    try:
        # Checks every field's type (a weight given as text, a missing field) against the
        # command's own dataclass.
        command = msgspec.convert(args, cls, strict=True)
    except msgspec.ValidationError as exc:
        raise SteeringError(f"args of {name}: {exc}") from None
    return ScheduledCommand(step, command)


def command_message(command: Command) -> str:
    """How a command reads in an event: `SetWeights(kind='biped', w_b=2.0, ...)`."""
    args = ", ".join(f"{k}={v!r}" for k, v in command_args(command).items())
    return f"GUI command {type(command).__name__}({args})"


def command_event(entry: ScheduledCommand) -> Event:
    subject = getattr(entry.command, "subject", None)
    return Event(entry.step, COMMAND_EVENT, command_message(entry.command),
                 subject_id=subject if isinstance(subject, str) else None)


class CommandSchedule:
    """Commands by the step they take effect at, in the order they were given (a schedule read
    from a file, or one a live session grows as it is steered)."""

    def __init__(self, entries: Iterable[ScheduledCommand] = ()) -> None:
        self.entries: list[ScheduledCommand] = []
        for entry in entries:
            self.add(entry)

    def add(self, entry: ScheduledCommand) -> None:
        if entry.step < 1:
            raise SteeringError(f"{type(entry.command).__name__} at step {entry.step}: a "
                                "command takes effect at step 1 or later")
        self.entries.append(entry)

    def at(self, step: int) -> list[ScheduledCommand]:
        """The commands that take effect at `step`, in the order given."""
        return [e for e in self.entries if e.step == step]

    def events_at(self, step: int) -> tuple[Event, ...]:
        return tuple(command_event(e) for e in self.at(step))

    def __len__(self) -> int:
        return len(self.entries)


class ApplyCommands(Observer):
    """Gives `mission` each scheduled command right after the step before the one it takes
    effect at, as a viewer would have (`Mission.apply` queues it for the next step).

    A command the mission refuses (a subject or robot kind this scenario does not have) ends
    the run with a SteeringError that names it."""

    def __init__(self, mission: SteerableMission, schedule: CommandSchedule) -> None:
        self.mission, self.schedule = mission, schedule

    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        self._apply_for(record.step + 1)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        self._apply_for(record.step + 1)

    def _apply_for(self, step: int) -> None:
        for entry in self.schedule.at(step):
            try:
                self.mission.apply(entry.command)
            except ValueError as exc:
                raise SteeringError(f"{type(entry.command).__name__} at step {step}: "
                                    f"{exc}") from None


def with_command_events(record: StepRecord, schedule: CommandSchedule) -> StepRecord:
    """`record` with a `command` event for each command that took effect at its step."""
    extra = schedule.events_at(record.step)
    return dataclasses.replace(record, events=record.events + extra) if extra else record


class CommandEvents(Observer):
    """Forwards to `observers` the records with their command events (`with_command_events`)."""

    def __init__(self, observers: Sequence[StepObserver], schedule: CommandSchedule) -> None:
        self.observers, self.schedule = list(observers), schedule

    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        tagged = with_command_events(record, self.schedule)
        for observer in self.observers:
            observer.on_start(mission, tagged)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        tagged = with_command_events(record, self.schedule)
        for observer in self.observers:
            observer.on_step(mission, tagged)

    def on_end(self, mission: MissionView, interrupted: bool) -> None:
        for observer in self.observers:
            observer.on_end(mission, interrupted)
