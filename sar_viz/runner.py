"""Headless runs: one mission into a run directory, and the whole-tick benchmark.

File writing is delegated to `sar_viz.report`; this module only drives the mission.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from sar_viz.benchmarks.stats import p50_p99_dict
from sar_viz.config import Scenario
from sar_viz.mission import STAGES, Mission, MissionOptions
from sar_viz.report import RunSummary, RunWriter, write_plots
from sar_viz.scenario import scenario_to_toml


class Progress:
    """A one-line progress bar on stderr (only when stderr is a terminal)."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled = total, enabled
        self._t0 = time.perf_counter()
        self._last = 0.0

    def update(self, step: int, note: str = "") -> None:
        now = time.perf_counter()
        if not self.enabled or (now - self._last < 0.1 and step < self.total):
            return
        self._last = now
        frac = min(1.0, step / max(1, self.total))
        bar = "#" * int(30 * frac)
        rate = step / max(1e-9, now - self._t0)
        sys.stderr.write(f"\r[{bar:<30}] {step}/{self.total} {rate:5.1f} steps/s {note:<30}")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


@contextmanager
def _interrupt_flag() -> Iterator[threading.Event]:
    """Ctrl-C sets a flag that the loop checks between steps, instead of raising wherever it
    lands: IPOPT catches the interrupt inside a solve and reports a failed solve, which would
    turn a Ctrl-C into a fallback step and a run that claims it finished."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    previous = signal.signal(signal.SIGINT, lambda *_: flag.set())
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)


def run_mission(scenario: Scenario, seed: int, options: MissionOptions, out: Path,
                steps: int | None = None, progress: bool = True,
                plots: bool = True) -> RunSummary:
    """Run until the mission completes or `steps` (default: the scenario's `max_steps`);
    rows are written as the run goes, and Ctrl-C ends it after the current step."""
    limit = steps or scenario.mission.max_steps
    bar = Progress(limit, enabled=progress and sys.stderr.isatty())
    with _interrupt_flag() as interrupted:
        writer = RunWriter(out, scenario, scenario_to_toml(scenario), seed, options.as_dict())
        try:
            mission = Mission(scenario, seed=seed, options=options)
            writer.write(mission.initial_record)
            while mission.step_index < limit and not mission.complete and not interrupted.is_set():
                record = mission.step()
                writer.write(record)
                found = sum(s.status != "unknown" for s in record.subjects)
                rescued = sum(s.status == "rescued" for s in record.subjects)
                bar.update(record.step, f"found {found} rescued {rescued}")
        finally:
            bar.close()
            summary = writer.close(interrupted=interrupted.is_set())
        if plots and not interrupted.is_set():
            write_plots(out)
    return summary


def bench_mission(scenario: Scenario, steps: int = 200, seed: int | None = None) -> dict:
    """Run `steps` headless and report p50/p99 of each stage and of the whole tick."""
    t_start = time.perf_counter()
    mission = Mission(scenario, seed=seed)
    build_s = time.perf_counter() - t_start
    per_stage: dict[str, list[float]] = {s: [] for s in STAGES}
    ticks: list[float] = []
    t_run = time.perf_counter()
    n_points = 0
    # Keep stepping after the mission completes (everyone searches): the figures are per tick.
    for _ in range(steps):
        record = mission.step()
        for stage in STAGES:
            per_stage[stage].append(record.stage_ms.get(stage, 0.0))
        ticks.append(record.stage_ms["tick"])
        n_points = record.metrics.n_terrain_points
    run_s = time.perf_counter() - t_run
    result = {
        "scenario": scenario.name,
        "steps": len(ticks),
        "build_s": build_s,
        "stages": {s: p50_p99_dict(v) for s, v in per_stage.items()},
        "tick": p50_p99_dict(ticks),
        "n_terrain_points": n_points,
        "steps_per_s": len(ticks) / run_s if run_s > 0 else 0.0,
        "mission_complete": mission.complete,
    }
    if len(ticks) >= 200:
        early = float(np.median(ticks[90:110]))
        late = float(np.median(ticks[-20:]))
        result["tick_p50_ms_at_100"] = early
        result["tick_p50_ms_at_end"] = late
        result["tick_growth_ratio"] = late / early if early > 0 else float("nan")
    return result
