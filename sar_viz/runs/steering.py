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
  `command_from_json` bounds what a line may hold (`MAX_COMMAND_LINE_CHARS`, JSON nested at
  most `MAX_COMMAND_NESTING` deep, finite numbers) and checks every value against the range the
  GUI and the scenario loader allow for it (the rules declared in `sar_viz.config`), so a file
  a viewer could not have recorded is refused before the run starts.

Nothing here touches files or knows the app.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import typing
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgspec

from sar_viz.config import (
    MAX_SEED,
    MAX_WIND_ZONES,
    ROBOT_KINDS,
    AssignmentConfig,
    KindWeights,
    Rule,
    SubjectConfig,
    WindZoneConfig,
    rule_of,
)
from sar_viz.keys import MAX_SHOWN_CHARS, show_value
from sar_viz.loop import Observer, StepObserver
from sar_viz.planner.policies import registry
from sar_viz.record import (
    AddWindZone,
    Command,
    Event,
    MissionView,
    RemoveWindZone,
    SetPolicy,
    SteerableMission,
    StepRecord,
)

COMMAND_EVENT = "command"
"""`Event.kind` of a command that took effect at the event's step."""

MAX_COMMAND_LINE_CHARS = 1000
"""Longest line of commands.jsonl: the longest command a viewer can give (a SetEnvironment
naming a 64-character subject, a SetWeights of three 17-digit floats) is under 200."""
MAX_COMMAND_NESTING = 3
"""JSON levels of a command: the object, its args, an array in them (`center_m`)."""
MAX_COMMAND_STEP = MAX_SEED
"""Latest step a command may name: a range every layer (JSON, msgpack, the state log) carries
exactly, as for seeds."""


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
    origin: str | None = field(default=None, compare=False)
    """Where it was read (`commands.jsonl: line 7`), for the message of a mission refusing it;
    not part of the command."""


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
    """Inverse of `command_to_json`; SteeringError (one line, without the position) otherwise.

    Bounded before it is parsed (length, nesting), then checked value by value."""
    if len(text) > MAX_COMMAND_LINE_CHARS:
        raise SteeringError(f"expected a line of at most {MAX_COMMAND_LINE_CHARS} characters, "
                            f"got {len(text)}")
    if _json_depth(text) > MAX_COMMAND_NESTING:
        raise SteeringError(f"expected JSON nested at most {MAX_COMMAND_NESTING} deep (an "
                            "object, its args, an array in them), got more")
    try:
        data = json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        raise SteeringError(f"not JSON ({exc.msg} at column {exc.colno})") from None
    if not isinstance(data, dict):
        raise SteeringError("expected a JSON object with step, command and args")
    unknown = sorted(set(data) - {"step", "command", "args"})
    if unknown:
        raise SteeringError(f"unknown key {show_value(unknown[0])} (expected step, command, "
                            "args)")
    step, name, args = data.get("step"), data.get("command"), data.get("args", {})
    if not isinstance(step, int) or isinstance(step, bool) or not 1 <= step <= MAX_COMMAND_STEP:
        raise SteeringError(f"step: expected an integer in [1, {MAX_COMMAND_STEP}], got "
                            f"{show_value(step)}")
    types = command_types()
    cls = types.get(name) if isinstance(name, str) else None
    if cls is None:
        raise SteeringError(f"command: expected one of {', '.join(sorted(types))}, "
                            f"got {show_value(name)}")
    if not isinstance(args, dict):
        raise SteeringError(f"args of {name}: expected an object, got {_json_shown(args)}")
    fields = [f.name for f in dataclasses.fields(cls)]
    extra = sorted(set(args) - set(fields))
    if extra:
        raise SteeringError(f"args of {name}: unknown field {show_value(extra[0])} (fields: "
                            f"{', '.join(fields)})")
    try:
        # Checks every field's type (a weight given as text, a missing field) against the
        # command's own dataclass.
        command = msgspec.convert(args, cls, strict=True)
    except msgspec.ValidationError as exc:
        raise SteeringError(f"args of {name}: {_cut(str(exc))}") from None
    _check_values(command)
    return ScheduledCommand(step, command)


_JSON_STRING = re.compile(r'"(?:[^"\\]++|\\.)*+"')


def _json_depth(text: str) -> int:
    """How deep arrays and objects nest in `text` (strings skipped); linear."""
    depth = deepest = 0
    for ch in _JSON_STRING.sub("", text):
        if ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def _no_constant(name: str) -> Any:
    """json's hook for NaN, Infinity and -Infinity, which JSON does not have."""
    raise SteeringError(f"not JSON ({name} is not a JSON number)")


