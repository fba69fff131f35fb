"""Headless runs: one mission into a run directory, and the whole-tick benchmark.

Both drive the mission with the one loop (`sar_viz.loop`); the run directory is written by
`sar_viz.runs.rundir` (and the state log by `sar_viz.runs.statelog`).
"""

from __future__ import annotations

import resource
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sar_viz.config import Scenario
from sar_viz.enums import EventKind, SubjectStatus
from sar_viz.loop import Observer, StopRule, drive
from sar_viz.mission import STAGES, Mission, MissionOptions
from sar_viz.planner.policies.protocol import PolicyError
from sar_viz.record import MissionView, StepRecord
from sar_viz.runs.command_log import CommandLogWriter
from sar_viz.runs.figures import PlotOptions
from sar_viz.runs.progress import ProgressBar, ProgressSetting
from sar_viz.runs.rundir import RunSummary, RunWriter
from sar_viz.runs.statelog import StateRecorder
from sar_viz.runs.steering import ApplyCommands, CommandEvents, CommandSchedule, ScheduledCommand
from sar_viz.runs.stop import STOP_SIGNALS, Interrupt, stop_signals
from sar_viz.scenario import scenario_to_toml
from sar_viz.timing import p50_p99_dict

# STOP_SIGNALS, Interrupt and stop_signals live in sar_viz.runs.stop; importable from here too
__all__ = ["STOP_SIGNALS", "Interrupt", "Progress", "WriteRows", "bench_mission", "peak_rss_mb",
           "StopOnPolicyError", "run_mission", "stop_signals"]

DEFAULT_PLOTS = PlotOptions()
"""`run_mission`'s plots/ (PNG at 300 dpi and PDF); None draws none."""


class Progress(Observer):
    """A run's progress bar (`sar_viz.runs.progress`): steps done out of the step limit, the
    steps per second, the ETA, and how many subjects are found and rescued."""

    def __init__(self, total: int, setting: ProgressSetting) -> None:
        self.bar = ProgressBar(total, "step", setting)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        found = sum(s.status != SubjectStatus.UNKNOWN for s in record.subjects)
        rescued = sum(s.status == SubjectStatus.RESCUED for s in record.subjects)
        self.bar.update(record.step, f"found {found} rescued {rescued}")

    def on_end(self, mission: MissionView, interrupted: bool) -> None:
        self.bar.close()


def run_mission(scenario: Scenario, seed: int, options: MissionOptions, out: Path,
                steps: int | None = None, progress: ProgressSetting = True,
                plots: PlotOptions | None = DEFAULT_PLOTS, overwrite: bool = False,
                record: bool = True,
                commands: Sequence[ScheduledCommand] = (),
                mpc_processes: int = 1) -> RunSummary:
    """Run until the mission completes or `steps` (default: the scenario's `max_steps`);
    rows (and, with `record`, the state log `statelog.bin` a replay reads) are written as the
    run goes, and a stop signal (SIGINT, SIGTERM, SIGHUP) ends it after the current step with
    the summary saying so. `out` must not hold an earlier run unless `overwrite`
    (rundir.RunDirError). `progress`: a bar on stderr if it is a terminal ("always": even if
    not; False: none). `plots`: the formats and resolution of plots/ (None: no plots).

    `commands` steer the run as a viewer did: each is given to the mission right before its
    step (`steering.ApplyCommands`), appears as a `command` event of that step, and the
    schedule is written to `out/commands.jsonl`; a command the mission refuses ends the run
    with a SteeringError. `mpc_processes` as in `Mission.on_processes` (2: the MPC's second
    lane and a large map's belief in helper processes; the same rows either way)."""
    schedule = CommandSchedule(commands)
    with stop_signals() as interrupted:
        writer = RunWriter(out, scenario, scenario_to_toml(scenario), seed, options.as_dict(),
                           overwrite=overwrite, plots=plots)
        writers: list[Observer] = [WriteRows(writer)]
        recorder: StateRecorder | None = None
        mission: Mission | None = None
        failures = StopOnPolicyError(interrupted)
        try:
            if len(schedule):
                log = CommandLogWriter(out)
                for entry in schedule.entries:
                    log.write(entry)
                log.close()
            if record:
                recorder = StateRecorder(out, seed, options.as_dict())
                writers.append(recorder)
            mission = Mission.on_processes(scenario, mpc_processes, seed=seed, options=options)
            rule = StopRule.of(mission, steps)
            observers: list[Observer] = [ApplyCommands(mission, schedule),
                                         CommandEvents(writers, schedule),
                                         Progress(rule.max_steps, progress), failures]
            drive(mission, rule, observers, interrupted)
        finally:
            if mission is not None:
                mission.close()  # its MPC helper process, if any
            if recorder is not None:  # already closed by the loop, unless the mission failed
                recorder.close(interrupted=True)
            failure = failures.message
            summary = writer.close(interrupted=interrupted.is_set() or sys.exc_info()[0]
                                   is not None, stop_signal=interrupted.signal_name,
                                   stop_reason=None if failure is None
                                   else f"{POLICY_ERROR}: {failure}")
    if failure is not None:
        raise PolicyError(f"{failure} (at step {failures.step}; the run in {out} ends at that "
                          "step)")
    return summary


