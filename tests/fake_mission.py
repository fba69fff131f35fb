"""A fake mission with the real `sar_viz.mission.Mission` interface, for the app's tests.

It is cheap (no GP, no MPC) so app tests can run many ticks quickly, and it is scriptable:
`fail_next_step` makes the next `step()` raise, and every applied command is kept in `applied`.
Robots walk straight at their targets; the terrain estimate converges to the truth around the
robots (its version bumps each step). Each subject's real automaton (`sar_viz.supervisor.tasks.
SubjectTracker` on the scenario's formula) steps on `found`, on environment changes and on the
rescue, and picks the team: S1 goes to a quadrotor without wind and to the two bipeds with wind
(SPEC section 1), which is all a viewer needs to show.

The module also mimics `sar_viz.scenario` (`load_scenario`, `list_scenarios`, `ScenarioError`)
and offers `make_mission(scenario, seed)`, so it can serve as a `--backend` of
`python -m sar_viz.app`.
"""

from __future__ import annotations

import math

import numpy as np

from sar_viz.config import (
    ROBOT_OBSERVATIONS,
    BeliefConfig,
    EnvironmentConfig,
    MapConfig,
    MPCConfig,
    RobotConfig,
    Scenario,
    SubjectConfig,
    TerrainGPConfig,
    WindZoneConfig,
)
from sar_viz.mission import automaton_view
from sar_viz.record import (
    AutomatonView,
    Command,
    Event,
    GridView,
    Metrics,
    RobotState,
    SetAblation,
    SetAlphas,
    SetEnvironment,
    SetPolicy,
    SetWeights,
    StepRecord,
    SubjectState,
    TargetChoice,
)
from sar_viz.supervisor.scltl import compile_scltl
from sar_viz.supervisor.tasks import UNSATISFIABLE, SubjectTracker


class ScenarioError(ValueError):
    """A scenario that cannot be loaded (mirrors `sar_viz.scenario.ScenarioError`)."""


def fake_scenario(name: str = "fake_tiny", wind_zone: bool = False,
                  size_m: tuple[float, float] = (20.0, 20.0)) -> Scenario:
    """The fake's 20 x 20 m scenario; `size_m` scales the map and every position with it."""
    k = size_m[0] / 20.0, size_m[1] / 20.0
    robots = (
        RobotConfig("biped_0", "biped", (2.0 * k[0], 2.0 * k[1], 0.0)),
        RobotConfig("biped_1", "biped", (3.0 * k[0], 2.0 * k[1], 0.0)),
        RobotConfig("quad_0", "quadrotor", (2.0 * k[0], 3.0 * k[1], 0.0)),
        RobotConfig("quad_1", "quadrotor", (3.0 * k[0], 3.0 * k[1], 0.0)),
    )
    subjects = (SubjectConfig("S1", "S1", (6.0 * k[0], 6.0 * k[1])),
                SubjectConfig("S2", "S2", (14.0 * k[0], 12.0 * k[1])))
    zones = (WindZoneConfig((6.0 * k[0], 6.0 * k[1]), 2.0),) if wind_zone else ()
    return Scenario(
        name=name, description=f"fake {size_m[0]:g} x {size_m[1]:g} m, 2 bipeds, 2 quadrotors",
        robots=robots, subjects=subjects, seed=3, source="<fake>",
        map=MapConfig(size_m=size_m, rescue_xy_m=(19.0 * k[0], 19.0 * k[1])),
        terrain_gp=TerrainGPConfig(display_grid=40), mpc=MPCConfig(horizon=6),
        environment=EnvironmentConfig(wind_zones=zones),
        # the fake's S1 is close to the team on purpose: app tests reach it in a few steps
        belief=BeliefConfig(min_start_distance_m=0.0),
    )


_SCENARIOS = {
    "fake_tiny": "fake 20 x 20 m, 2 bipeds, 2 quadrotors",
    "fake_windy": "fake, with a wind zone over S1",
    "fake_large": "fake 100 x 100 m (camera framing at scale)",
    "fake_broken": "a scenario that fails to load",
}


def list_scenarios() -> list[tuple[str, str]]:
    return list(_SCENARIOS.items())


