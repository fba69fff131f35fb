"""The ground truth by map tiles against every hill, paired in one process: at each step of a
mission (20..STEPS, one MPC process), the team's sensing (`Simulator.sense`, what the "sense"
stage times) and one true-terrain gradient per robot (what `move` asks), once with the tiles
and once with every hill and ridge (the code path without tiles), in alternating order; the
medians and the median per-step ratio. Pairing within a process and a step cancels the shared
host's drift, which moved single runs of the "sense" stage by 2x within minutes.

usage: python studies/speed26/sense_tiles.py SCENARIO [STEPS]  (default 100)"""
import sys
import time

import numpy as np

from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario

name = sys.argv[1]
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 100
mission = Mission(load_scenario(name), seed=0, mpc_processes=1)
sim, terrain = mission.simulator, mission.world.terrain
grid = terrain._grid
if grid is None:
    raise SystemExit(f"{name}: its terrain has no tiles (too few hills to cull)")
times: dict[str, dict[str, list[float]]] = {"sense": {"tiles": [], "every": []},
                                            "gradient": {"tiles": [], "every": []}}
tasks = {r: "search" for r in sim.robots}
for step in range(steps):
    if step >= 20:
        for which in (("tiles", "every") if step % 2 else ("every", "tiles")):
            terrain._grid = grid if which == "tiles" else None
            t0 = time.perf_counter()
            sim.sense(step, tasks, set(), np.random.default_rng(step))
            t1 = time.perf_counter()
            for robot in sim.robots.values():
                terrain.gradient(robot.xy[None, :])
            t2 = time.perf_counter()
            times["sense"][which].append(t1 - t0)
            times["gradient"][which].append(t2 - t1)
        terrain._grid = grid
    mission.step()
mission.close()
for what, label in (("sense", "sense"), ("gradient", "a gradient per robot")):
    every, tiles = np.array(times[what]["every"]), np.array(times[what]["tiles"])
    print(f"{name}: {label}: every hill {np.median(every) * 1e3:.2f} ms, tiles "
          f"{np.median(tiles) * 1e3:.2f} ms, median per-step ratio {np.median(tiles / every):.2f}")
