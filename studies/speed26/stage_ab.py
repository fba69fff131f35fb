"""Two source trees against each other on one scenario, one process (`mpc_processes=1`, or
PROCESSES): a stage of the records (`stage_ms`) and the wall-clock tick over steps 20..STEPS,
in alternating pairs (the host is shared: compare the per-pair ratios); prints each run, the
per-pair ratios and the medians.

usage: python studies/speed26/stage_ab.py TREE_A TREE_B PAIRS STEPS [SCENARIO [STAGES]]
(defaults large_area, mpc; STAGES may be several, comma-separated: sense,move; each tree is put
first on PYTHONPATH; PROCESSES=2 in the environment gives the missions mpc_processes=2)"""
import json
import os
import statistics
import subprocess
import sys

A, B, pairs, steps = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
scenario = sys.argv[5] if len(sys.argv) > 5 else "large_area"
stages = (sys.argv[6] if len(sys.argv) > 6 else "mpc").split(",")
child = r'''
import sar_viz; print('sar_viz from', sar_viz.__file__)  # which tree ran
import os, sys, json, time
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario
m = Mission(load_scenario(sys.argv[2]), seed=0, mpc_processes=int(sys.argv[4]))
names = sys.argv[3].split(",")
out = {name: [] for name in names + ["tick"]}
for s in range(int(sys.argv[1])):
    t0 = time.perf_counter(); r = m.step(); dt = (time.perf_counter() - t0) * 1e3
    if s >= 20:
        for name in names:
            out[name].append(r.stage_ms.get(name, float("nan")))
        out["tick"].append(dt)
    if m.done:
        break
m.close()
print(json.dumps(out))
'''


def run(tree):
    out = subprocess.run([sys.executable, "-P", "-c", child, str(steps), scenario,
                          ",".join(stages), os.environ.get("PROCESSES", "1")],
                         capture_output=True, text=True,
                         env={"PYTHONPATH": tree, "PATH": "/usr/bin:/bin", "HOME": "/root",
                              "OPENBLAS_NUM_THREADS": "1"})
    if out.returncode:
        print(out.stderr[-2000:])
        raise SystemExit(1)
    print(out.stdout.splitlines()[0], flush=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


res = {A: [], B: []}
for i in range(pairs):
    for t in ((A, B) if i % 2 == 0 else (B, A)):
        r = run(t)
        res[t].append({k: statistics.median(v) for k, v in r.items()})
        print(t, " ".join(f"{k} p50 {v:.2f}" for k, v in res[t][-1].items()), flush=True)
for key in stages + ["tick"]:
    ratios = [b[key] / a[key] for a, b in zip(res[A], res[B])]
    print(f"SUMMARY {key}: "
          f"A {statistics.median(r[key] for r in res[A]):.2f} ms, "
          f"B {statistics.median(r[key] for r in res[B]):.2f} ms, B/A per pair "
          + " ".join(f"{x:.2f}" for x in ratios) + f", median {statistics.median(ratios):.2f}")
