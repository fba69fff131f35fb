"""The one way every benchmark and report summarizes timings (kept here for the benchmarks)."""

from __future__ import annotations

from sar_viz.timing import p50_p99, p50_p99_dict

__all__ = ["p50_p99", "p50_p99_dict"]
