"""A/B in one sitting: the same code with SAR_VIZ_MPC_COMPILE=off vs background (cache warm),
one process (mpc_processes=1), steps 100-200; alternating pairs."""
import json
import os
import subprocess
import sys

import numpy as np

CHILD = r'''
import os, sys, json, numpy as np
from sar_viz.scenario import load_scenario
from sar_viz.mission import Mission
m = Mission(load_scenario(sys.argv[1]), seed=0)
rows = []
for i in range(int(sys.argv[2])):
    r = m.step()
    rows.append((r.stage_ms["tick"], r.stage_ms["mpc"], r.stage_ms["maps"]))
built = m.planner.mpc._solvers.built
print(json.dumps({"rows": rows[100:], "compiled": {str(k): v.compiled for k, v in built.items()}}))
'''
out = {}
for name in sys.argv[1].split(","):
    for pair in range(int(sys.argv[2])):
        for mode in (("off", "background") if pair % 2 == 0 else ("background", "off")):
            env = dict(os.environ, SAR_VIZ_MPC_COMPILE=mode, OPENBLAS_NUM_THREADS="1")
            res = subprocess.run([sys.executable, "-c", CHILD, name, "200"], env=env, capture_output=True, text=True, cwd="/tmp")
            d = json.loads(res.stdout.strip().splitlines()[-1])
            a = np.array(d["rows"])
            out.setdefault((name, mode), []).append(np.median(a, axis=0))
            print(name, mode, pair, np.round(np.median(a, axis=0), 1), d["compiled"], flush=True)
for (name, mode), v in out.items():
    print(name, mode, "median of runs (tick, mpc, maps):", np.round(np.median(np.array(v), axis=0), 1))
