"""Stop signals: SIGINT / SIGTERM / SIGHUP end a headless run after its current step, and a
sweep after its current outcome, instead of wherever they land."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["STOP_SIGNALS", "Interrupt", "stop_signals"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""Signals that end a headless run after the current step (Ctrl-C, a scheduler's kill, a closed
terminal)."""


class Interrupt(threading.Event):
    """Set by a stop signal; remembers which one (for the summary and the exit status)."""

    signum: int | None = None

    @property
    def signal_name(self) -> str | None:
        return signal.Signals(self.signum).name if self.signum is not None else None

    @property
    def exit_status(self) -> int:
        """128 + the signal's number, the shell's convention (SIGINT 130, SIGTERM 143)."""
        return 128 + (self.signum or 0)


@contextmanager
def stop_signals() -> Iterator[Interrupt]:
    """SIGINT / SIGTERM / SIGHUP set a flag that a loop checks between steps (or a sweep between
    outcomes), instead of raising wherever it lands: IPOPT catches the interrupt inside a solve
    and reports a failed solve, which would turn a Ctrl-C into a fallback step and a run that
    claims it finished. Off the main thread (no signal handlers there) the flag never sets."""
    flag = Interrupt()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        if flag.signum is None:
            flag.signum = signum
        flag.set()

    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield flag
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
