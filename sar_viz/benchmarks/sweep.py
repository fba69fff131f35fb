"""Sweep engine figures: runs per minute on 1 and 2 Dask workers, the engine's per-run overhead
against the same runs done bare in this process, and the wall time of the paper preset.

Not one of `sar-viz bench`'s components (it takes minutes); run it as

    OPENBLAS_NUM_THREADS=1 python -m sar_viz.benchmarks.sweep [--pairs 6]
        [--scenario paper_default] [--steps 200] [--preset-seeds 0]

A 1-worker and a 2-worker LocalCluster are started once and warmed up with a run. The engine's
overhead: pairs of (a run bare in this process, the same run through the engine on 1 worker);
the speed-up: pairs of (two runs on 1 worker, the same two on 2 workers); each pair in
alternating order, and the figures are medians of the per-pair ratios, so that a machine
shared with other work compares like with like. Linux's autogroup scheduler shares the cores
evenly between busy sessions, so while other sessions are busy a 2-worker cluster gets no more
CPU than a 1-worker one; the CPU estimate of the speed-up (1-worker CPU over the 2-worker
batch's client plus busier worker) says what two free cores would give.
The engine's overhead is given in wall time and in CPU time (this process, which holds the
client, the schedulers and the nannies, plus the worker process, against the bare runs' CPU),
which other work on the machine disturbs less.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from sar_viz.mission import MissionOptions
from sar_viz.scenario import load_scenario
from sar_viz.sweeps.cells import Cell
from sar_viz.sweeps.engine import Task, execute
from sar_viz.sweeps.measure import run_cell
from sar_viz.sweeps.spec import Sweep


def _sweep(scenario_name: str, steps: int, runs: int) -> Sweep:
    sc = load_scenario(scenario_name)
    cell = Cell(index=0, values=(), scenario=sc, options=MissionOptions())
    return Sweep(source="<bench>", scenario=sc, seeds=tuple(range(runs)), steps=steps, axes=(),
                 cells=(cell,))


def _engine_s(backend: Any, tasks: list[Task]) -> float:
    stats = execute(backend, run_cell, tasks, lambda outcome: None)
    assert stats.failed == 0, "a benchmark run failed"
    return stats.wall_s


def _cpu_each_s(backend: Any) -> list[float]:
    """CPU time so far of this process (the client, and the LocalClusters' schedulers and
    nannies, which live in it), then of each of the backend's worker processes."""
    import psutil

    each = [time.process_time()]
    for pid in sorted(backend.client.run(os.getpid).values()):
        times = psutil.Process(pid).cpu_times()
        each.append(times.user + times.system)
    return each


def _engine_detail(backend: Any, tasks: list[Task]) -> tuple[float, list[float]]:
    """Wall seconds of the tasks on the backend, and the CPU seconds they cost this process
    and each worker."""
    cpu0 = _cpu_each_s(backend)
    wall = _engine_s(backend, tasks)
    return wall, [b - a for a, b in zip(cpu0, _cpu_each_s(backend), strict=True)]


def _engine(backend: Any, tasks: list[Task]) -> tuple[float, float]:
    """(wall, CPU) seconds of the tasks on the backend."""
    wall, cpu = _engine_detail(backend, tasks)
    return wall, sum(cpu)


