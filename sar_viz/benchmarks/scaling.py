"""How the tick and each stage grow with the area and the team (docs: Speed).

Rows: the team of 4 (2 bipeds + 2 quadrotors) on 20, 40 and 100 m square areas, then 6 and 12
robots on 100 m, then the loader's largest team (24) on 240 x 200 m. 20 m / 4 is
`paper_default`, 100 m / 12 is `large_area` and 240 m / 24 is `huge_area` themselves; the
others follow large_area's recipe (`sar_viz.benchmarks.bounds.team_area`: paper_default's
densities of hills, ridges, initial terrain samples (40 per 400 m^2) and candidates (100 per
400 m^2, at most 2500), one subject per two robots, R in the far corner). Nothing is tuned per row.

    sar-viz bench --scaling [--steps 300]
    python -m sar_viz.benchmarks.scaling [--steps 300] [--json]
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from sar_viz.benchmarks.bounds import team_area
from sar_viz.config import Scenario
from sar_viz.scenario import load_scenario, scenario_from_dict

ROWS: tuple[tuple[str, float, int, int], ...] = (
    ("paper_default", 20.0, 2, 2),
    ("area 40 m, 2+2", 40.0, 2, 2),
    ("area 100 m, 2+2", 100.0, 2, 2),
    ("area 100 m, 3+3", 100.0, 3, 3),
    ("large_area", 100.0, 6, 6),
    ("huge_area", 240.0, 10, 14),
)
"""(label, longer side [m], bipeds, quadrotors)."""

BUNDLED_ROWS = ("paper_default", "large_area", "huge_area")
"""Rows that are bundled scenarios (the others are built here)."""


def row_scenario(label: str, side_m: float, n_bipeds: int, n_quads: int) -> Scenario:
    if label in BUNDLED_ROWS:
        return load_scenario(label)
    per_400 = side_m * side_m / 400.0
    data = team_area((side_m, side_m), n_bipeds, n_quads, max(2, (n_bipeds + n_quads) // 2),
                     assignment={"n_candidates": min(2500, int(round(100 * per_400)))},
                     terrain_gp={"n_initial_samples": int(round(40 * per_400))})
    return scenario_from_dict(data, source="<scaling>", default_name=label)


def run(steps: int = 300, mpc_processes: int = 1) -> list[dict[str, Any]]:
    from sar_viz.runs.runner import bench_mission

    out = []
    for label, side, nb, nq in ROWS:
        result = bench_mission(row_scenario(label, side, nb, nq), steps=steps, seed=0,
                               mpc_processes=mpc_processes)
        for key in ("peak_rss_mb", "main_peak_rss_mb"):  # one process runs every row
            result.pop(key, None)
        out.append({"label": label, "side_m": side, "robots": nb + nq, **result})
    return out


def format_table(rows: list[dict[str, Any]]) -> str:
    stages = list(rows[0]["stages"])
    head = ["row", "tick p50", "tick p99", *[f"{s} p50" for s in stages]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["label"], f"{r['tick']['p50_ms']:.1f}", f"{r['tick']['p99_ms']:.1f}",
                 *[f"{r['stages'][s]['p50_ms']:.2f}" for s in stages]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    rows = run(args.steps)
    print(json.dumps(rows) if args.json else format_table(rows))


if __name__ == "__main__":
    main()
