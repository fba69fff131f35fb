"""How the environment's one-line error messages quote a value."""

from __future__ import annotations

MAX_SHOWN = 60


def shown(value: object) -> str:
    """The value's repr, cut at `MAX_SHOWN` characters (an action may be a huge array)."""
    text = repr(value)
    return text if len(text) <= MAX_SHOWN else text[:MAX_SHOWN - 3] + "..."
