"""The belief map in this process against in its helper (`Mission(belief_process=...)`), one
source tree, alternating pairs: the maps and assign stages and the wall-clock tick over steps
20..STEPS, and whether the records are the same (a SHA-256 over them, timings cleared).

usage: python -P studies/speed26/belief_ab.py TREE PAIRS STEPS [SCENARIO]
(default large_area; PROCESSES in the environment: the MPC's processes, default 2)"""
import json
import os
import statistics
import subprocess
import sys

tree, pairs, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
scenario = sys.argv[4] if len(sys.argv) > 4 else "large_area"
child = r'''
import hashlib, json, os, pickle, sys, time
from dataclasses import replace
from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario
m = Mission(load_scenario(sys.argv[2]), seed=0, mpc_processes=int(sys.argv[3]),
            belief_process=sys.argv[4] == "1")
out = {"maps": [], "assign": [], "tick": []}
h = hashlib.sha256()
for s in range(int(sys.argv[1])):
    t0 = time.perf_counter(); r = m.step(); dt = (time.perf_counter() - t0) * 1e3
    h.update(pickle.dumps(replace(r, stage_ms={})))
    if s >= 20:
        out["maps"].append(r.stage_ms["maps"]); out["assign"].append(r.stage_ms["assign"])
        out["tick"].append(dt)
out["records"] = h.hexdigest()[:16]
out["helper"] = m.belief_helper_pid is not None
m.close()
print(json.dumps(out))
'''


def run(on):
    out = subprocess.run([sys.executable, "-P", "-c", child, str(steps), scenario,
                          os.environ.get("PROCESSES", "2"), "1" if on else "0"],
                         capture_output=True, text=True,
                         env={"PYTHONPATH": tree, "PATH": "/usr/bin:/bin", "HOME": "/root",
                              "OPENBLAS_NUM_THREADS": "1"})
    if out.returncode:
        print(out.stderr[-2000:])
        raise SystemExit(1)
    return json.loads(out.stdout.strip().splitlines()[-1])


res = {False: [], True: []}
for i in range(pairs):
    for on in ((False, True) if i % 2 == 0 else (True, False)):
        r = run(on)
        med = {k: statistics.median(r[k]) for k in ("maps", "assign", "tick")}
        res[on].append(med)
        print(f"belief_process={on} (helper ran: {r['helper']}) records {r['records']} "
              + " ".join(f"{k} p50 {v:.2f}" for k, v in med.items()), flush=True)
for key in ("maps", "assign", "tick"):
    ratios = [b[key] / a[key] for a, b in zip(res[False], res[True])]
    print(f"SUMMARY {key}: here {statistics.median(r[key] for r in res[False]):.2f} ms, "
          f"helper {statistics.median(r[key] for r in res[True]):.2f} ms, helper/here per pair "
          + " ".join(f"{x:.2f}" for x in ratios) + f", median {statistics.median(ratios):.2f}")
