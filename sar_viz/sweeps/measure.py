"""A sweep run: one (cell, seed) measured into its row figures, on whatever process runs it.

A run's figures come from `summary.MissionMetrics` (their one definition) and depend only on
(scenario, cell, seed).

A process keeps the mission of its last run and resets it for the next run of the same
scenario and options (`Mission.reset` gives what a new mission gives, to the bit: the tests'
reset test): the planner, with the MPC's block solvers and their layouts, is built once for
consecutive runs of one cell, not for every run (~0.5 s of a paper_default run's ~6 s).
"""

from __future__ import annotations

import pickle
import threading
from dataclasses import dataclass

from sar_viz.config import Scenario
from sar_viz.loop import StopRule, drive
from sar_viz.mission import Mission, MissionOptions
from sar_viz.summary import COMPARISON_STEPS, MissionMetrics
from sar_viz.sweeps.engine import Task

__all__ = ["METRIC_COLUMNS", "RunMetrics", "measure", "run_cell"]

METRIC_COLUMNS = ("steps_run", "mission_complete", "complete_step", "mean_belief_200",
                  "std_reduction_200", "mean_lateral_slope", "mean_lateral_slope_search",
                  "conflicts_same_target", "conflicts_crossing", "conflicts_resolved",
                  "conflict_rounds", "s1_rescued_by", "tick_p50_ms")
"""A run's figures in the table, in order (RunMetrics' fields)."""


@dataclass(frozen=True)
class RunMetrics:
    """A run's row figures, read from `MissionMetrics` (their one definition)."""

    steps_run: int
    """Steps the run took (it stops when complete, but not before step 200)."""
    mission_complete: bool
    """The mission was complete at some step (`complete_step` is not None)."""
    complete_step: int | None
    """First step at which the mission was complete."""
    mean_belief_200: float
    """Mean average belief over steps 1..200 (Fig. 5a)."""
    std_reduction_200: float
    """Reduction of the average terrain std after 200 steps (Fig. 5d)."""
    mean_lateral_slope: float
    """Mean |lateral slope| over every biped's steps (Fig. 5b)."""
    mean_lateral_slope_search: float | None
    """...over the steps on which they searched, where S_t acts (None: they never did)."""
    conflicts_same_target: int
    """Pairs whose bids named the same candidate, over the run (`ConflictCounts`)."""
    conflicts_crossing: int
    """Pairs whose bids' segments crossed on different candidates."""
    conflicts_resolved: int
    """Pairs the consensus phase re-assigned."""
    conflict_rounds: int
    """Consensus rounds run."""
    s1_rescued_by: str | None
    """Who rescued the scenario's first subject: quadrotor, biped or nobody (None)."""
    tick_p50_ms: float
    """Median whole-tick wall time [ms] (a timing: not reproducible)."""

    @classmethod
    def of(cls, metrics: MissionMetrics, scenario: Scenario) -> RunMetrics:
        return cls(
            steps_run=metrics.steps_run,
            mission_complete=metrics.complete_step is not None,
            complete_step=metrics.complete_step,
            mean_belief_200=metrics.mean_belief_comparison(),
            std_reduction_200=metrics.std_reduction_comparison(),
            mean_lateral_slope=metrics.pooled_lateral_slope(),
            mean_lateral_slope_search=metrics.search_lateral_slope(),
            conflicts_same_target=metrics.conflicts.same_target,
            conflicts_crossing=metrics.conflicts.crossing,
            conflicts_resolved=metrics.conflicts.resolved,
            conflict_rounds=metrics.conflicts.rounds,
            s1_rescued_by=metrics.rescued_by(scenario.subjects[0].id),
            tick_p50_ms=metrics.tick_p50_p99()[0],
        )


def measure(scenario: Scenario, options: MissionOptions, seed: int, steps: int) -> MissionMetrics:
    """One mission with the loop every run uses: stop when complete or at `steps`, but step
    on past completion until step 200 so the paper's 200-step comparisons are measured, not
    padded (everyone searches once the subjects are home)."""
    mission = _mission(scenario, options, seed)
    metrics = MissionMetrics(scenario)
    try:
        drive(mission, StopRule(steps, min_steps=COMPARISON_STEPS), [metrics])
    except BaseException:
        _kept.mission, _kept.key = None, None  # a run that failed leaves nothing to reuse
        raise
    return metrics


_kept = threading.local()
"""This thread's last mission (`.mission`) and the pickle of its (scenario, options) (`.key`):
a threaded worker's runs never share a mission, and a thread's mission goes with it."""


def _mission(scenario: Scenario, options: MissionOptions, seed: int) -> Mission:
    """A mission of `scenario` and `options` at its start with `seed`: the last run's, reset,
    when it was of the same scenario and options (compared by their pickles, so a scenario
    that differs in any value gets a new mission), else a new one, kept for the next run."""
    key = pickle.dumps((scenario, options))
    mission: Mission | None = getattr(_kept, "mission", None)
    if mission is not None and _kept.key == key:
        mission.reset(seed)
        return mission
    if mission is not None:
        mission.close()
    _kept.mission, _kept.key = None, None  # a failed build keeps nothing
    mission = Mission(scenario, seed=seed, options=options)
    _kept.mission, _kept.key = mission, key
    return mission


def run_cell(task: Task) -> RunMetrics:
    """A sweep run: the task's mission measured into its row figures."""
    scenario = task.cell.scenario
    return RunMetrics.of(measure(scenario, task.cell.options, task.seed, task.steps), scenario)
