"""Benchmarks that print figures (run by `sar-viz bench`); never timed tests.

Each module exposes `run(quick: bool = False) -> dict` of figures and prints nothing.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

COMPONENTS = {
    "gp": "sar_viz.benchmarks.gp",
    "auction": "sar_viz.benchmarks.auction",
    "mpc": "sar_viz.benchmarks.mpc",
}
"""The mission's component benchmarks. The scene's (`sar_viz.app.bench.scene`) is in the app,
the only layer that may import viser; `sar-viz bench` adds it (`run_components(extra=...)`)."""


def run_components(quick: bool = False, extra: Mapping[str, str] | None = None
                   ) -> dict[str, dict[str, Any]]:
    """Run every component benchmark (`COMPONENTS`, then `extra`: name -> module with
    `run(quick)`); a failing one reports its error instead of its figures."""
    results: dict[str, dict[str, Any]] = {}
    for name, module_name in {**COMPONENTS, **(extra or {})}.items():
        try:
            module = importlib.import_module(module_name)
            results[name] = module.run(quick=quick)
        except Exception as exc:  # a broken benchmark must not hide the others' figures
            results[name] = {"error": f"{type(exc).__name__}: {exc}"}
    return results
