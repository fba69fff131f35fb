"""A run's summary metrics, computed in one place: an observer of the loop (`sar_viz.loop`).

The run directory's summary.json (`report.RunWriter`), the experiment's and sweep's rows and the
benchmark all read their figures from `MissionMetrics`, so "terrain-std reduction after 200
steps" or "mean lateral slope" mean the same thing everywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sar_viz.config import Scenario
from sar_viz.enums import SubjectStatus
from sar_viz.kinds import profile
from sar_viz.loop import Observer
from sar_viz.record import ConflictCounts, MissionView, StepRecord
from sar_viz.timing import p50_p99

COMPARISON_STEPS = 200
"""The paper compares average belief and terrain std over the first 200 steps (Fig. 5a, d)."""


@dataclass
class SubjectOutcome:
    found_step: int | None = None
    picked_up_step: int | None = None
    rescued_step: int | None = None
    rescued_by: str | None = None
    """`quadrotor` or `biped`."""
    unsatisfiable: bool = False


@dataclass
class MissionMetrics(Observer):
    """Collects what the summaries need from each record; the properties derive the figures."""

    scenario: Scenario
    belief: list[float] = field(default_factory=list)
    """Average belief at steps 0, 1, ... (the paper's Fig. 5a)."""
    terrain_std: list[float] = field(default_factory=list)
    """Average terrain std [m] at steps 0, 1, ... (Fig. 5d)."""
    tick_ms: list[float] = field(default_factory=list)
    """Whole-tick wall time of steps 1, 2, ... [ms]."""
    lateral_slopes: dict[str, list[float]] = field(default_factory=dict)
    """|lateral slope| under each walking robot at steps 1, 2, ... (Fig. 5b)."""
    search_lateral_slopes: list[float] = field(default_factory=list)
    """|lateral slope| under the walking robots at the steps (1, 2, ...) on which their task is a
    search task, pooled: where the traversability score S_t acts (paper Eq. 13)."""
    subjects: dict[str, SubjectOutcome] = field(default_factory=dict)
    conflicts: ConflictCounts = ConflictCounts()
    """The search policy's conflicts summed over the mission (paper Sec. V-A2)."""
    steps_run: int = 0
    complete_step: int | None = None
    """First step at which the mission was complete."""
    complete_at_end: bool = False
    """The last record said the mission is complete (a viewer may have re-opened it)."""

    def __post_init__(self) -> None:
        self.lateral_slopes = {r.id: [] for r in self.scenario.robots
                               if profile(r.kind).walks_on_terrain}
        self.subjects = {s.id: SubjectOutcome() for s in self.scenario.subjects}
        self._search_tasks = {t.name for t in self.scenario.tasks if t.behaviour == "search"}

    # -- observing ------------------------------------------------------------------------------
    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        self.add(record)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        self.add(record)

    def add(self, record: StepRecord) -> None:
        self.steps_run = record.step
        self.belief.append(record.metrics.avg_belief)
        self.terrain_std.append(record.metrics.avg_terrain_std)
        self.conflicts = self.conflicts + record.conflicts
        for s in record.subjects:
            out = self.subjects[s.id]
            if s.status != SubjectStatus.UNKNOWN and out.found_step is None:
                out.found_step = record.step
            if s.status in (SubjectStatus.CARRIED, SubjectStatus.RESCUED) \
                    and out.picked_up_step is None:
                out.picked_up_step = record.step
            if s.status == SubjectStatus.RESCUED and out.rescued_step is None:
                out.rescued_step, out.rescued_by = record.step, s.rescued_by
            out.unsatisfiable = s.status == SubjectStatus.UNSATISFIABLE
        if record.step > 0:
            self.tick_ms.append(record.stage_ms.get("tick", 0.0))
            for robot in record.robots:
                if robot.id in self.lateral_slopes:
                    self.lateral_slopes[robot.id].append(abs(robot.lateral_slope))
                    if robot.task in self._search_tasks:
                        self.search_lateral_slopes.append(abs(robot.lateral_slope))
        if record.mission_complete and self.complete_step is None:
            self.complete_step = record.step
        self.complete_at_end = record.mission_complete

    # -- figures --------------------------------------------------------------------------------
    @staticmethod
    def _reduction(curve: list[float], step: int) -> float | None:
        if len(curve) <= step or not curve[0]:
            return None
        return (curve[0] - curve[step]) / curve[0]

    def std_reduction(self) -> float | None:
        """(initial - final) / initial of the average terrain std."""
        return self._reduction(self.terrain_std, len(self.terrain_std) - 1) if self.terrain_std \
            else None

    def std_reduction_at(self, step: int = COMPARISON_STEPS) -> float | None:
        """Reduction of the average terrain std after `step` steps; None if not reached."""
        return self._reduction(self.terrain_std, step)

    def curve(self, values: list[float], n: int = COMPARISON_STEPS + 1) -> list[float]:
        """The first n values; a run cut short before n is padded with its last value."""
        return (values + [values[-1]] * n)[:n] if values else [math.nan] * n

    def std_reduction_comparison(self) -> float:
        """The paper's figure: reduction after 200 steps (a shorter run: at its end)."""
        s = self.curve(self.terrain_std)
        return float((s[0] - s[-1]) / s[0]) if s[0] else math.nan

    def mean_belief_comparison(self) -> float:
        """Mean average belief over steps 1..200 (Fig. 5a's area under the curve)."""
        return float(np.mean(self.curve(self.belief)[1:]))

    def mean_abs_lateral_slope(self) -> dict[str, float | None]:
        """Per walking robot, over its steps (None, not NaN, for one that never stepped)."""
        return {rid: (float(np.mean(v)) if v else None) for rid, v in self.lateral_slopes.items()}

    def pooled_lateral_slope(self) -> float:
        """Mean |lateral slope| over every walking robot's steps."""
        pooled = [x for v in self.lateral_slopes.values() for x in v]
        return float(np.mean(pooled)) if pooled else math.nan

    def search_lateral_slope(self) -> float | None:
        """Mean |lateral slope| under the walking robots while they search (None: never)."""
        v = self.search_lateral_slopes
        return float(np.mean(v)) if v else None

    def rescued_by(self, subject_id: str) -> str | None:
        return self.subjects[subject_id].rescued_by

    def tick_p50_p99(self) -> tuple[float, float]:
        return p50_p99(self.tick_ms)

    def subject_dicts(self) -> dict[str, dict[str, Any]]:
        return {sid: {"found_step": o.found_step, "picked_up_step": o.picked_up_step,
                      "rescued_step": o.rescued_step,
                      "rescued_by": o.rescued_by, "unsatisfiable": o.unsatisfiable}
                for sid, o in self.subjects.items()}
