"""Benchmarks that print figures (run by `sar-viz bench`); never timed tests.

Each module exposes `run(quick: bool = False) -> dict` of figures and prints nothing.
"""

from __future__ import annotations

import importlib
from typing import Any

COMPONENTS = {
    "gp": "sar_viz.benchmarks.gp",
    "auction": "sar_viz.benchmarks.auction",
    "mpc": "sar_viz.benchmarks.mpc",
    "scene": "sar_viz.app.bench.scene",  # the app layer is the only one that may import viser
}


def run_components(quick: bool = False) -> dict[str, dict[str, Any]]:
    """Run every component benchmark; a failing one reports its error instead of its figures."""
    results: dict[str, dict[str, Any]] = {}
    for name, module_name in COMPONENTS.items():
        try:
            module = importlib.import_module(module_name)
            results[name] = module.run(quick=quick)
        except Exception as exc:  # a broken benchmark must not hide the others' figures
            results[name] = {"error": f"{type(exc).__name__}: {exc}"}
    return results
