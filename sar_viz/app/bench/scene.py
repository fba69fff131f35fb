"""Server-side cost of one tick's scene update (`MissionScene.update` inside `server.atomic()`).

The mission is a synthetic stand-in at the paper's scale (4 robots, 100 x 100 display grids,
T = 100 candidates, N = 10) whose terrain and belief change every step, so this measures the app
alone, not the planner. Figures: p50 / p99 of the per-tick update with no client, the same with
one websocket client draining every message, and the cost of a forced terrain + belief refresh
(which the app does at most `grid_refresh_hz` times a second).
"""

from __future__ import annotations

import contextlib
import io
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from sar_viz.benchmarks.stats import p50_p99
from sar_viz.config import RobotConfig, Scenario, SubjectConfig
from sar_viz.record import (
    AutomatonView,
    GridView,
    Metrics,
    MissionView,
    RobotState,
    StepRecord,
    SubjectState,
)

if TYPE_CHECKING:  # viser is imported only when the benchmark runs
    import viser

    from sar_viz.app.scene.scene import MissionScene


def _scenario() -> Scenario:
    robots = (RobotConfig("biped_0", "biped", (2.0, 2.0, 0.0)),
              RobotConfig("biped_1", "biped", (3.0, 2.0, 0.0)),
              RobotConfig("quad_0", "quadrotor", (2.0, 3.0, 0.0)),
              RobotConfig("quad_1", "quadrotor", (3.0, 3.0, 0.0)))
    subjects = (SubjectConfig("S1", "S1", (6.0, 6.0)), SubjectConfig("S2", "S2", (14.0, 12.0)))
    return Scenario(name="bench", description="scene benchmark", robots=robots,
                    subjects=subjects)


class _SyntheticMission:
    """A `MissionView` (what the scene reads of a mission) with fresh grids every step; `step(k)`
    moves it (no planner, no automata)."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.scenario = scenario
        self.rng = rng
        n = scenario.terrain_gp.display_grid
        sx, sy = scenario.map.size_m
        self.xs, self.ys = np.linspace(0, sx, n), np.linspace(0, sy, n)
        gx, gy = np.meshgrid(self.xs, self.ys)
        self.truth = 0.5 * np.sin(gx / 3.0) * np.cos(gy / 4.0)
        self.std = np.full_like(self.truth, 0.45)
        self.belief = np.exp(-((gx - 6) ** 2 + (gy - 6) ** 2) / 8.0)
        self.version = 0
        self.pos = {r.id: np.array(r.start[:2]) for r in scenario.robots}
        side = int(np.sqrt(scenario.assignment.n_candidates))
        c = np.linspace(1, sx - 1, side)
        self._candidates = np.stack(np.meshgrid(c, c), -1).reshape(-1, 2)
        self.step_index = 0
        self.done = False
        self.complete = False

    @property
    def initial_record(self) -> StepRecord:
        return self._record(0)

    def automata(self) -> dict[str, AutomatonView]:
        return {}

    def terrain_grid(self) -> GridView:
        return GridView(self.xs, self.ys, {"mean": self.truth * 0.9, "std": self.std,
                                           "slope": np.abs(self.truth)}, self.version)

    def belief_grid(self) -> GridView:
        return GridView(self.xs, self.ys, {"mean": self.belief, "std": self.std}, self.version)

    def truth_grid(self) -> GridView:
        return GridView(self.xs, self.ys, {"elevation": self.truth}, 0)

    def candidates(self) -> np.ndarray:
        return self._candidates

    def candidate_scores(self) -> dict[str, np.ndarray]:
        return {rid: self.rng.normal(size=len(self._candidates)) for rid in self.pos}

    def step(self, k: int) -> StepRecord:
        self.version += 1
        self.std *= 0.999
        for r in self.scenario.robots:
            self.pos[r.id] = np.clip(self.pos[r.id] + self.rng.normal(0, 0.2, 2), 0, 20)
        self.step_index = k
        return self._record(k)

    def _record(self, k: int) -> StepRecord:
        """The record of step `k`: the robots where they are now, the subjects where `_scenario`
        placed them."""
        sc = self.scenario
        robots = []
        for r in sc.robots:
            x, y = self.pos[r.id]
            plan = np.column_stack([np.linspace(x, x + 2, sc.mpc.horizon + 1),
                                    np.full(sc.mpc.horizon + 1, y),
                                    np.full(sc.mpc.horizon + 1, 1.0)])
            robots.append(RobotState(r.id, r.kind, (x, y, 1.0), 0.1 * k, "SEARCH", None,
                                     (x + 2, y), plan))
        subjects = []
        for s in sc.subjects:
            assert s.position_m is not None  # `_scenario` places every subject
            subjects.append(SubjectState(s.id, s.position_m, "unknown", s.position_m, 0, "found"))
        return StepRecord(step=k, t_s=0.4 * k, robots=tuple(robots), subjects=tuple(subjects),
                          targets=(), events=(), metrics=Metrics(0.1, 0.3, 40, 80),
                          stage_ms={}, mpc_status="ok", terrain_changed=True)


def _time_updates(server: viser.ViserServer, scene: MissionScene, mission: _SyntheticMission,
                  steps: int) -> list[float]:
    out = []
    for k in range(1, steps + 1):
        record = mission.step(k)
        t0 = time.perf_counter()
        with server.atomic():
            scene.update(record, mission)
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def _drain_client(url: str, stop: threading.Event, received: list[int]) -> threading.Thread:
    import viser
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    ws = connect(url, subprotocols=[Subprotocol(f"viser-v{viser.__version__}")], max_size=None)

    def run() -> None:
        try:
            while not stop.is_set():
                try:
                    received[0] += len(ws.recv(timeout=0.2))
                except TimeoutError:
                    continue
        except Exception:  # noqa: BLE001 - the server closing ends the drain
            pass
        finally:
            ws.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def run(quick: bool = False) -> dict[str, float]:
    # viser prints a banner on start and a line on stop; a benchmark prints nothing.
    with contextlib.redirect_stdout(io.StringIO()):
        return _run(quick)


def _run(quick: bool) -> dict[str, float]:
    import viser

    from sar_viz.app.scene.scene import MissionScene, SceneSettings

    steps = 60 if quick else 400
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        mission = _SyntheticMission(_scenario(), np.random.default_rng(0))
        view: MissionView = mission  # the scene is measured on what it reads of a real mission
        scene = MissionScene(server, view, SceneSettings())
        _time_updates(server, scene, mission, 10)  # warm-up
        no_client = _time_updates(server, scene, mission, steps)

        stop = threading.Event()
        received = [0]
        drain = _drain_client(f"ws://127.0.0.1:{server.get_port()}", stop, received)
        time.sleep(0.3)
        one_client = _time_updates(server, scene, mission, steps)
        time.sleep(0.3)
        stop.set()
        drain.join(timeout=5)

        refresh = []
        for k in range(10 if quick else 40):
            mission.step(10_000 + k)
            t0 = time.perf_counter()
            with server.atomic():
                scene.refresh_grids(mission, None, force=True)
            refresh.append((time.perf_counter() - t0) * 1e3)
    finally:
        server.stop()
    p50, p99 = p50_p99(no_client)
    c50, c99 = p50_p99(one_client)
    r50, r99 = p50_p99(refresh)
    return {
        "steps": steps,
        "update_p50_ms": p50,
        "update_p99_ms": p99,
        "update_1client_p50_ms": c50,
        "update_1client_p99_ms": c99,
        "grid_refresh_p50_ms": r50,
        "grid_refresh_p99_ms": r99,
        "client_received_mb": received[0] / 1e6,
    }
