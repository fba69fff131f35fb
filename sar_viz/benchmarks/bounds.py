"""What the scenario bounds of `sar_viz.config` cost: build time and tick time at the bounds.

Each variant is `paper_default` (or a large-area team) with some keys overridden; it is built
and stepped a few times, and the figures say what one tick costs there (p50 / p99 of the tick,
the stage that dominates). The upper bounds in config.py were chosen from these figures: at a
bound a scenario must still build in seconds and tick near real time (D = 0.4 s a tick).

    OPENBLAS_NUM_THREADS=1 python -m sar_viz.benchmarks.bounds [--steps 5] [VARIANT ...]
    python -m sar_viz.benchmarks.bounds --set mpc.horizon=40 --set assignment.n_candidates=900

`run(quick)` returns the figures of every variant (`quick`: 2 steps each, the default few).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import time
import tomllib
from typing import Any

from sar_viz import config
from sar_viz.benchmarks.stats import p50_p99_dict
from sar_viz.scenario import load_scenario, scenario_from_dict, scenario_to_toml


def _base() -> dict[str, Any]:
    """The fully resolved paper_default as a TOML dict (every key present)."""
    data: dict[str, Any] = tomllib.loads(scenario_to_toml(load_scenario("paper_default")))
    data.pop("name", None)
    return data


def team_area(size_m: tuple[float, float], n_bipeds: int, n_quads: int, n_subjects: int,
              **sections: dict[str, Any]) -> dict[str, Any]:
    """A scenario dict for a large area: robots in a grid at the start corner (1.5 m apart),
    R at the far corner, subjects drawn near random belief points (one per subject)."""
    data = _base()
    w, h = size_m
    data["map"] = {"size_m": [w, h], "rescue_xy_m": [w - 1.0, h - 1.0]}
    robots = []
    per_row = max(1, int(math.sqrt(n_bipeds + n_quads)))
    for i in range(n_bipeds + n_quads):
        kind = "biped" if i < n_bipeds else "quadrotor"
        x, y = 1.0 + 1.5 * (i % per_row), 1.0 + 1.5 * (i // per_row)
        robots.append({"id": f"{kind}_{i}", "kind": kind, "start": [x, y, 0.0]})
    data["robots"] = robots
    data["subjects"] = [
        {"id": f"S{i + 1}", "formula": "S1" if i % 2 == 0 else "S2", "near_belief": i}
        for i in range(n_subjects)
    ]
    data["belief"]["n_random_points"] = max(4, n_subjects)
    data["terrain"]["hills"] = []
    data["terrain"]["ridges"] = []
    area_ratio = (w * h) / 400.0  # paper_default's density of random hills per m^2
    data["terrain"]["n_random_hills"] = int(round(5 * area_ratio))
    data["terrain"]["n_random_ridges"] = int(round(area_ratio / 4))
    for section, values in sections.items():
        data.setdefault(section, {}).update(values)
    return data


def _with(data: dict[str, Any], **dotted: Any) -> dict[str, Any]:
    out = copy.deepcopy(data)
    for key, value in dotted.items():
        node = out
        parts = key.split("__")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def variants() -> dict[str, dict[str, Any]]:
    """Named scenario dicts: the reference, the planned large areas, and paper_default with one
    costly value at its bound in sar_viz/config.py."""
    base = _base()
    at_bound: dict[str, dict[str, Any]] = {
        "horizon": {"mpc__horizon": config.MAX_HORIZON},
        "ellipse_samples": {"assignment__n_ellipse_samples": config.MAX_ELLIPSE_SAMPLES},
        "display_grid": {"terrain_gp__display_grid": config.MAX_DISPLAY_GRID},
        "slope_grid": {"terrain_gp__slope_grid": config.MAX_SLOPE_GRID},
        "window_cells": {"mpc__window_cells": config.MAX_WINDOW_CELLS},
        "plant_substeps": {"quadrotor__plant_substeps": config.MAX_PLANT_SUBSTEPS},
        "max_iter": {"mpc__max_iter": config.MAX_IPOPT_ITER},
        "max_rounds": {"assignment__max_rounds": config.MAX_ROUNDS},
        "initial_samples": {"terrain_gp__n_initial_samples": config.MAX_INITIAL_SAMPLES},
        "belief_samples": {"belief__n_random_points": config.MAX_BELIEF_POINTS,
                           "belief__samples_per_point": config.MAX_SAMPLES_PER_POINT},
        "sensor_samples": {"sensing__biped_terrain_samples": config.MAX_SENSOR_SAMPLES,
                           "sensing__quad_terrain_samples": config.MAX_SENSOR_SAMPLES,
                           "sensing__no_subject_samples": config.MAX_SENSOR_SAMPLES,
                           "sensing__quad_terrain_tasks": []},
        "hills_ridges": {"terrain__n_random_hills": config.MAX_HILLS,
                         "terrain__n_random_ridges": config.MAX_RIDGES},
        "candidates": {"assignment__n_candidates": config.MAX_CANDIDATES},
    }
    out = {
        "paper_default": base,
        "large_area_100x100_6+6": team_area((100.0, 100.0), 6, 6, 6,
                                            assignment={"n_candidates": 2500},
                                            terrain_gp={"n_initial_samples": 1000},
                                            mission={"max_steps": 5000}),
        "area_120x80_6+6": team_area((120.0, 80.0), 6, 6, 6,
                                     assignment={"n_candidates": 2400},
                                     terrain_gp={"n_initial_samples": 960}),
        "area_200x200_12+12": team_area((200.0, 200.0), 12, 12, 12,
                                        assignment={"n_candidates": 2500},
                                        terrain_gp={"n_initial_samples": 1000}),
        f"robots_{config.MAX_ROBOTS}_200x200": team_area(
            (200.0, 200.0), config.MAX_ROBOTS // 2, config.MAX_ROBOTS // 2, 12,
            assignment={"n_candidates": 400}),
    }
    out.update({f"max_{name}": _with(base, **keys) for name, keys in at_bound.items()})
    return out


def _parse_value(text: str) -> Any:
    return tomllib.loads(f"v = {text}")["v"]


def measure(data: dict[str, Any], steps: int) -> dict[str, Any]:
    """Load (all checks), build the mission, run `steps` ticks; figures in s / ms."""
    from sar_viz.mission import STAGES, Mission

    t0 = time.perf_counter()
    scenario = scenario_from_dict(data, source="<bench>", default_name="bench")
    load_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    mission = Mission(scenario, seed=0)
    build_s = time.perf_counter() - t1
    ticks: list[float] = []
    stages: dict[str, list[float]] = {s: [] for s in STAGES}
    for _ in range(steps):
        record = mission.step()
        ticks.append(record.stage_ms["tick"])
        for s in STAGES:
            stages[s].append(record.stage_ms.get(s, 0.0))
    stage_p50 = {s: p50_p99_dict(v)["p50_ms"] for s, v in stages.items()}
    worst = max(stage_p50, key=lambda s: stage_p50[s])
    return {
        "load_s": load_s,
        "build_s": build_s,
        "tick": p50_p99_dict(ticks),
        "slowest_stage": worst,
        "slowest_stage_p50_ms": stage_p50[worst],
        "stages_p50_ms": stage_p50,
    }


def run(quick: bool = False) -> dict[str, dict[str, Any]]:
    steps = 2 if quick else 5
    return {name: measure(data, steps) for name, data in variants().items()}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("names", nargs="*", help="variants to run (default: all)")
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a key of every chosen variant (TOML value)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    table = variants()
    names = args.names or list(table)
    results = {}
    for name in names:
        data = table[name]
        for item in args.set:
            key, value = item.split("=", 1)
            data = _with(data, **{key.replace(".", "__"): _parse_value(value)})
        results[name] = measure(data, args.steps)
        if not args.json:
            r = results[name]
            print(f"{name:<28} load {r['load_s']:6.2f} s  build {r['build_s']:6.2f} s  tick p50 "
                  f"{r['tick']['p50_ms']:8.1f} ms  p99 {r['tick']['p99_ms']:8.1f} ms  slowest "
                  f"{r['slowest_stage']} {r['slowest_stage_p50_ms']:.1f} ms", flush=True)
            print("    " + " ".join(f"{k} {v:.1f}" for k, v in r["stages_p50_ms"].items()))
    if args.json:
        print(json.dumps(results))


if __name__ == "__main__":
    main()