def run(pairs: int = 6, scenario: str = "paper_default", steps: int = 200) -> dict[str, Any]:
    """`pairs` x (one run bare, the same run on the 1-worker cluster), in alternating order,
    and `pairs` x (two runs on the 1-worker cluster, the same two on the 2-worker cluster):
    medians of the per-pair ratios."""
    from sar_viz.sweeps.dask_backend import DaskBackend

    tasks = _sweep(scenario, steps, 2 * pairs).tasks()
    result: dict[str, Any] = {"scenario": scenario, "steps": steps, "pairs": pairs,
                              "load_avg_start": os.getloadavg()}
    with ExitStack() as stack:
        t0 = time.perf_counter()
        one = stack.enter_context(DaskBackend("local", workers=1))
        result["cluster_start_1_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        two = stack.enter_context(DaskBackend("local", workers=2))
        result["cluster_start_2_s"] = time.perf_counter() - t0
        run_cell(tasks[0])  # imports and first-use costs out of the way everywhere
        _engine_s(one, tasks[:1])
        _engine_s(two, tasks[:2])
        bare, w1, bare_cpu, w1_cpu = [], [], [], []
        for i in range(pairs):
            task = tasks[i]
            for which in ((0, 1) if i % 2 == 0 else (1, 0)):
                if which == 0:  # bare: the run function itself, no engine
                    t0, c0 = time.perf_counter(), time.process_time()
                    run_cell(task)
                    bare.append(time.perf_counter() - t0)
                    bare_cpu.append(time.process_time() - c0)
                else:
                    wall, cpu = _engine(one, [task])
                    w1.append(wall)
                    w1_cpu.append(cpu)
        b1: list[float] = []
        b2: list[float] = []
        estimate: list[float] = []
        balanced: list[float] = []
        loads: list[float] = []
        for i in range(pairs):
            batch = tasks[2 * i: 2 * i + 2]
            cpu_of: dict[int, list[float]] = {}
            for n, backend, times in (((1, one, b1), (2, two, b2)) if i % 2 == 0 else
                                      ((2, two, b2), (1, one, b1))):
                wall, cpu_of[n] = _engine_detail(backend, batch)
                times.append(wall)
            loads.append(os.getloadavg()[0])
            # on two free cores the batch would take as long as its busier worker (plus the
            # client): the speed-up the machine's other sessions keep the wall clock from showing
            estimate.append(sum(cpu_of[1]) / (cpu_of[2][0] + max(cpu_of[2][1:])))
            # a long sweep keeps both workers busy to its end: twice the CPU throughput ratio
            balanced.append(2 * sum(cpu_of[1]) / sum(cpu_of[2]))
    overhead = [a / b - 1 for a, b in zip(w1, bare, strict=True)]
    cpu_overhead = [a / b - 1 for a, b in zip(w1_cpu, bare_cpu, strict=True)]
    speedup = [a / b for a, b in zip(b1, b2, strict=True)]
    result |= {
        "bare_run_s": bare, "worker1_run_s": w1, "bare_cpu_s": bare_cpu, "worker1_cpu_s": w1_cpu,
        "batch_of_2_on_1_worker_s": b1, "batch_of_2_on_2_workers_s": b2,
        "runs_per_min_bare": 60 / float(np.median(bare)),
        "runs_per_min_1_worker": 2 * 60 / float(np.median(b1)),
        "runs_per_min_2_workers": 2 * 60 / float(np.median(b2)),
        "speedup_2_vs_1_median": float(np.median(speedup)),
        "speedup_2_vs_1_each": speedup,
        "load_avg_1min_each_pair": loads,
        "speedup_2_vs_1_cpu_estimate_median": float(np.median(estimate)),
        "speedup_2_vs_1_cpu_estimate_each": estimate,
        "speedup_2_vs_1_cpu_balanced_median": float(np.median(balanced)),
        "speedup_2_vs_1_cpu_balanced_each": balanced,
        "engine_overhead_wall_median": float(np.median(overhead)),
        "engine_overhead_wall_each": overhead,
        "engine_overhead_cpu_median": float(np.median(cpu_overhead)),
        "engine_overhead_cpu_each": cpu_overhead,
        "load_avg_end": os.getloadavg(),
    }
    return result


def preset(seeds: int, jobs: int = 2, steps: int = 1000,
           scenario: str = "paper_default") -> dict[str, Any]:
    """Wall time of `sar-viz experiment --seeds S --jobs J` (cluster start included)."""
    from sar_viz.sweeps.experiment import VARIANTS, run_experiment

    sc = load_scenario(scenario)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as out:
        run_experiment(sc, seeds=seeds, steps=steps, jobs=jobs, out=Path(out), progress=True)
    wall = time.perf_counter() - t0
    n = seeds * len(VARIANTS)
    return {"preset_seeds": seeds, "preset_variants": len(VARIANTS), "preset_runs": n,
            "preset_jobs": jobs, "preset_wall_s": wall, "preset_s_per_run": wall / n,
            "preset_extrapolated_20x6_min": wall / n * 20 * 6 / 60,
            "load_avg_after_preset": os.getloadavg()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=6)
    p.add_argument("--scenario", default="paper_default")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--preset-seeds", type=int, default=0,
                   help="also time the paper preset with this many seeds (0: skip)")
    p.add_argument("--skip-engine", action="store_true")
    args = p.parse_args()
    result: dict[str, Any] = {}
    if not args.skip_engine:
        result |= run(args.pairs, args.scenario, args.steps)
    if args.preset_seeds:
        result |= preset(args.preset_seeds)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
