"""The one way every benchmark and report summarizes timings: median and 99th percentile."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def p50_p99(samples_ms: Sequence[float]) -> tuple[float, float]:
    """(p50, p99) of timings in ms; NaN for no samples."""
    if len(samples_ms) == 0:
        return float("nan"), float("nan")
    a = np.asarray(samples_ms, dtype=float)
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def p50_p99_dict(samples_ms: Sequence[float]) -> dict[str, float]:
    """{"p50_ms": .., "p99_ms": ..}, the shape `sar-viz bench --json` prints."""
    p50, p99 = p50_p99(samples_ms)
    return {"p50_ms": p50, "p99_ms": p99}
