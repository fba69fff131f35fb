"""A steered run's commands.jsonl: written as the commands come, and read back for a rerun
(`sar-viz run --commands`); the commands themselves are `sar_viz.runs.steering`'s.

Reading is bounded before anything is parsed: the file's size (`MAX_COMMANDS_FILE_BYTES`, from
its metadata), then its number of lines (`MAX_COMMANDS`), then each line by
`steering.command_from_json`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from sar_viz.runs.append_file import AppendFile
from sar_viz.runs.steering import (
    ScheduledCommand,
    SteeringError,
    command_from_json,
    command_to_json,
    wind_zone_problem,
)

__all__ = ["COMMANDS_NAME", "MAX_COMMANDS", "MAX_COMMANDS_FILE_BYTES", "CommandLogWriter",
           "read_commands"]

COMMANDS_NAME = "commands.jsonl"
"""A steered run's commands, one JSON object a line: `{"step", "command", "args"}`."""
MAX_COMMANDS = 100_000
"""Most lines (commands) in a commands file: five a step over the longest run
(config.MAX_STEPS = 20 000 steps). Each becomes one event of the rerun (~150 bytes in
events.jsonl)."""
MAX_COMMANDS_FILE_BYTES = 16 * 2**20
"""Largest commands file read: MAX_COMMANDS lines of ~120 bytes (a recorded SetWeights) take
12 MB."""
BOM = "\ufeff"


class CommandLogWriter:
    """Writes commands.jsonl as the commands come, a whole line at a time (`AppendFile`: a line
    that does not fit on the disk is not left half written, so the file stays readable)."""

    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / COMMANDS_NAME
        self._file = AppendFile(self.path)
        self.count = 0

    def write(self, entry: ScheduledCommand) -> None:
        self._file.append((command_to_json(entry) + "\n").encode())
        self.count += 1

    def close(self) -> None:
        self._file.close()


def read_commands(path: Path) -> list[ScheduledCommand]:
    """A commands.jsonl (or a run directory holding one); SteeringError, one line naming the
    file and the line, for anything that is not a list of valid commands. A leading UTF-8 byte
    order mark is dropped."""
    path = Path(path)
    if path.is_dir():
        path = path / COMMANDS_NAME
    try:
        size = path.stat().st_size
        if size > MAX_COMMANDS_FILE_BYTES:
            raise SteeringError(f"{path}: expected a file of at most {MAX_COMMANDS_FILE_BYTES} "
                                f"bytes, got {size}")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SteeringError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SteeringError(f"{path}: cannot read it ({getattr(exc, 'strerror', None) or exc})"
                            ) from None
    text = text.removeprefix(BOM)
    n_lines = text.count("\n") + (not text.endswith("\n"))  # counted before split
    if n_lines > MAX_COMMANDS:
        raise SteeringError(f"{path}: expected at most {MAX_COMMANDS} commands (lines), got "
                            f"{n_lines}")
    lines = text.split("\n")  # JSON lines end in \n; a \r before it is JSON whitespace
    entries: list[ScheduledCommand] = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            entry = command_from_json(line)
        except SteeringError as exc:
            raise SteeringError(f"{path}: line {number}: {exc}") from None
        if entries and entry.step < entries[-1].step:
            raise SteeringError(f"{path}: line {number}: step {entry.step} comes after step "
                                f"{entries[-1].step} (commands are listed in the order given)")
        entries.append(dataclasses.replace(entry, origin=f"{path}: line {number}"))
    problem = wind_zone_problem(entries)
    if problem is not None:
        index, detail = problem
        raise SteeringError(f"{entries[index].origin}: {detail}")
    return entries
