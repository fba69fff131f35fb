"""The one closed loop: step a mission until its stop rule, telling observers about each step.

The headless run, the benchmark, the experiment (and sweeps) and the app's tick all drive a
mission through `drive` / `advance` with a `StopRule`, and whatever watches the run (the run
writer, a progress bar, the summary metrics, a benchmark's collector, a recorder) is an observer.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from sar_viz.record import MissionView, SteerableMission, StepRecord


class StepObserver(Protocol):
    """Anything that watches a mission run; every method is optional in spirit (may do nothing)."""

    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        """Called once with the step-0 record (the mission as reset)."""

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        """Called after every step with its record."""

    def on_end(self, mission: MissionView, interrupted: bool) -> None:
        """Called once when the loop stops (also when it stops on an exception)."""


class Observer:
    """A `StepObserver` that does nothing: subclass it and override what you need."""

    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        pass

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        pass

    def on_end(self, mission: MissionView, interrupted: bool) -> None:
        pass


@dataclass(frozen=True)
class StopRule:
    """When a run stops: at `max_steps`, or once the mission is complete but not before
    `min_steps` (the experiment steps on past completion so its 200-step comparisons are
    measured; the benchmark never stops early: `min_steps = max_steps`)."""

    max_steps: int
    """Step limit."""
    min_steps: int = 0
    """Keep stepping past completion until this step."""

    @classmethod
    def of(cls, mission: MissionView, steps: int | None = None, min_steps: int = 0) -> StopRule:
        """`steps` (default: the scenario's `mission.max_steps`) as the limit."""
        return cls(steps or mission.scenario.mission.max_steps, min_steps)

    @classmethod
    def fixed(cls, steps: int) -> StopRule:
        """Exactly `steps` steps, complete or not."""
        return cls(steps, steps)

    def finished(self, mission: MissionView) -> bool:
        step = mission.step_index
        return step >= self.max_steps or (mission.complete and step >= self.min_steps)


def advance(mission: SteerableMission, observers: Sequence[StepObserver]) -> StepRecord:
    """One step, and every observer told about it."""
    record = mission.step()
    for observer in observers:
        observer.on_step(mission, record)
    return record


def drive(mission: SteerableMission, rule: StopRule, observers: Sequence[StepObserver] = (),
          interrupted: threading.Event | None = None) -> bool:
    """Run from the mission's current state (as reset: its `initial_record` starts the
    observers) until `rule` says it is finished or `interrupted` is set between two steps.
    Returns whether it was interrupted."""
    for observer in observers:
        observer.on_start(mission, mission.initial_record)
    stopped = False
    try:
        while not rule.finished(mission):
            if interrupted is not None and interrupted.is_set():
                stopped = True
                break
            advance(mission, observers)
    except BaseException:
        for observer in observers:
            observer.on_end(mission, True)
        raise
    for observer in observers:
        observer.on_end(mission, stopped)
    return stopped