def _json_shown(value: Any) -> str:
    return "an object" if isinstance(value, dict) else show_value(value)


def _cut(text: str) -> str:
    return text if len(text) <= MAX_SHOWN_CHARS else text[: MAX_SHOWN_CHARS - 3] + "..."


def _field_rule(cls: type, name: str) -> Rule:
    rule = rule_of(next(f for f in dataclasses.fields(cls) if f.name == name))
    assert rule is not None, f"{cls.__name__}.{name} declares no rule"
    return rule


# The range of each command field a viewer can set: the rule the scenario loader applies to the
# same value (the GUI's sliders span the same ranges). `AddWindZone.center_m` inside the map and
# `radius_m` within its diagonal, a known subject, an index of a zone: the mission checks those
# against the scenario when it applies the command (`Mission.apply`).
_VALUE_RULES: dict[tuple[str, str], Rule] = {
    **{("SetWeights", n): _field_rule(KindWeights, n) for n in ("w_b", "w_t", "w_d")},
    **{("SetAlphas", n): _field_rule(AssignmentConfig, n) for n in ("alpha_b", "alpha_t")},
    ("SetEnvironment", "subject"): _field_rule(SubjectConfig, "id"),
    ("AddWindZone", "center_m"): _field_rule(WindZoneConfig, "center_m"),
    ("AddWindZone", "radius_m"): _field_rule(WindZoneConfig, "radius_m"),
}


def _check_values(command: Command) -> None:
    name = type(command).__name__
    for f in dataclasses.fields(command):
        value = getattr(command, f.name)
        numbers = value if isinstance(value, tuple) else (value,)
        if any(isinstance(v, float) and not math.isfinite(v) for v in numbers):
            raise SteeringError(f"args of {name}: {f.name}: expected a finite number, got "
                                f"{show_value(value)}")
        rule = _VALUE_RULES.get((name, f.name))
        problem = rule.problem(value) if rule is not None and value is not None else None
        if problem is not None:
            raise SteeringError(f"args of {name}: {f.name}: expected {problem}, got "
                                f"{show_value(value)}")
    kind = getattr(command, "kind", None)
    if name == "SetWeights" and kind not in ROBOT_KINDS:
        raise SteeringError(f"args of {name}: kind: expected one of {', '.join(ROBOT_KINDS)}, "
                            f"got {show_value(kind)}")
    if isinstance(command, SetPolicy):
        roles: tuple[tuple[registry.Role, str | None], ...] = (
            ("search", command.search), ("motion", command.motion))
        for role, policy in roles:
            if policy is not None and policy not in registry.names(role):
                raise SteeringError(f"args of {name}: {role}: expected one of "
                                    f"{', '.join(registry.names(role))} (the policies "
                                    f"installed here), got {show_value(policy)}")
    if isinstance(command, RemoveWindZone) and not 0 <= command.index < MAX_WIND_ZONES:
        raise SteeringError(f"args of {name}: index: expected an index of a wind zone (0 to "
                            f"{MAX_WIND_ZONES - 1}), got {show_value(command.index)}")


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
        # by step: each step looks up its own commands, not the whole list
        self._by_step: defaultdict[int, list[ScheduledCommand]] = defaultdict(list)
        for entry in entries:
            self.add(entry)

    def add(self, entry: ScheduledCommand) -> None:
        if entry.step < 1:
            raise SteeringError(f"{type(entry.command).__name__} at step {entry.step}: a "
                                "command takes effect at step 1 or later")
        self.entries.append(entry)
        self._by_step[entry.step].append(entry)

    def at(self, step: int) -> list[ScheduledCommand]:
        """The commands that take effect at `step`, in the order given."""
        return list(self._by_step.get(step, ()))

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
                where = f"{entry.origin}: " if entry.origin else ""
                raise SteeringError(f"{where}{type(entry.command).__name__} at step {step}: "
                                    f"{exc}") from None


def wind_zone_problem(entries: Iterable[ScheduledCommand]) -> tuple[int, str] | None:
    """The first entry (its index) after which the commands alone hold more than
    MAX_WIND_ZONES wind zones (adds minus removes: the scenario's own zones only add to that),
    and why; None if there is none. The mission checks the exact count when it applies each."""
    live = 0
    for i, entry in enumerate(entries):
        live += isinstance(entry.command, AddWindZone) - isinstance(entry.command, RemoveWindZone)
        if live > MAX_WIND_ZONES:
            return i, (f"AddWindZone: expected at most {MAX_WIND_ZONES} wind zones at once "
                       f"(config.MAX_WIND_ZONES), got {live} added and not removed")
    return None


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
