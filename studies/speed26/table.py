import glob
import json
import os
import sys

d = sys.argv[1]
rows = []
print("| scenario | tree | steps | tick p50 / p99 ms | steps 100-200 p50 | maps p50 / p99 | mpc p50 / p99 | sense p50 | assign p50 | RSS main + helper MB | build s |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for f in sorted(glob.glob(os.path.join(d, "*.json"))):
    try:
        r = json.load(open(f))
    except Exception as e:
        print("bad", f, e); continue
    name = os.path.basename(f)[:-5]
    label, tag = name.rsplit("_", 1)
    s = r["stages"]
    e = r.get("tick_p50_ms_at_100")
    print(f"| {label} | {tag} | {r['steps']} | {r['tick']['p50_ms']:.1f} / {r['tick']['p99_ms']:.1f} | "
          f"{'—' if e is None else f'{e:.1f}'} | {s['maps']['p50_ms']:.1f} / {s['maps']['p99_ms']:.1f} | "
          f"{s['mpc']['p50_ms']:.1f} / {s['mpc']['p99_ms']:.1f} | {s['sense']['p50_ms']:.2f} | {s['assign']['p50_ms']:.2f} | "
          f"{r['main_peak_rss_mb']:.0f} + {r['helper_peak_rss_mb']:.0f} | {r['build_s']:.1f} |")
