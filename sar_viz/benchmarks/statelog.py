"""State log figures: bytes per step by part, and the cost of a random jump (seek).

    python -m sar_viz.benchmarks.statelog [--scenario paper_default] [--steps 1000]
        [--large] [--seeks 300] [--keep DIR]

Records `--steps` steps (past completion: a fixed-length run) with the StateRecorder into a
temporary directory (or `--keep DIR`), then opens the log and times `ReplayMission.seek(k)` plus
everything a viewer reads at k (record, both grids, candidate scores) over random k.
`--large` uses `large_area_scenario()`: 100 x 100 m, 6 bipeds + 6 quadrotors, 2500 candidates.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from sar_viz.config import Scenario
from sar_viz.timing import p50_p99_dict


def large_area_scenario(display_grid: int = 200, max_steps: int = 2000) -> Scenario:
    """A 100 x 100 m mission built from `large_team`: 6 bipeds + 6 quadrotors, T = 2500
    candidates, initial data and hills scaled with the area, a `display_grid`-point terrain
    grid (the size test's stand-in until a `large_area` scenario is bundled)."""
    from sar_viz.scenario import load_scenario, scenario_from_dict, scenario_to_toml

    d: dict[str, Any] = tomllib.loads(scenario_to_toml(load_scenario("large_team")))
    d["name"] = "large_area"
    d["description"] = "100x100 m, 6 bipeds + 6 quadrotors, 2500 candidates (size test)"
    d["map"] = {"size_m": [100.0, 100.0], "rescue_xy_m": [98.0, 98.0]}
    d["terrain"].update(n_random_hills=150, n_random_ridges=12,
                        hills=[{"center_m": [50.0, 50.0], "height_m": 1.4, "width_m": 3.5}])
    d["robots"] = (
        [{"id": f"biped_{i}", "kind": "biped", "start": [1.0, 1.0 + 1.5 * i, 0.0]}
         for i in range(6)]
        + [{"id": f"quad_{i}", "kind": "quadrotor", "start": [2.5, 1.0 + 1.5 * i, 0.0]}
           for i in range(6)])
    d["terrain_gp"] = {"n_initial_samples": 1000, "display_grid": display_grid}
    d["assignment"]["n_candidates"] = 2500
    d["mission"]["max_steps"] = max_steps
    return scenario_from_dict(d, source="<large_area (benchmarks.statelog)>",
                              default_name="large_area")


def record_run(scenario: Scenario, steps: int, out: Path, seed: int | None = None,
               grid_every: int = 1) -> dict[str, Any]:
    """Run `steps` steps with a StateRecorder into `out`: the recorder's own time per step
    (wall and CPU; it includes the display grids the mission computes for it) against the
    tick's."""
    from sar_viz.loop import Observer, StopRule, drive
    from sar_viz.mission import Mission
    from sar_viz.record import MissionView, StepRecord
    from sar_viz.runs.statelog import StateRecorder

    mission = Mission(scenario, seed=seed)
    recorder = StateRecorder(out, mission.seed, mission.options.as_dict(),
                             grid_every=grid_every)
    grid_cpu: list[float] = []
    rec_cpu: list[float] = []
    ticks: list[float] = []

    class Timed(Observer):
        """Asks for the grids first (the mission caches them per version, so the recorder's
        own request is then free): the mission's display-grid cost and the recorder's own cost
        (encode + compress + write) are timed apart, in thread CPU time (on a shared machine
        wall time mostly measures the other processes)."""

        def on_start(self, m: MissionView, record: StepRecord) -> None:
            recorder.on_start(m, record)

        def on_step(self, m: MissionView, record: StepRecord) -> None:
            c = time.thread_time()
            if record.step % grid_every == 0:
                m.terrain_grid()
                m.belief_grid()
            c1 = time.thread_time()
            recorder.on_step(m, record)
            grid_cpu.append(1e3 * (c1 - c))
            rec_cpu.append(1e3 * (time.thread_time() - c1))
            ticks.append(record.stage_ms["tick"])

        def on_end(self, m: MissionView, interrupted: bool) -> None:
            recorder.on_end(m, interrupted)

    t0, c0 = time.perf_counter(), time.process_time()
    drive(mission, StopRule.fixed(steps), [Timed()])
    run_cpu_s = time.process_time() - c0
    return {"run_s": time.perf_counter() - t0, "run_cpu_s": run_cpu_s,
            "cpu_ms_per_step": 1e3 * run_cpu_s / steps, "bytes": recorder.bytes_written,
            "display_grids_cpu": p50_p99_dict(grid_cpu),
            "recorder_cpu": p50_p99_dict(rec_cpu),
            "display_grids_cpu_ms_per_step": float(np.mean(grid_cpu)),
            "recorder_cpu_ms_per_step": float(np.mean(rec_cpu)),
            "tick_wall": p50_p99_dict(ticks)}


def seek_figures(out: Path, n: int, rng: np.random.Generator) -> dict[str, Any]:
    """Open the log and time random jumps (seek + record + grids + scores)."""
    from sar_viz.runs.replay import ReplayMission
    from sar_viz.runs.statelog import read_state_log

    t0 = time.perf_counter()
    log = read_state_log(out)
    open_s = time.perf_counter() - t0
    replay = ReplayMission(log)
    ms: list[float] = []
    cpu_ms: list[float] = []
    for k in rng.integers(log.first_step, log.last_step + 1, size=n):
        t, c = time.perf_counter(), time.thread_time()
        replay.seek(int(k))
        replay.terrain_grid()
        replay.belief_grid()
        replay.candidate_scores()
        ms.append(1e3 * (time.perf_counter() - t))
        cpu_ms.append(1e3 * (time.thread_time() - c))
    forward: list[float] = []
    replay.seek(log.first_step)
    for k in range(log.first_step, min(log.last_step, log.first_step + 200) + 1):
        t = time.perf_counter()
        replay.seek(k)
        replay.terrain_grid()
        replay.belief_grid()
        replay.candidate_scores()
        forward.append(1e3 * (time.perf_counter() - t))
    steps = len(log.steps)
    parts = log.size_breakdown()
    grid_bytes = sum(v for k, v in parts.items() if k.startswith(("terrain/", "belief/")))
    return {
        "steps": steps, "bytes": log.size_bytes, "open_s": open_s,
        "bytes_per_step": log.size_bytes / steps,
        "records_per_step": parts["records"] / steps,
        "grids_per_step": grid_bytes / steps,
        "scores_per_step": parts["scores"] / steps,
        "meta_per_step": parts["meta"] / steps,
        "mb_per_1000_steps": log.size_bytes / steps * 1000 / 1e6,
        "parts": parts,
        "seek": p50_p99_dict(ms),
        "seek_max_ms": max(ms),
        "seek_cpu": p50_p99_dict(cpu_ms),
        "seek_cpu_max_ms": max(cpu_ms),
        "play_forward": p50_p99_dict(forward),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper_default")
    p.add_argument("--large", action="store_true", help="the 100 x 100 m size-test mission")
    p.add_argument("--display-grid", type=int, default=200, help="--large: terrain grid points")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--seeks", type=int, default=300)
    p.add_argument("--grid-every", type=int, default=1, help="StateRecorder(grid_every=)")
    p.add_argument("--keep", type=Path, default=None, help="record into this directory")
    p.add_argument("--reuse", action="store_true", help="--keep's log exists: only seek")
    args = p.parse_args(argv)
    from sar_viz.scenario import load_scenario

    scenario = (large_area_scenario(args.display_grid) if args.large
                else load_scenario(args.scenario))
    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep or Path(tmp)
        result: dict[str, Any] = {"scenario": scenario.name, "steps_asked": args.steps}
        if not args.reuse:
            result["record"] = record_run(scenario, args.steps, out,
                                          grid_every=args.grid_every)
        result.update(seek_figures(out, args.seeks, np.random.default_rng(0)))
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
