"""A mission's slowest ticks and what they were made of: `python -P spikes.py SCENARIO STEPS
PROCESSES [SEED]` (run with the tree to measure first on PYTHONPATH, and -P so that the working
directory does not shadow it). Prints the build time, the tick's p50 / p99, the ten slowest ticks
with their stages and the block shapes first built in them."""
import resource
import sys
import time

import numpy as np

import sar_viz
from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario

name, steps, procs = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
seed = int(sys.argv[4]) if len(sys.argv) > 4 else 0
print("sar_viz from", sar_viz.__file__)
t = time.perf_counter()
m = Mission(load_scenario(name), seed=seed, mpc_processes=procs)
build_s = time.perf_counter() - t
mpc = m.planner.mpc
seen = set(mpc.builds)
ticks, stages, new = [], [], {}
for i in range(steps):
    rec = m.step()
    ticks.append(rec.stage_ms["tick"])
    stages.append(dict(rec.stage_ms))
    shapes = set(mpc.builds) - seen
    if shapes:
        new[i] = sorted(shapes)
        seen |= shapes
helper = mpc.helper_peak_rss_mb() or 0.0
m.close()
main = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
arr = np.array(ticks)
print(f"{name} processes {procs} seed {seed}: build {build_s:.2f} s, step 0 {arr[0]:.0f} ms, "
      f"tick p50 {np.percentile(arr, 50):.1f} p99 {np.percentile(arr, 99):.1f} ms, "
      f"steps 100-200 p50 {np.median(arr[100:200]) if steps >= 200 else float('nan'):.1f}, "
      f"RSS {main:.0f} + {helper:.0f} MB")
for stage in ("maps", "mpc", "sense", "assign"):
    v = np.array([s.get(stage, 0.0) for s in stages])
    print(f"  {stage} p50 {np.percentile(v, 50):.1f} p99 {np.percentile(v, 99):.1f} ms")
for i in sorted(range(steps), key=lambda i: -arr[i])[:10]:
    top = sorted(((v, k) for k, v in stages[i].items() if k != "tick"), reverse=True)[:3]
    print(f"  step {i}: {arr[i]:.0f} ms  " + ", ".join(f"{k} {v:.0f}" for v, k in top)
          + (f"  new shapes {new[i]}" if i in new else ""))
print("  shapes first built in a tick:", new)
