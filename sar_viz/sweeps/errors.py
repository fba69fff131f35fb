"""The errors of sweeps and experiments: a file that cannot be used, a run with nothing to say."""

from __future__ import annotations

from sar_viz.scenario import ScenarioError

__all__ = ["ExperimentError", "SweepError"]


class SweepError(ScenarioError):
    """A sweep file, cell or table that cannot be used: `<file>: <key>: <what is wrong>`."""


class ExperimentError(RuntimeError):
    """An experiment or sweep that ran but has nothing to report; the message is one line."""
