"""Benchmarks that print figures (run by `sar-viz bench`); never timed tests.

Each module exposes `run(quick: bool = False) -> dict` of figures and prints nothing.
"""

from __future__ import annotations

import importlib

COMPONENTS = ("gp", "auction", "mpc", "scene")


def run_components(quick: bool = False) -> dict[str, dict]:
    """Run every component benchmark; a failing one reports its error instead of its figures."""
    results: dict[str, dict] = {}
    for name in COMPONENTS:
        try:
            module = importlib.import_module(f"sar_viz.benchmarks.{name}")
            results[name] = module.run(quick=quick)
        except Exception as exc:  # a broken benchmark must not hide the others' figures
            results[name] = {"error": f"{type(exc).__name__}: {exc}"}
    return results
