"""Helpers for the tests of helper processes."""

from __future__ import annotations

import os


def alive(pid: int) -> bool:
    """A process with this id exists (a helper that was stopped has been reaped)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True
