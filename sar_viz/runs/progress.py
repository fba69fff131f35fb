"""The one progress bar of headless work (a run's steps, a sweep's or an experiment's runs).

A `tqdm` bar on stderr with the count, the rate and an ETA. It is shown only where someone
watches: on a terminal, or anywhere when asked for with `"always"` (a batch job's log then gets
one plain line every `LOG_EVERY_S`, not a bar redrawn with carriage returns). Off, it writes
nothing at all.
"""

from __future__ import annotations

import os
import sys
from typing import IO, Any, Literal, TypeAlias

from tqdm import tqdm  # type: ignore[import-untyped]

__all__ = ["LOG_EVERY_S", "ProgressBar", "ProgressSetting", "progress_shown"]

ProgressSetting: TypeAlias = bool | Literal["always"]
"""False: no bar; True: a bar when stderr is a terminal; "always": a bar (or, off a terminal,
periodic lines) even when stderr is a file or a pipe."""
TERMINAL_EVERY_S = 0.1
"""A terminal's bar is redrawn at most this often [s]."""
LOG_EVERY_S = 10.0
"""Off a terminal, a line at most this often [s] (and one at the end)."""
FALLBACK_COLUMNS, FALLBACK_ROWS = 80, 24
"""The size assumed of a terminal that reports none (tqdm draws nothing on a 0 x 0 one)."""


def progress_shown(setting: ProgressSetting) -> bool:
    """Whether a bar with this setting is drawn at all."""
    return setting == "always" or (setting is True and sys.stderr.isatty())


def _columns() -> int:
    try:
        return os.get_terminal_size(sys.stderr.fileno()).columns
    except (OSError, ValueError):
        return 0


class _Lines:
    """A file for tqdm off a terminal: each redraw (`\\r<bar><padding>`) becomes one line, so a
    log reads as a list of states rather than one line of overwritten ones."""

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream

    def write(self, text: str) -> None:
        line = text.lstrip("\r").rstrip()
        if line:
            self.stream.write(line + "\n")

    def flush(self) -> None:
        self.stream.flush()


class ProgressBar:
    """` 25%|##5       | 12/48 [00:40<01:58,  3.31s/run, 1 failed]`: a count done out of a
    total, the time taken, the ETA, the rate and a note.

    `update(done, note)` moves the bar to `done` (a count, not an increment) with a short
    `note` after the rate; `close()` draws the final state and ends the line."""

    def __init__(self, total: int, unit: str, setting: ProgressSetting = True,
                 description: str | None = None) -> None:
        self.total = total
        self._bar: Any = None
        self._terminal = False
        if not progress_shown(setting):
            return
        terminal = self._terminal = sys.stderr.isatty()
        # follow the window's width, unless it has none (a pseudo-terminal of size 0 x 0,
        # where tqdm would draw an empty bar)
        sized = terminal and _columns() > 0
        self._bar = tqdm(
            total=total, unit=unit, desc=description, leave=True, dynamic_ncols=sized,
            ncols=None if sized or not terminal else FALLBACK_COLUMNS,
            nrows=None if sized or not terminal else FALLBACK_ROWS,
            file=sys.stderr if terminal else _Lines(sys.stderr),
            mininterval=TERMINAL_EVERY_S if terminal else LOG_EVERY_S,
        )

    @property
    def shown(self) -> bool:
        """Whether the bar is drawn (and not closed yet)."""
        return self._bar is not None

    def update(self, done: int, note: str = "") -> None:
        bar = self._bar
        if bar is None:
            return
        if note:
            bar.set_postfix_str(note, refresh=False)
        bar.update(done - bar.n)  # redraws only every mininterval

    def close(self) -> None:
        bar = self._bar
        if bar is None:
            return
        if not self._terminal and bar.n == bar.last_print_n:
            bar.leave = False  # a log has the final count's line already: not twice
        bar.close()
        self._bar = None
