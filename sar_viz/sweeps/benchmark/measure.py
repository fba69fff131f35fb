"""A benchmark run: one (scenario, method, seed) mission measured from its StepRecords.

Every figure is what the simulator recorded, never a planner's own account: the step of the
first `found` event, the first step whose record says the mission is complete, the robots'
recorded positions (path lengths), the true lateral slope under each biped while its task is a
search task, and each tick's wall time. A run stops once the mission is complete (unlike a
sweep's, which steps on to step 200): distances and slopes are those of the mission itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from sar_viz.config import Scenario
from sar_viz.enums import EventKind, RobotKind, SubjectStatus
from sar_viz.loop import Observer, StopRule, drive
from sar_viz.mission import Mission
from sar_viz.record import MissionView, StepRecord
from sar_viz.sweeps.engine import Task
from sar_viz.sweeps.table import TRAILING_COLUMNS
from sar_viz.timing import p50_p99

__all__ = ["AXIS_COLUMNS", "RUN_COLUMNS", "TABLE_COLUMNS", "RunFigures", "RunObserver",
           "run_method"]

AXIS_COLUMNS = ("scenario", "search", "motion")
"""A run's cell in runs.csv (with `seed`: its key)."""


@dataclass(frozen=True)
class RunFigures:
    """A run's row of runs.csv (besides its key and the engine's run_s, worker, error)."""

    steps_run: int
    """Steps the run took: until the mission was complete, or the suite's step limit."""
    mission_complete: bool
    """Every subject was rescued (the record's `mission_complete`)."""
    complete_step: int | None
    """The step whose record first said the mission is complete: all rescued."""
    first_found_step: int | None
    """The step of the first `found` event (None: nobody was found)."""
    subjects_found: int
    """Subjects with a `found` event."""
    subjects_rescued: int
    """Subjects whose recorded status is `rescued` at the end."""
    lateral_slope_search: float
    """Mean |lateral slope| [m/m] of the true terrain under the bipeds over the steps (from
    step 1) on which their task was a search task, pooled over bipeds; NaN without such."""
    distance_walked_per_biped_m: float
    """Length of the bipeds' recorded CoM paths (3-D, step to step) over the run, divided by
    the number of bipeds [m]; NaN without bipeds."""
    distance_flown_per_quad_m: float
    """The same for the quadrotors' body paths [m]; NaN without quadrotors."""
    tick_p50_ms: float
    """Median whole-tick wall time over steps 1.. [ms] (a timing: not reproducible)."""
    policy_errors: int
    """`policy_error` events: steps on which a search or motion policy failed."""


RUN_COLUMNS = tuple(f.name for f in fields(RunFigures))
TABLE_COLUMNS = (*AXIS_COLUMNS, "seed", *RUN_COLUMNS, *TRAILING_COLUMNS)
"""runs.csv's columns, in order."""


class RunObserver(Observer):
    """Collects a run's figures from each StepRecord (the step-0 record included)."""

    def __init__(self, scenario: Scenario) -> None:
        self.search_tasks = {t.name for t in scenario.tasks
                             if t.behaviour == "search"}
        self.kind: dict[str, str] = {r.id: r.kind for r in scenario.robots}
        self.path_m = {r.id: 0.0 for r in scenario.robots}
        self.last_m: dict[str, np.ndarray] = {}
        self.search_slopes: list[float] = []
        self.tick_ms: list[float] = []
        self.found: set[str] = set()
        self.rescued: set[str] = set()
        self.first_found_step: int | None = None
        self.complete_step: int | None = None
        self.steps_run = 0
        self.policy_errors = 0

    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        self.add(record)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        self.add(record)

    def add(self, record: StepRecord) -> None:
        self.steps_run = record.step
        for event in record.events:
            if event.kind == EventKind.FOUND:
                if self.first_found_step is None:
                    self.first_found_step = event.step
                if event.subject_id is not None:
                    self.found.add(event.subject_id)
            elif event.kind == EventKind.POLICY_ERROR:
                self.policy_errors += 1
        self.rescued = {s.id for s in record.subjects if s.status == SubjectStatus.RESCUED}
        for robot in record.robots:
            position = np.asarray(robot.position_m, float)
            last = self.last_m.get(robot.id)
            if last is not None:
                self.path_m[robot.id] += float(np.linalg.norm(position - last))
            self.last_m[robot.id] = position
            if record.step > 0 and self.kind[robot.id] == RobotKind.BIPED \
                    and robot.task in self.search_tasks:
                self.search_slopes.append(abs(robot.lateral_slope))
        if record.step > 0:
            self.tick_ms.append(record.stage_ms.get("tick", math.nan))
        if record.mission_complete and self.complete_step is None:
            self.complete_step = record.step

    def _per_robot(self, kind: RobotKind) -> float:
        paths = [d for rid, d in self.path_m.items() if self.kind[rid] == kind]
        return float(np.mean(paths)) if paths else math.nan

    def figures(self) -> RunFigures:
        return RunFigures(
            steps_run=self.steps_run,
            mission_complete=self.complete_step is not None,
            complete_step=self.complete_step,
            first_found_step=self.first_found_step,
            subjects_found=len(self.found),
            subjects_rescued=len(self.rescued),
            lateral_slope_search=(float(np.mean(self.search_slopes)) if self.search_slopes
                                  else math.nan),
            distance_walked_per_biped_m=self._per_robot(RobotKind.BIPED),
            distance_flown_per_quad_m=self._per_robot(RobotKind.QUADROTOR),
            tick_p50_ms=p50_p99(self.tick_ms)[0],
            policy_errors=self.policy_errors,
        )


def run_method(task: Task) -> RunFigures:
    """A benchmark run (on whatever process runs it): the task's mission, its scenario carrying
    the method as `[planner] search / motion`, until complete or the step limit."""
    scenario = task.cell.scenario
    mission = Mission(scenario, seed=task.seed, options=task.cell.options)
    try:
        observer = RunObserver(scenario)
        drive(mission, StopRule(task.steps), [observer])
        return observer.figures()
    finally:
        mission.close()
