"""TOML text (scenario and sweep files) parsed with bounded work: checked before `tomllib`.

`tomllib` spends time quadratic in the number of parts of a dotted key or a table header
(`a.a.a. ... = 1` of 20 000 parts, 40 kB, took 22 s and 1.6 GB; 100 000 parts in a 200 kB
upload grew a server to 9.7 GB), recurses once per nested array or inline table, and spends
some 10 to 50 microseconds on every key and array item. A well-formed scenario needs little of
any of that, so `parse_toml` first scans the text once, in time linear in its length, and refuses
what is beyond `TomlLimits` with a message naming the line:

- a line longer than `max_line_chars`;
- a key or table header of more than `max_key_parts` dotted parts;
- arrays and inline tables nested more than `max_nesting` deep;
- more than `max_entries` keys, table headers and array items in all.

Only what passes reaches `tomllib` (whose own syntax errors keep its wording). A leading UTF-8
byte order mark, which some editors write, is dropped first.

The scan follows TOML's grammar only as far as bounding needs: it tells keys from values and
skips strings and comments. Where the text stops being TOML it can follow (an unterminated
string, a character no key may hold) it stops checking and lets `tomllib` report the error,
which `tomllib` meets at that point or before it, having done bounded work up to there.

Nothing here reads files: the scenario loader and the sweep-file reader pass the text.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from typing import Any

__all__ = ["BOM", "TomlLimits", "TomlTextError", "parse_toml", "strip_bom"]

BOM = "\ufeff"
"""The UTF-8 byte order mark, as the first character of decoded text."""


@dataclass(frozen=True)
class TomlLimits:
    """How much TOML a reader accepts (each bound's reason is its reader's: `sar_viz.scenario`
    documents the scenario file's)."""

    max_chars: int
    """Characters in the whole text."""
    max_line_chars: int
    """Characters in one line."""
    max_key_parts: int
    """Dotted parts of one key or table header (`a.b.c` has 3)."""
    max_nesting: int
    """Arrays and inline tables inside one another."""
    max_entries: int
    """Keys, table headers and array items, in all."""


class TomlTextError(ValueError):
    """Text that is not TOML, or more TOML than the limits allow; the message is one line
    (`line L: expected ..., got ...`, or `TOML syntax error: ...`)."""


def strip_bom(text: str) -> str:
    """`text` without a leading byte order mark."""
    return text[1:] if text.startswith(BOM) else text


def parse_toml(text: str, limits: TomlLimits) -> dict[str, Any]:
    """The TOML document `text` (a leading BOM dropped), if it is within `limits`."""
    text = strip_bom(text)
    if len(text) > limits.max_chars:
        raise TomlTextError(f"expected at most {limits.max_chars} characters, got {len(text)}")
    _check_lines(text, limits.max_line_chars)
    _Scan(text, limits).run()
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:  # tomllib's message carries "(at line L, column C)"
        raise TomlTextError(f"TOML syntax error: {exc}") from None
    except RecursionError:  # not reached within max_nesting; kept as the last word
        raise TomlTextError(f"TOML nested too deeply (expected at most {limits.max_nesting} "
                            "levels)") from None


def _check_lines(text: str, max_chars: int) -> None:
    # Anchored at line starts, so each line is scanned once, whatever its length.
    long_line = re.compile(rf"^[^\n]{{{max_chars + 1}}}", re.MULTILINE).search(text)
    if long_line is None:
        return
    start = long_line.start()
    end = text.find("\n", start)
    length = (end if end >= 0 else len(text)) - start
    raise TomlTextError(f"line {text.count(chr(10), 0, start) + 1}: expected a line of at "
                        f"most {max_chars} characters, got {length}")


_PART = r"""(?:[A-Za-z0-9_-]++|"(?:[^"\\\n]++|\\.)*+"|'[^'\n]*+')"""
_KEY = re.compile(rf"{_PART}(?:[ \t]*+\.[ \t]*+{_PART})*+")
"""A whole (dotted) key, in one match: its parts are counted without a token each."""
_PARTS = re.compile(_PART)

# Tokens where a key may stand: a line's start (outside arrays), a table header, an inline
# table. Possessive quantifiers keep every match linear, failed or not.
_KEY_TOKENS = re.compile(rf"""
      (?P<space>[ \t\r]++)
    | (?P<ends>(?:[ \t\r]*+(?:\#[^\n]*+)?+\n)++)      # line ends, blank and comment lines
    | (?P<comment>\#[^\n]*+)
    | (?P<key>{_KEY.pattern})
    | (?P<punct>[=\[\]{{}}])
""", re.VERBOSE)

# Tokens of a value: everything but strings, brackets, commas and line ends is skipped whole.
_VALUE_TOKENS = re.compile(r"""
      (?P<skip>[^"'\#\[\]{},\n]++)
    | (?P<ends>(?:[ \t\r]*+(?:\#[^\n]*+)?+\n)++)
    | (?P<comment>\#[^\n]*+)
    | (?P<string>"{3}(?:[^\\"]++|\\[\s\S]|"(?!""))*+"{3,5}
                |'{3}[\s\S]*?'{3,5}
                |"(?:[^"\\\n]++|\\.)*+"
                |'[^'\n]*+')
    | (?P<punct>[\[\]{},])
""", re.VERBOSE)

_STOP = "stop"
"""The scan's state once the text is no TOML it can follow: tomllib reports the error there."""


class _Scan:
    """One pass over the text: where keys and headers stand, and how deep the values nest.

    States: "line" (a key or a header may follow: a line's start, or in an inline table after
    `{` or `,`), "header" (after `[` or `[[` of a header), "key" (after a key: `=` follows),
    "header_end" (after a header's key: `]` follows), "after" (after a header: only a comment
    may follow on its line), "value" (after `=`, in arrays)."""

    def __init__(self, text: str, limits: TomlLimits) -> None:
        self.text, self.limits = text, limits
        self.line = 1
        self.stack: list[str] = []  # "[" (array) or "{" (inline table), innermost last
        self.entries = 0

    def run(self) -> None:
        text, pos, end = self.text, 0, len(self.text)
        state = "line"
        while pos < end and state != _STOP:
            tokens = _VALUE_TOKENS if state == "value" else _KEY_TOKENS
            m = tokens.match(text, pos)
            if m is None:
                return  # an unterminated string, or no TOML: tomllib says where
            kind, token = m.lastgroup, m.group()
            pos = m.end()
            if kind in ("space", "skip", "comment"):
                continue
            if kind in ("ends", "string"):
                self.line += token.count("\n")
                if kind == "string" or (state == "value" and self.stack):
                    continue  # a string value; or an array, which may span lines
                if state not in ("line", "after", "value") or self.stack:
                    return  # a key or an inline table cut by a line end: tomllib's error
                state = "line"
            elif state == "value":
                state = self._value_punct(token)
            elif kind == "key" and state in ("line", "header"):
                self._check_parts(token)
                state = "key" if state == "line" else "header_end"
            elif token == "=" and state == "key":
                self._count()
                state = "value"
            elif token == "[" and state == "line" and not self.stack:
                state = "header"
                pos += text.startswith("[", pos)  # `[[`: an array of tables
            elif token == "]" and state == "header_end":
                self._count()
                state = "after"
                pos += text.startswith("]", pos)
            elif token == "}" and state == "line" and self.stack and self.stack[-1] == "{":
                self.stack.pop()  # `{}`: an empty inline table
                state = "value"
            else:
                return  # no TOML (a stray bracket, an empty key, text after a header)

    def _value_punct(self, token: str) -> str:
        """The state after `[`, `]`, `{`, `}` or `,` in a value."""
        if token in "[{":
            self.stack.append(token)
            if len(self.stack) > self.limits.max_nesting:
                raise TomlTextError(f"line {self.line}: expected arrays and inline tables "
                                    f"nested at most {self.limits.max_nesting} deep, got more")
            return "line" if token == "{" else "value"
        if token == ",":
            self._count()
            return "line" if self.stack and self.stack[-1] == "{" else "value"
        opening = "[" if token == "]" else "{"
        if not self.stack or self.stack[-1] != opening:
            return _STOP  # unbalanced: tomllib's error
        self.stack.pop()
        return "value"

    def _check_parts(self, key: str) -> None:
        quoted = '"' in key or "'" in key
        parts = len(_PARTS.findall(key)) if quoted else key.count(".") + 1
        if parts > self.limits.max_key_parts:
            raise TomlTextError(f"line {self.line}: expected a key of at most "
                                f"{self.limits.max_key_parts} dotted parts, got {parts}")

    def _count(self) -> None:
        self.entries += 1
        if self.entries > self.limits.max_entries:
            raise TomlTextError(f"line {self.line}: expected at most {self.limits.max_entries} "
                                "keys, table headers and array items in all, got more")
