"""Helpers for the tests of helper processes."""

from __future__ import annotations

import os
from pathlib import Path


def alive(pid: int) -> bool:
    """A process with this id runs (one that was stopped has exited: reaped, or a zombie
    whose new parent has not reaped it yet)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True  # no /proc: it exists
    return state != "Z"
