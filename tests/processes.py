"""Helpers for the tests of helper processes."""

from __future__ import annotations

import os
from pathlib import Path


def _stat_fields(pid: int | str) -> list[str]:
    """The fields of /proc/PID/stat after the command name (state, ppid, ...)."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def alive(pid: int) -> bool:
    """A process with this id runs (one that was stopped has exited: reaped, or a zombie
    whose new parent has not reaped it yet)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        state = _stat_fields(pid)[0]
    except (OSError, IndexError):
        return True  # no /proc: it exists
    return state != "Z"


def children_running(pid: int, module: str) -> list[int]:
    """Process ids of `pid`'s children whose command line runs `module`."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int(_stat_fields(entry.name)[1])
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue  # gone meanwhile
        if ppid == pid and module in cmdline:
            found.append(int(entry.name))
    return found