POLICY_ERROR = "policy error"


class StopOnPolicyError(Observer):
    """Ends a headless run after the step in which a search or motion policy failed: a run's
    numbers are the method's, and a method that failed has none to give. (The step itself
    completed: the robots kept their targets or stopped, the rows are whole.)"""

    def __init__(self, interrupted: threading.Event) -> None:
        self.interrupted = interrupted
        self.message: str | None = None
        self.step: int | None = None

    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        self.on_step(mission, record)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        failed = next((e for e in record.events if e.kind == EventKind.POLICY_ERROR), None)
        if failed is not None and self.message is None:
            self.message, self.step = failed.message, record.step
            self.interrupted.set()


class WriteRows(Observer):
    """A run writer's rows, one per step (`run` and the app's Record); its owner closes it."""

    def __init__(self, writer: RunWriter) -> None:
        self.writer = writer

    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        self.writer.write(record)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        self.writer.write(record)


class _StageTimes(Observer):
    """The benchmark's collector: every stage's and the whole tick's wall time."""

    def __init__(self) -> None:
        self.stages: dict[str, list[float]] = {s: [] for s in STAGES}
        self.ticks: list[float] = []
        self.n_points = 0

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        for stage in STAGES:
            self.stages[stage].append(record.stage_ms.get(stage, 0.0))
        self.ticks.append(record.stage_ms["tick"])
        self.n_points = record.metrics.n_terrain_points


def bench_mission(scenario: Scenario, steps: int = 200, seed: int | None = None,
                  mpc_processes: int = 1) -> dict[str, Any]:
    """Run `steps` headless and report p50/p99 of each stage and of the whole tick.

    With `mpc_processes=2` a large map's belief also lives in a helper process
    (`Mission.on_processes`). `peak_rss_mb` is this process's peak resident memory
    plus the helpers', if any (an upper bound of them together; each is also reported)."""
    t_start = time.perf_counter()
    mission = Mission.on_processes(scenario, mpc_processes, seed=seed)
    build_s = time.perf_counter() - t_start
    times = _StageTimes()
    t_run = time.perf_counter()
    try:
        # Keep stepping after the mission completes (everyone searches): the figures are per
        # tick.
        drive(mission, StopRule.fixed(steps), [times])
        run_s = time.perf_counter() - t_run
        mpc = mission.planner.mpc  # None: a motion policy that is not the team MPC
        processes = mpc.processes if mpc is not None else 1
        helper_rss = (mpc.helper_peak_rss_mb() if mpc is not None else None) or 0.0
        shapes = mpc.compiled_shapes() if mpc is not None else {}
        solvers = mpc.block_solvers() if mpc is not None else {}
        belief_rss = mission.belief_helper_peak_rss_mb() or 0.0
        belief_helper = mission.belief_helper_pid is not None
    finally:
        mission.close()
    ticks = times.ticks
    result: dict[str, Any] = {
        "scenario": scenario.name,
        "steps": len(ticks),
        "build_s": build_s,
        "stages": {s: p50_p99_dict(v) for s, v in times.stages.items()},
        "tick": p50_p99_dict(ticks),
        "n_terrain_points": times.n_points,
        "steps_per_s": len(ticks) / run_s if run_s > 0 else 0.0,
        "mission_complete": mission.complete,
    }
    if len(ticks) >= 200:
        # growth with the mission's length: steps 100-200 against the last 100 steps
        early = float(np.median(ticks[100:200]))
        late = float(np.median(ticks[-100:]))
        result["tick_p50_ms_at_100"] = early
        result["tick_p50_ms_at_end"] = late
        result["tick_growth_ratio"] = late / early if early > 0 else float("nan")
    result["mpc_processes"] = int(processes)
    # why that many: "as asked", or what `--mpc-processes auto` measured (second_core.py)
    result["mpc_processes_reason"] = (
        getattr(mpc_processes, "reason", "as asked") if processes == int(mpc_processes)
        else f"{int(mpc_processes)} asked; the helper process did not run (see the log)")
    # which block shapes solved compiled (the rest in CasADi's virtual machine), as "n_b+n_q"
    result["mpc_compiled_shapes"] = sorted(f"{b}+{q}" for (b, q), c in shapes.items() if c)
    result["mpc_vm_shapes"] = sorted(f"{b}+{q}" for (b, q), c in shapes.items() if not c)
    # which of them IPOPT solves (under FATROP: blocks of `mpc.ipopt_from_bipeds` bipeds or more)
    result["mpc_ipopt_shapes"] = sorted(f"{b}+{q}" for (b, q), s in solvers.items()
                                        if s == "ipopt")
    result["main_peak_rss_mb"] = peak_rss_mb()
    result["helper_peak_rss_mb"] = helper_rss
    # the belief map in its own process (a large map, two processes asked): its peak memory
    result["belief_process"] = belief_helper
    result["belief_helper_peak_rss_mb"] = belief_rss
    result["peak_rss_mb"] = result["main_peak_rss_mb"] + helper_rss + belief_rss
    return result


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far [MB] (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
