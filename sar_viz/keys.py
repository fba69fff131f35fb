"""How a configuration file's keys and values are spelled in its one-line error messages.

The scenario loader and the sweep-file reader both say `<file>: <key path>: <what is wrong>`;
these helpers spell the key path (TOML's quoting), the offending value (TOML's spelling of
booleans and special floats, cut at `MAX_SHOWN_CHARS`) and the closest valid key, so that the
two readers' messages read alike.
"""

from __future__ import annotations

import difflib
import json
import math
import re
from collections.abc import Iterable
from typing import Any

__all__ = ["MAX_SHOWN_CHARS", "closest", "did_you_mean", "join_path", "key_path", "key_text",
           "show_value", "unknown_key_detail"]

MAX_SHOWN_CHARS = 80
"""A value shown in a message is cut to this many characters (a 1000-hill array is not)."""
CLOSE_CUTOFF = 0.6
"""difflib's similarity below which no key is suggested (its default)."""
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def key_text(key: Any) -> str:
    """A table key as written in a key path: bare, or quoted (escaped, as TOML's basic
    strings are) when it is not a bare TOML key (`"assignment.alpha_b"`)."""
    key = str(key)
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key)


def join_path(path: str, key: str) -> str:
    """`path.key`, or `key` at the top level (`key` already spelled as in a key path)."""
    return f"{path}.{key}" if path else key


def key_path(path: str, key: Any) -> str:
    """The key path of table key `key` (quoted if need be) inside the table at `path`."""
    return join_path(path, key_text(key))


def show_value(value: Any) -> str:
    """A value as the user wrote it: TOML spelling for booleans and special floats, `a table`
    for a table, `nothing` for an absent value; at most `MAX_SHOWN_CHARS` characters."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, dict):
        return "a table" if value else "an empty table"
    if isinstance(value, list | tuple):
        text = "[" + ", ".join(show_value(v) for v in value) + "]"
    elif value is None:
        return "nothing"
    else:
        text = repr(value)
    return text if len(text) <= MAX_SHOWN_CHARS else text[: MAX_SHOWN_CHARS - 3] + "..."


def closest(word: str, candidates: Iterable[str]) -> str | None:
    """The candidate most like `word` (difflib), if one is like it at all."""
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=CLOSE_CUTOFF)
    return close[0] if close else None


def did_you_mean(word: str, candidates: Iterable[str]) -> str:
    """`; did you mean 'x'?` for the closest candidate, or nothing."""
    close = closest(word, candidates)
    return f"; did you mean '{close}'?" if close is not None else ""


def unknown_key_detail(key: str, valid: list[str]) -> str:
    """The message of an unknown key: the closest valid key, or else every valid key."""
    close = closest(key, valid)
    if close is not None:
        return f"unknown key; did you mean '{close}'?"
    return f"unknown key (valid keys: {', '.join(valid)})"
