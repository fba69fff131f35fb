"""Run a scenario's mission with SAR_VIZ_MPC_COMPILE=wait so every block shape it meets is
compiled into the cache; print the compile time per new shape."""
import os
import sys
import time

os.environ["SAR_VIZ_MPC_COMPILE"] = "wait"
from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario

name, steps = sys.argv[1], int(sys.argv[2])
t = time.perf_counter()
m = Mission(load_scenario(name), seed=0)
print(name, "build s", round(time.perf_counter() - t, 1), flush=True)
seen = set()
for i in range(steps):
    t = time.perf_counter(); m.step(); dt = time.perf_counter() - t
    built = m.planner.mpc._solvers.built
    new = set(built) - seen
    if new:
        print(name, "step", i, "new shapes", sorted(new), "tick s", round(dt, 1), "compiled", all(built[s].compiled for s in new), flush=True)
        seen |= new
m.close()
print(name, "shapes", sorted(seen))
