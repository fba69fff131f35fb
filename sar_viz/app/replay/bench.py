"""Replay and export figures: log size, jump time, export size and time.

`python -m sar_viz.app.replay.bench RUN_DIR` measures an existing run;
`python -m sar_viz.app.replay.bench --scenario paper_default --steps 1000` first records a run of
exactly that many steps (stepping on past completion, as the experiment does) into a temporary
directory. Printed:

- the state log's size per 1000 steps and its parts (`StateLog.size_breakdown`);
- p50 / p99 of a jump to a random step, server side (`ReplayApp.jump_ms`: the seek, the plots'
  history, the status' events, the scene update, the forced terrain mesh, the scene panels and
  the plots), through the real tick thread of a real `ReplayApp` on loopback;
- the size and wall time of `sar-viz export` with its defaults.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from sar_viz.app.replay.export import export_run
from sar_viz.app.replay.replay_app import ReplayApp, Seek
from sar_viz.loop import StopRule, drive
from sar_viz.mission import Mission, MissionOptions
from sar_viz.runs.rundir import RunWriter
from sar_viz.runs.statelog import StateRecorder, read_state_log
from sar_viz.scenario import load_scenario, scenario_to_toml
from sar_viz.timing import p50_p99_dict


def record_fixed_run(scenario_name: str, steps: int, out: Path, seed: int | None = None) -> Path:
    """A run directory of exactly `steps` steps (complete or not), state log included."""
    sc = load_scenario(scenario_name)
    seed = sc.seed if seed is None else seed
    options = MissionOptions()
    writer = RunWriter(out, sc, scenario_to_toml(sc), seed, options.as_dict(), overwrite=True)
    recorder = StateRecorder(out, seed, options.as_dict())
    drive(Mission(sc, seed=seed, options=options), StopRule.fixed(steps), [writer, recorder])
    return out


def bench_jumps(run_dir: Path, jumps: int = 200, seed: int = 0) -> dict[str, Any]:
    """p50 / p99 of `jumps` jumps to random steps of a replay server (see the module doc)."""
    app = ReplayApp(run_dir, port=0)
    app.start()
    try:
        rng = random.Random(seed)
        first, last = app.log.first_step, app.log.last_step
        for _ in range(jumps):
            app.enqueue(Seek(rng.randint(first, last)))
            if not app.wait_idle(30.0):
                raise RuntimeError("the replay's tick thread did not come back")
        times = list(app.jump_ms)
    finally:
        app.stop()
    return {"jumps": len(times), "jump": p50_p99_dict(times), "max_ms": max(times)}


def log_figures(run_dir: Path) -> dict[str, Any]:
    with read_state_log(run_dir) as log:
        n = len(log.steps)
        parts = log.size_breakdown()
        return {"steps": n, "log_bytes": log.size_bytes,
                "log_mb_per_1000_steps": log.size_bytes / 1e6 * 1000 / max(n - 1, 1),
                "parts": parts}


def run(run_dir: Path, jumps: int = 200, export: bool = True) -> dict[str, Any]:
    result: dict[str, Any] = {"run_dir": str(run_dir), **log_figures(run_dir)}
    result |= bench_jumps(run_dir, jumps)
    if export:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            ex = export_run(run_dir, Path(tmp) / "export")
            result["export"] = {"seconds": time.perf_counter() - t0, "frames": ex.frames,
                                "bytes": ex.size_bytes, "sizes": ex.sizes}
    return result


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    p = argparse.ArgumentParser(prog="python -m sar_viz.app.replay.bench", description=__doc__)
    p.add_argument("run_dir", nargs="?", type=Path, help="a recorded run (or use --scenario)")
    p.add_argument("--scenario", default=None, help="record a fixed-length run of this first")
    p.add_argument("--steps", type=int, default=1000, help="its steps (1000)")
    p.add_argument("--jumps", type=int, default=200, help="random jumps (200)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = args.run_dir
        if args.scenario is not None:
            t0 = time.perf_counter()
            run_dir = record_fixed_run(args.scenario, args.steps, Path(tmp) / "run")
            print(f"recorded {args.steps} steps of {args.scenario} in "
                  f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
        if run_dir is None:
            p.error("give RUN_DIR or --scenario")
        result = run(run_dir, args.jumps)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{result['run_dir']}: {result['steps']} steps, state log {result['log_bytes'] / 1e6:.2f}"
          f" MB ({result['log_mb_per_1000_steps']:.2f} MB per 1000 steps)")
    for part, size in sorted(result["parts"].items(), key=lambda kv: -kv[1]):
        print(f"  {part:<22} {size / 1e6:8.3f} MB")
    jump = result["jump"]
    print(f"jump to a random step ({result['jumps']}x, server side, scene update included): "
          f"p50 {jump['p50_ms']:.1f} ms, p99 {jump['p99_ms']:.1f} ms, "
          f"max {result['max_ms']:.1f} ms")
    ex = result["export"]
    print(f"export (defaults): {ex['frames']} frames, {ex['bytes'] / 1e6:.2f} MB "
          f"(recording {ex['sizes']['mission.viser'] / 1e6:.2f} MB) in {ex['seconds']:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
