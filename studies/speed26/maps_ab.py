"""Two source trees against each other on large_area, one process (`mpc_processes=1`): the
records' "maps" stage and the wall-clock tick over steps 20..STEPS, in alternating pairs (the
host is shared: compare the per-pair ratios); prints each run and the medians.

usage: python studies/speed26/maps_ab.py TREE_A TREE_B PAIRS STEPS
(e.g. /work/main /work/wt/maps26 4 220; each tree is put first on PYTHONPATH)"""
import json, subprocess, sys, statistics
A, B, pairs, steps = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
child = r'''
import sar_viz; print('sar_viz from', sar_viz.__file__)  # which tree ran
import os, sys, json, time
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario
m = Mission(load_scenario("large_area"), seed=0, mpc_processes=1)
maps, tick = [], []
for s in range(int(sys.argv[1])):
    t0 = time.perf_counter(); r = m.step(); dt = (time.perf_counter() - t0) * 1e3
    if s >= 20:
        maps.append(r.stage_ms.get("maps", float("nan"))); tick.append(dt)
m.close()
print(json.dumps({"maps": maps, "tick": tick, "stages": list(r.stage_ms)}))
'''
def run(tree):
    out = subprocess.run([sys.executable, "-P", "-c", child, str(steps)],
                         capture_output=True, text=True,
                         env={"PYTHONPATH": tree, "PATH": "/usr/bin:/bin", "HOME": "/root",
                              "OPENBLAS_NUM_THREADS": "1"})
    if out.returncode: print(out.stderr[-2000:]); raise SystemExit(1)
    print(out.stdout.splitlines()[0], flush=True)
    return json.loads(out.stdout.strip().splitlines()[-1])
def q(v, p): v = sorted(v); return v[min(len(v) - 1, int(p * len(v)))]
res = {A: [], B: []}
for i in range(pairs):
    for t in ((A, B) if i % 2 == 0 else (B, A)):
        r = run(t); res[t].append(r)
        print(t, "maps p50 %.1f p99 %.1f tick p50 %.1f" % (statistics.median(r["maps"]), q(r["maps"], .99), statistics.median(r["tick"])), flush=True)
for t in (A, B):
    m50 = statistics.median([statistics.median(r["maps"]) for r in res[t]])
    m99 = statistics.median([q(r["maps"], .99) for r in res[t]])
    t50 = statistics.median([statistics.median(r["tick"]) for r in res[t]])
    print("SUMMARY", t, "maps p50 %.2f p99 %.2f tick p50 %.2f" % (m50, m99, t50))
