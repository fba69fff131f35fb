"""The two maps' work of recorded steps, one after the other and side by side in two processes:
what the belief map's helper process could gain, before it was built.

usage: python -P studies/speed26/maps_replay.py record OUT.pkl [SCENARIO [START [STEPS]]]
       python studies/speed26/maps_replay.py replay OUT.pkl PAIRS
(record: the maps of a mission pickled at step START, default 20, and every call of the steps
up to STEPS, default 220, to the terrain's `add_samples` and the belief's `add_no_subject`,
`ucb` and `average_mean`; replay: per step, the terrain's calls then the belief's ("seq"), or
the belief's sent to a child process holding its own copy while this one does the terrain's
("par"), alternating; p50 / mean / p90 of a step in ms. The tree to measure first on
PYTHONPATH.)"""
import multiprocessing as mp
import os
import pickle
import statistics
import sys
import time

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def record(out, scenario="large_area", start=20, steps=220):
    from sar_viz.estimator import maps
    from sar_viz.mission import Mission
    from sar_viz.scenario import load_scenario

    m = Mission(load_scenario(scenario), seed=0, mpc_processes=1)
    for _ in range(start):
        m.step()
    state = pickle.dumps((m.estimator.terrain_map, m.estimator.belief_map))
    log, cur = [], {}

    def rec(name, f):
        def g(self, *a):
            cur.setdefault(name, []).append(a)
            return f(self, *a)
        return g

    maps.TerrainMap.add_samples = rec("t_add", maps.TerrainMap.add_samples)
    maps.BeliefMap.add_no_subject = rec("b_add", maps.BeliefMap.add_no_subject)
    maps.BeliefMap.ucb = rec("b_ucb", maps.BeliefMap.ucb)
    maps.BeliefMap.average_mean = rec("b_avg", maps.BeliefMap.average_mean)
    for _ in range(start, steps):
        cur = {}
        m.step()
        log.append(cur)
    m.close()
    with open(out, "wb") as f:
        pickle.dump((state, log), f)


def belief_work(bm, c):
    out = [bm.add_no_subject(*a) for a in c.get("b_add", [])]
    out += [bm.ucb(*a) for a in c.get("b_ucb", [])]
    return out + [bm.average_mean(*a) for a in c.get("b_avg", [])]


def child(conn, state):
    _, bm = pickle.loads(state)
    while (c := conn.recv()) is not None:
        conn.send(belief_work(bm, c))


def run(mode, state, log):
    tm, bm = pickle.loads(state)
    ts = []
    if mode == "seq":
        for c in log:
            t0 = time.perf_counter()
            for a in c.get("t_add", []):
                tm.add_samples(*a)
            belief_work(bm, c)
            ts.append((time.perf_counter() - t0) * 1e3)
        return ts
    ctx = mp.get_context("forkserver")
    a, b = ctx.Pipe()
    p = ctx.Process(target=child, args=(b, state))
    p.start()
    time.sleep(3.0)
    for c in log:
        t0 = time.perf_counter()
        a.send({k: v for k, v in c.items() if k.startswith("b_")})
        for x in c.get("t_add", []):
            tm.add_samples(*x)
        a.recv()
        ts.append((time.perf_counter() - t0) * 1e3)
    a.send(None)
    p.join()
    return ts


if __name__ == "__main__":
    if sys.argv[1] == "record":
        record(sys.argv[2], *(sys.argv[3:4] or ["large_area"]), *map(int, sys.argv[4:6]))
    else:
        with open(sys.argv[2], "rb") as f:
            state, log = pickle.load(f)
        for i in range(int(sys.argv[3])):
            for mode in (("seq", "par") if i % 2 == 0 else ("par", "seq")):
                ts = run(mode, state, log)
                print(mode, f"p50 {statistics.median(ts):.2f} mean {statistics.mean(ts):.2f} "
                      f"p90 {np.percentile(ts, 90):.2f}", flush=True)
