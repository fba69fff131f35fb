"""The MPC's block solves of one scenario, per block shape, for two source trees in turn: how
many solves, their iterations, their time, the time of the NLP's functions in them (the
solver's own `t_wall_nlp_*` statistics) and the rest per iteration (the solver's own linear
algebra: FATROP's Riccati recursion). Written for the band's one slack per pair and step
(`BlockLayout._build_band`): the rest per iteration is what the stage's controls cost.

usage: python -P studies/speed26/band_slacks.py TREE_A TREE_B SCENARIO STEPS [COMPILE]
(COMPILE is SAR_VIZ_MPC_COMPILE for both runs: `off` (default) times every shape in CasADi's
virtual machine, so neither tree needs a filled cache; the solver's own work is the same
either way; one process, seed 0)"""
import json
import subprocess
import sys

A, B, scenario, steps = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
compile_policy = sys.argv[5] if len(sys.argv) > 5 else "off"
child = r'''
import sar_viz; print('sar_viz from', sar_viz.__file__)  # which tree ran
import json, statistics, sys, time
from sar_viz.mission import Mission
from sar_viz.planner.mpc import block
from sar_viz.scenario import load_scenario
solve = block.BlockNLP.solve
seen_fn_ms = {}
rows = {}
def timed(self, *args):
    t0 = time.perf_counter(); out = solve(self, *args); ms = (time.perf_counter() - t0) * 1e3
    stats = self._call.stats()  # the functions' times add up over the solver's calls
    fn = 1e3 * sum(v for k, v in stats.items() if k.startswith("t_wall_nlp"))
    fn_ms, seen_fn_ms[id(self)] = fn - seen_fn_ms.get(id(self), 0.0), fn
    key = f"{self.n_bipeds}b{self.n_quads}q nu {max(self.stage_nu)}"
    rows.setdefault(key, []).append((out.iterations, ms, fn_ms))
    return out
block.BlockNLP.solve = timed
m = Mission(load_scenario(sys.argv[1]), seed=0, mpc_processes=1)
for _ in range(int(sys.argv[2])):
    m.step()
    if m.done:
        break
m.close()
med = statistics.median
print(json.dumps({k: {"solves": len(v), "iterations": med(r[0] for r in v),
                      "ms": med(r[1] for r in v), "functions_ms": med(r[2] for r in v),
                      "rest_ms_per_iteration": med((r[1] - r[2]) / max(r[0], 1) for r in v)}
                  for k, v in sorted(rows.items())}))
'''


def run(tree: str) -> dict[str, dict[str, float]]:
    out = subprocess.run([sys.executable, "-P", "-c", child, scenario, str(steps)],
                         capture_output=True, text=True,
                         env={"PYTHONPATH": tree, "PATH": "/usr/bin:/bin", "HOME": "/root",
                              "OPENBLAS_NUM_THREADS": "1", "SAR_VIZ_MPC_COMPILE": compile_policy})
    if out.returncode:
        print(out.stderr[-2000:])
        raise SystemExit(1)
    print(out.stdout.splitlines()[0], flush=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


for tree in (A, B):
    for shape, r in run(tree).items():
        print(f"{tree} {shape}: {r['solves']} solves, iterations p50 {r['iterations']:.0f}, "
              f"ms p50 {r['ms']:.2f}, functions ms p50 {r['functions_ms']:.2f}, "
              f"rest ms per iteration p50 {r['rest_ms_per_iteration']:.3f}", flush=True)
