"""A steered run's commands.jsonl: written as the commands come, and read back for a rerun
(`sar-viz run --commands`); the commands themselves are `sar_viz.runs.steering`'s."""

from __future__ import annotations

from pathlib import Path

from sar_viz.runs.steering import (
    ScheduledCommand,
    SteeringError,
    command_from_json,
    command_to_json,
)

__all__ = ["COMMANDS_NAME", "CommandLogWriter", "read_commands"]

COMMANDS_NAME = "commands.jsonl"
"""A steered run's commands, one JSON object a line: `{"step", "command", "args"}`."""


class CommandLogWriter:
    """Writes commands.jsonl as the commands come (flushed line by line, like the rows)."""

    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / COMMANDS_NAME
        self._file = open(self.path, "w")  # noqa: SIM115 (closed by close())
        self.count = 0

    def write(self, entry: ScheduledCommand) -> None:
        self._file.write(command_to_json(entry) + "\n")
        self._file.flush()
        self.count += 1

    def close(self) -> None:
        self._file.close()


def read_commands(path: Path) -> list[ScheduledCommand]:
    """A commands.jsonl (or a run directory holding one); SteeringError, one line naming the
    file and the line, for anything that is not a list of valid commands."""
    path = Path(path)
    if path.is_dir():
        path = path / COMMANDS_NAME
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SteeringError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SteeringError(f"{path}: cannot read it ({getattr(exc, 'strerror', None) or exc})"
                            ) from None
    entries: list[ScheduledCommand] = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            entry = command_from_json(line)
        except SteeringError as exc:
            raise SteeringError(f"{path}: line {number}: {exc}") from None
        if entries and entry.step < entries[-1].step:
            raise SteeringError(f"{path}: line {number}: step {entry.step} comes after step "
                                f"{entries[-1].step} (commands are listed in the order given)")
        entries.append(entry)
    return entries
