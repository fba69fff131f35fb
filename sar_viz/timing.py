"""Timing: one helper for the stages of a tick (`with clock("mpc"): ...`), one timing summary."""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import numpy as np


class StageClock:
    """Wall time of each named stage of one tick, and of the whole tick [ms]."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t0 = time.perf_counter()

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        t = time.perf_counter()
        try:
            yield
        finally:
            self.ms[stage] = (time.perf_counter() - t) * 1e3

    def total_ms(self) -> float:
        """Since the clock was made."""
        return (time.perf_counter() - self._t0) * 1e3


def p50_p99(samples_ms: Sequence[float]) -> tuple[float, float]:
    """(p50, p99) of timings in ms, the one way every benchmark and report summarizes them;
    NaN for no samples."""
    if len(samples_ms) == 0:
        return float("nan"), float("nan")
    a = np.asarray(samples_ms, dtype=float)
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def p50_p99_dict(samples_ms: Sequence[float]) -> dict[str, float]:
    """{"p50_ms": .., "p99_ms": ..}, the shape `sar-viz bench --json` prints."""
    p50, p99 = p50_p99(samples_ms)
    return {"p50_ms": p50, "p99_ms": p99}