def load_scenario(name_or_path: str) -> Scenario:
    if name_or_path == "fake_tiny":
        return fake_scenario()
    if name_or_path == "fake_windy":
        return fake_scenario("fake_windy", wind_zone=True)
    if name_or_path == "fake_large":
        return fake_scenario("fake_large", size_m=(100.0, 100.0))
    if name_or_path == "fake_broken":
        raise ScenarioError("fake_broken.toml: [robots] expected at least one robot")
    raise ScenarioError(f"unknown scenario {name_or_path!r}")


def make_mission(scenario: Scenario, seed: int | None) -> FakeMission:
    return FakeMission(scenario, seed)


def _truth(xy: np.ndarray) -> np.ndarray:
    x, y = xy[..., 0], xy[..., 1]
    return (0.6 * np.exp(-((x - 8) ** 2 + (y - 12) ** 2) / 8.0)
            - 0.4 * np.exp(-((x - 15) ** 2 + (y - 5) ** 2) / 6.0) + 0.02 * x + 0.01 * y)


class FakeMission:
    def __init__(self, scenario: Scenario, seed: int | None = None, options: object = None):
        self.scenario = scenario
        self.applied: list[Command] = []
        self.fail_next_step = False
        self.n_steps = 0
        self.reset(scenario.seed if seed is None else seed)

    # -- lifecycle ---------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> StepRecord:
        sc = self.scenario
        self.seed = sc.seed if seed is None else seed
        self.rng = np.random.default_rng(self.seed)
        n = sc.terrain_gp.display_grid
        # Everything below is laid out on a 20 x 20 m map and scaled to the scenario's.
        self.k = np.array(sc.map.size_m, dtype=float) / 20.0
        self.xs = np.linspace(0.0, sc.map.size_m[0], n)
        self.ys = np.linspace(0.0, sc.map.size_m[1], n)
        gx, gy = np.meshgrid(self.xs / self.k[0], self.ys / self.k[1])
        self.grid_xy = np.stack([gx * self.k[0], gy * self.k[1]], -1)
        self.truth = _truth(np.stack([gx, gy], -1))
        self.std = np.full_like(self.truth, sc.terrain_gp.signal_std_m)
        self.belief = np.exp(-((gx - 6) ** 2 + (gy - 6) ** 2) / 8.0) + np.exp(
            -((gx - 14) ** 2 + (gy - 12) ** 2) / 8.0)
        self.version = 0
        self.belief_version = 0
        self.step_index = 0
        self.pos = {r.id: np.array(r.start[:2], float) for r in sc.robots}
        self.heading = {r.id: float(r.start[2]) for r in sc.robots}
        self.task = {r.id: ("SEARCH", None) for r in sc.robots}
        self.target = {r.id: tuple(self.rng.uniform(1, 19, 2) * self.k) for r in sc.robots}
        self.subjects = {s.id: {"xy": np.array(s.position_m, float), "status": "unknown",
                                "by": None} for s in sc.subjects}
        self.trackers = {s.id: SubjectTracker(s.id, compile_scltl(sc.formulas[s.formula]),
                                              ROBOT_OBSERVATIONS) for s in sc.subjects}
        self.forced_wind: bool | None = None
        self.forced_untrav: bool | None = None
        self.weights = {"biped": sc.assignment.biped, "quadrotor": sc.assignment.quadrotor}
        self.ablation = SetAblation()
        self.policies = (self.scenario.planner.search, self.scenario.planner.motion)
        self.scores: dict[str, np.ndarray] = {}
        self._candidates = np.stack(np.meshgrid(np.linspace(1, 19, 10) * self.k[0],
                                                np.linspace(1, 19, 10) * self.k[1]),
                                    -1).reshape(-1, 2)
        self.choices = tuple(self._choice(rid) for rid in self.pos)
        self.initial_record = self._record(())
        return self.initial_record

    @property
    def complete(self) -> bool:
        return all(s["status"] == "rescued" for s in self.subjects.values())

    @property
    def done(self) -> bool:
        return self.complete or self.step_index >= self.scenario.mission.max_steps

    def automata(self) -> dict[str, AutomatonView]:
        # The real automata of the scenario's formulas: cheap, and what a viewer draws.
        return {s.id: automaton_view(s.id, compile_scltl(self.scenario.formulas[s.formula]))
                for s in self.scenario.subjects}

    def apply(self, command: Command) -> None:
        self.applied.append(command)
        if isinstance(command, SetEnvironment):
            self.forced_wind, self.forced_untrav = command.wind, command.untraversable
        elif isinstance(command, SetWeights):
            from sar_viz.config import KindWeights

            self.weights[command.kind] = KindWeights(command.w_b, command.w_t, command.w_d)
        elif isinstance(command, SetAblation):
            self.ablation = command
        elif isinstance(command, SetAlphas):
            pass
        elif isinstance(command, SetPolicy):
            self.policies = (command.search or self.policies[0],
                             command.motion or self.policies[1])

    # -- grids -------------------------------------------------------------------------------
    def terrain_grid(self) -> GridView:
        mean = self.truth * (1.0 - self.std / self.scenario.terrain_gp.signal_std_m)
        gy, gx = np.gradient(mean, self.ys, self.xs)
        return GridView(self.xs, self.ys, {"mean": mean, "std": self.std.copy(),
                                           "slope": np.hypot(gx, gy)}, self.version)

    def belief_grid(self) -> GridView:
        return GridView(self.xs, self.ys, {"mean": self.belief.copy(),
                                           "std": 1.0 - self.belief.clip(0, 1)},
                        self.belief_version)

    def truth_grid(self) -> GridView:
        return GridView(self.xs, self.ys, {"elevation": self.truth.copy()}, 0)

    def candidates(self) -> np.ndarray:
        return self._candidates

    def candidate_scores(self) -> dict[str, np.ndarray]:
        return dict(self.scores)

    # -- the loop ----------------------------------------------------------------------------
    def wind_at(self, xy: np.ndarray) -> bool:
        if self.forced_wind is not None:
            return self.forced_wind
        return any(np.hypot(*(xy - np.array(z.center_m))) <= z.radius_m
                   for z in self.scenario.environment.wind_zones)

    def _choice(self, rid: str) -> TargetChoice:
        w = self.weights[self._kind(rid)]
        d = np.linalg.norm(self._candidates - self.pos[rid], axis=1)
        belief = np.interp(self._candidates[:, 0] / self.k[0], [0, 20], [0.2, 0.8])
        self.scores[rid] = w.w_b * belief - w.w_d * d / 5.0
        k = int(np.argmax(self.scores[rid] + self.rng.normal(0, 0.3, len(d))))
        self.target[rid] = tuple(self._candidates[k])
        return TargetChoice(rid, self.target[rid], float(self.scores[rid][k]),
                            float(belief[k]), 0.0, float(-d[k]))

    def _observe(self, sid: str, obs: str | None, env: dict[str, bool] | None,
                 events: list[Event]) -> None:
        tracker = self.trackers[sid]
        before = tracker.state
        if tracker.observe(obs, env):
            events.append(Event(self.step_index, "automaton_step",
                                f"{sid}: automaton {before} -> {tracker.state}", None, sid))

    def _kind(self, rid: str) -> str:
        return next(r.kind for r in self.scenario.robots if r.id == rid)

    def step(self) -> StepRecord:
        if self.fail_next_step:
            self.fail_next_step = False
            raise RuntimeError("fake MPC exploded")
        self.step_index += 1
        self.n_steps += 1
        sc = self.scenario
        events: list[Event] = []
        R = np.array(sc.map.rescue_xy_m)
        for sid, s in self.subjects.items():
            tracker = self.trackers[sid]
            env = {"wind": self.wind_at(s["xy"]), "untraversable": bool(self.forced_untrav)}
            if s["status"] == "unknown" and any(np.linalg.norm(p - s["xy"]) < 2.0
                                                for p in self.pos.values()):
                s["status"] = "found"
                events.append(Event(self.step_index, "found", f"{sid} found", None, sid))
                self._observe(sid, "found", env, events)
            elif s["status"] in ("found", "unsatisfiable"):
                self._observe(sid, None, env, events)
            if s["status"] in ("found", "unsatisfiable"):
                unsat = tracker.next_observation() == UNSATISFIABLE
                s["status"] = "unsatisfiable" if unsat else "found"
                if unsat:  # nobody can rescue it now: its robots go back to searching
                    for rid in self.pos:
                        if self.task[rid][1] == sid:
                            self.task[rid] = ("SEARCH", None)
            if s["status"] == "found":
                biped = tracker.next_observation() == "rescued_biped"
                team = ("biped_0", "biped_1") if biped else ("quad_0",)
                task = "RESCUE_BIPED" if len(team) == 2 else "RESCUE_QUAD"
                for rid in self.pos:
                    if self.task[rid][1] == sid and rid not in team:
                        self.task[rid] = ("SEARCH", None)
                for rid in team:
                    self.task[rid] = (task, sid)
                    self.target[rid] = tuple(s["xy"])
                if all(np.linalg.norm(self.pos[r] - s["xy"]) < 1.0 for r in team):
                    s["status"], s["team"] = "carried", team
            if s["status"] == "carried":
                s["xy"] = np.mean([self.pos[r] for r in s["team"]], axis=0)
                for rid in s["team"]:
                    self.target[rid] = tuple(R)
                if np.linalg.norm(s["xy"] - R) < 1.0:
                    s["status"] = "rescued"
                    s["by"] = "biped" if len(s["team"]) == 2 else "quadrotor"
                    self._observe(sid, f"rescued_{'biped' if s['by'] == 'biped' else 'quad'}",
                                  None, events)
                    for rid in s["team"]:
                        self.task[rid] = ("SEARCH", None)
        choices = []
        for rid, p in self.pos.items():
            if self.task[rid][0] == "SEARCH" and (
                    np.linalg.norm(p - self.target[rid]) < 0.5 or self.step_index % 10 == 0):
                choices.append(self._choice(rid))
            v = (0.4 if self._kind(rid) == "biped" else 1.5) * sc.mpc.step_s
            delta = np.asarray(self.target[rid]) - p
            dist = float(np.linalg.norm(delta))
            if dist > 1e-9:
                self.heading[rid] = math.atan2(delta[1], delta[0])
                self.pos[rid] = p + delta * min(1.0, v / dist)
            near = np.linalg.norm(self.grid_xy - self.pos[rid], axis=-1) < 2.5
            self.std[near] *= 0.9
            self.belief[near] *= 0.95
        if choices:
            self.choices = tuple(choices)
        self.version += 1
        self.belief_version += 1
        return self._record(tuple(events))

    def _record(self, events: tuple[Event, ...]) -> StepRecord:
        sc = self.scenario
        robots = []
        for r in sc.robots:
            p = self.pos[r.id]
            ground = float(_truth(p))
            z = ground + (sc.biped.com_height_m if r.kind == "biped"
                          else sc.quadrotor.cruise_altitude_m)
            tgt = np.asarray(self.target[r.id])
            ts = np.linspace(0.0, 1.0, sc.mpc.horizon + 1)[:, None]
            plan_xy = p + ts * (tgt - p) * min(1.0, 3.0 / max(np.linalg.norm(tgt - p), 1e-9))
            plan = np.concatenate([plan_xy, np.full((len(ts), 1), z)], 1)
            carrying = next((sid for sid, s in self.subjects.items()
                             if s["status"] == "carried" and r.id in s.get("team", ())), None)
            # A stand-in for the MPC objective: squared distance left at the horizon's end.
            target_cost = float(np.sum((plan_xy[-1] - tgt) ** 2))
            robots.append(RobotState(
                r.id, r.kind, (float(p[0]), float(p[1]), z), self.heading[r.id],
                self.task[r.id][0], self.task[r.id][1], tuple(self.target[r.id]), plan,
                carrying, 0.1 * abs(math.sin(p[0])) if r.kind == "biped" else 0.0,
                plan_cost=target_cost + 0.01, plan_cost_terms={"target": target_cost,
                                                               "input": 0.01}))
        subjects = tuple(
            SubjectState(sid, tuple(sc.subjects[i].position_m), s["status"],
                         (float(s["xy"][0]), float(s["xy"][1])), self.trackers[sid].state,
                         self.trackers[sid].next_observation() or "accepted",
                         s["by"], self.wind_at(s["xy"]), bool(self.forced_untrav))
            for i, (sid, s) in enumerate(self.subjects.items()))
        metrics = Metrics(float(self.belief.mean()), float(self.std.mean()), 40 + self.version,
                          80 + self.version)
        return StepRecord(
            step=self.step_index, t_s=self.step_index * sc.mpc.step_s, robots=tuple(robots),
            subjects=subjects, targets=self.choices, events=events, metrics=metrics,
            stage_ms={"sense": 0.1, "mpc": 0.2, "tick": 0.4},
            mpc_status="ok" if self.step_index % 7 else "fallback_shifted",
            terrain_changed=True, mission_complete=self.done)

