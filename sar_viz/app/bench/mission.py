"""Per-tick scene cost of the real app on a real mission (budget: <= 5 ms p50 on large_area).

Starts `ViserApp` on 127.0.0.1 (a free port, no browser), steps the mission through the app's own
tick code, and times what the tick thread spends on the scene per step (`MissionScene.update`
and the scene panels inside one `server.atomic()`), apart from the mission step itself.

    python -m sar_viz.app.bench.mission [SCENARIO] [--steps 300]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import time
from typing import Any

from sar_viz.app.bench.browser_fps import free_port
from sar_viz.benchmarks.stats import p50_p99_dict


def run(scenario: str = "large_area", steps: int = 300) -> dict[str, Any]:
    from sar_viz.app.server import ViserApp

    with contextlib.redirect_stdout(io.StringIO()):
        app = ViserApp(scenario, port=free_port()).start()
    try:
        assert app.scene is not None
        scene = app.scene
        times: list[float] = []
        inner = scene.update

        def timed(*args: Any, **kw: Any) -> None:
            t = time.perf_counter()
            inner(*args, **kw)
            times.append((time.perf_counter() - t) * 1e3)

        scene.update = timed  # type: ignore[method-assign]
        tiles0 = scene.tiles_sent
        for _ in range(steps):
            app._step_once()  # the tick thread's own step (paused app: nothing else steps)
        return {"scenario": scenario, "steps": len(times), "scene_update": p50_p99_dict(times),
                "tiles_sent_per_step": (scene.tiles_sent - tiles0) / max(1, len(times)),
                "terrain_tiles": len(scene.terrain_tiles)}
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            app.stop()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", default="large_area")
    p.add_argument("--steps", type=int, default=300)
    args = p.parse_args(argv)
    print(json.dumps(run(args.scenario, args.steps)))


if __name__ == "__main__":
    main()
