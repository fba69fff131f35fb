"""Fingerprints of missions' records: `python -P fingerprint.py OUT.json STEPS SCENARIO[:STEPS],...`
(with the tree to check first on PYTHONPATH). Each scenario's hash is a SHA-256 over the pickles
of its StepRecords with the timings (`stage_ms`) cleared, seed 0, one MPC process; two trees
give the same hashes exactly when every record but the timings is the same to the bit."""
import hashlib
import json
import pickle
import sys
from dataclasses import replace

import sar_viz
from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario

out, default_steps = sys.argv[1], int(sys.argv[2])
print("sar_viz from", sar_viz.__file__, flush=True)
hashes = {}
for spec in sys.argv[3].split(","):
    name, _, steps = spec.partition(":")
    m = Mission(load_scenario(name), seed=0)
    h = hashlib.sha256()
    for _ in range(int(steps or default_steps)):
        h.update(pickle.dumps(replace(m.step(), stage_ms={})))
    m.close()
    hashes[spec] = h.hexdigest()[:16]
    print(spec, hashes[spec], flush=True)
with open(out, "w") as f:
    json.dump(hashes, f, indent=1)
