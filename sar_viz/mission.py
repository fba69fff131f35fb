"""One search-and-rescue mission: reset(seed) then step() -> StepRecord, one walking step D each.

The loop reads like a control loop (../shared/DESIGN.md), one line a stage:
    sense -> update maps -> step automata -> allocate tasks -> assign search targets
    -> plan (team MPC) -> move robots -> record.
No file I/O, no plotting, no viser here. Viewers send `record.Command`s through `apply()`, which
take effect between steps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from sar_viz import auction, models
from sar_viz.config import ROBOT_KINDS, KindWeights, RobotConfig, Scenario
from sar_viz.maps import BeliefMap, TerrainMap
from sar_viz.mpc import Plan, SlopeWindow, TeamMPC, window_points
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
    SetWeights,
    StepRecord,
    SubjectState,
    TargetChoice,
)
from sar_viz.scltl import Automaton
from sar_viz.tasks import TaskAllocator, mapping_target
from sar_viz.world import World, draw_belief_points

UNTRAVERSABLE_HYSTERESIS = 0.9
"""O_E2 clears only when the slope falls below this fraction of `slope_limit`."""
STAGES = ("sense", "maps", "automata", "allocate", "assign", "mpc", "move", "metrics")
METRICS_GRID = 40
"""Metrics (average belief / terrain std) are averaged over a 40 x 40 grid each step: the
display grid (100 x 100) is only computed when a viewer asks for it."""


@dataclass(frozen=True)
class MissionOptions:
    """Switches a headless run or the GUI may set; None means "as the scenario says"."""

    conflict_resolution: bool | None = None
    traversability: bool | None = None
    slope_cost: bool | None = None
    wind: bool | None = None
    """Force O_E1 for every subject (None: from the scenario's wind zones)."""
    untraversable: bool | None = None
    """Force O_E2 for every subject (None: from the terrain estimate's slope)."""

    def as_dict(self) -> dict[str, bool | None]:
        return {
            "conflict_resolution": self.conflict_resolution,
            "traversability": self.traversability,
            "slope_cost": self.slope_cost,
            "wind": self.wind,
            "untraversable": self.untraversable,
        }


@dataclass
class _Robot:
    """Per-tick robot state (plain data)."""

    cfg: RobotConfig
    state: np.ndarray
    """Biped: (x, y, z, v, theta). Quadrotor: 10-D (x, y, z, vx, vy, vz, thx, thy, wx, wy)."""
    task: str = "SEARCH"
    subject: str | None = None
    target: tuple[float, float] = (0.0, 0.0)
    carrying: str | None = None
    steps_since_target: int = 0
    choice: TargetChoice | None = None
    target_index: int = -1
    """Index of the current search target among the candidates (-1: not a search target)."""

    @property
    def xy(self) -> np.ndarray:
        return self.state[:2]


@dataclass
class _Subject:
    id: str
    true_xy: np.ndarray
    xy: np.ndarray
    status: str = "unknown"
    carriers: tuple[str, ...] = ()
    rescued_by: str | None = None
    env: dict[str, bool] = field(default_factory=lambda: {"wind": False, "untraversable": False})


class Mission:
    """A whole mission. Expensive pieces (the team MPC) are built once and survive `reset`."""

    def __init__(self, scenario: Scenario, seed: int | None = None,
                 options: MissionOptions | None = None) -> None:
        self.scenario = scenario
        self.options = options or MissionOptions()
        self._mpc = TeamMPC(scenario)
        self._candidates = auction.candidate_grid(
            scenario.map.size_m, scenario.assignment.n_candidates
        )
        self._pending: list[Command] = []
        self._behaviour_of = {t.name: t.behaviour for t in scenario.tasks}
        self.reset(scenario.seed if seed is None else seed)

    # ------------------------------------------------------------------ lifecycle
    def reset(self, seed: int | None = None) -> StepRecord:
        sc = self.scenario
        self.seed = seed if seed is not None else getattr(self, "seed", sc.seed)
        self._rng = np.random.default_rng(self.seed)
        self._assign_cfg = replace(
            sc.assignment,
            conflict_resolution=_pick(self.options.conflict_resolution,
                                      sc.assignment.conflict_resolution),
            traversability=_pick(self.options.traversability, sc.assignment.traversability),
        )
        self._slope_cost = _pick(self.options.slope_cost, sc.mpc.slope_cost)
        self._forced_env = {
            s.id: {"wind": self.options.wind, "untraversable": self.options.untraversable}
            for s in sc.subjects
        }

        belief_points = draw_belief_points(sc, self._rng)
        self.world = World(sc, belief_points, self._rng)
        self.terrain = TerrainMap(sc.terrain_gp, sc.map)
        self.terrain.initialize(*self.world.initial_terrain_data(self._rng))
        self.belief = BeliefMap(sc.belief, sc.map, belief_points, self._rng)
        self.allocator = TaskAllocator(sc)
        self._mpc.reset()

        self._robots = {r.id: self._initial_robot(r) for r in sc.robots}
        self._subjects = {
            s.id: _Subject(s.id, np.array(p, float), np.array(p, float))
            for s, p in zip(sc.subjects, self.world.subject_positions, strict=True)
        }
        self._step = 0
        self._plan: Plan | None = None
        self._last_scores: dict[str, np.ndarray] = {}
        self._events: list[Event] = []
        self._force_retarget = False
        self._complete = False
        self._waiting: tuple = ()
        self._update_environment(initial=True)
        self._allocate()
        self._assign_search_targets(force=True)
        self.initial_record = self._record({s: 0.0 for s in STAGES} | {"tick": 0.0}, "ok",
                                           terrain_changed=True)
        """The step-0 record of the last reset (what `reset()` returned)."""
        return self.initial_record

    def _initial_robot(self, r: RobotConfig) -> _Robot:
        x, y, heading = r.start
        ground = float(self.world.terrain.elevation(np.array([[x, y]]))[0])
        if r.kind == "biped":
            state = np.array([x, y, ground + self.scenario.biped.com_height_m, 0.0, heading])
        else:
            state = np.zeros(10)
            state[:3] = (x, y, ground + self.scenario.quadrotor.cruise_altitude_m)
        return _Robot(cfg=r, state=state, target=(x, y))

    @property
    def step_index(self) -> int:
        return self._step

    @property
    def complete(self) -> bool:
        """Every subject is rescued (its automaton accepted) or cannot be (unsatisfiable)."""
        return self._complete

    @property
    def done(self) -> bool:
        """Complete, or at the scenario's step limit (`mission.max_steps`)."""
        return self._complete or self._step >= self.scenario.mission.max_steps

    def apply(self, command: Command) -> None:
        """Queue a viewer's command; it takes effect at the start of the next step.

        A command that names an unknown robot kind or subject, or carries a negative or
        non-finite weight, is refused here with a ValueError (the mission is left as it was)."""
        if isinstance(command, SetWeights):
            if command.kind not in ROBOT_KINDS:
                raise ValueError(f"SetWeights.kind: expected one of {ROBOT_KINDS}, "
                                 f"got {command.kind!r}")
            _check_weights("SetWeights", w_b=command.w_b, w_t=command.w_t, w_d=command.w_d)
        elif isinstance(command, SetAlphas):
            _check_weights("SetAlphas", alpha_b=command.alpha_b, alpha_t=command.alpha_t)
        elif isinstance(command, SetEnvironment):
            if command.subject is not None and command.subject not in self._forced_env:
                raise ValueError(f"SetEnvironment.subject: expected one of "
                                 f"{sorted(self._forced_env)}, got {command.subject!r}")
        elif not isinstance(command, SetAblation):
            raise ValueError(f"not a mission command: {command!r}")
        self._pending.append(command)

    # ------------------------------------------------------------------ the loop
    def step(self) -> StepRecord:
        t_tick = time.perf_counter()
        ms: dict[str, float] = {}
        self._events = []
        self._step += 1
        self._apply_pending()

        t = time.perf_counter()
        terrain_xy, terrain_z, clear_xy, detections = self._sense()
        ms["sense"] = _ms(t)
        t = time.perf_counter()
        terrain_version = self.terrain.version
        self.terrain.add_samples(terrain_xy, terrain_z)
        self.belief.add_no_subject(clear_xy)
        ms["maps"] = _ms(t)
        t = time.perf_counter()
        self._report_detections(detections)
        self._update_environment()
        ms["automata"] = _ms(t)
        t = time.perf_counter()
        self._allocate()
        ms["allocate"] = _ms(t)
        t = time.perf_counter()
        self._set_task_targets()
        self._assign_search_targets()
        ms["assign"] = _ms(t)
        t = time.perf_counter()
        plan = self._solve_mpc()
        ms["mpc"] = _ms(t)
        t = time.perf_counter()
        self._move(plan)
        self._pick_up_and_deliver()
        ms["move"] = _ms(t)
        t = time.perf_counter()
        status = "ok" if plan.fallback is None else f"fallback_{plan.fallback}"
        record = self._record(ms, status, self.terrain.version != terrain_version,
                              t_tick=t_tick, t_metrics=t)
        return record

    # ------------------------------------------------------------------ stages
    def _apply_pending(self) -> None:
        for cmd in self._pending:
            if isinstance(cmd, SetWeights):
                w = KindWeights(w_b=cmd.w_b, w_t=cmd.w_t, w_d=cmd.w_d)
                self._assign_cfg = replace(self._assign_cfg, **{cmd.kind: w})
                self._force_retarget = True
            elif isinstance(cmd, SetAlphas):
                self._assign_cfg = replace(self._assign_cfg, alpha_b=cmd.alpha_b,
                                           alpha_t=cmd.alpha_t)
                self._force_retarget = True
            elif isinstance(cmd, SetAblation):
                self._assign_cfg = replace(self._assign_cfg,
                                           conflict_resolution=cmd.conflict_resolution,
                                           traversability=cmd.traversability)
                self._slope_cost = cmd.slope_cost
                self._force_retarget = True
            elif isinstance(cmd, SetEnvironment):
                for sid in [cmd.subject] if cmd.subject else list(self._forced_env):
                    if sid in self._forced_env:
                        self._forced_env[sid] = {"wind": cmd.wind,
                                                 "untraversable": cmd.untraversable}
                self._emit("environment", f"environment set for {cmd.subject or 'all'}: "
                           f"wind={cmd.wind}, untraversable={cmd.untraversable}",
                           subject_id=cmd.subject)
        self._pending = []

    def _sense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[str, str]]]:
        """Terrain samples, "no subject" samples and detections of every robot (SPEC 2)."""
        xs, zs, clear = [], [], []
        detections: list[tuple[str, str]] = []
        unknown = [s for s in self._subjects.values() if s.status == "unknown"]
        hidden_xy = np.array([s.true_xy for s in unknown]).reshape(-1, 2)
        sensing = self.scenario.sensing
        every = {"biped": sensing.biped_terrain_every_steps,
                 "quadrotor": sensing.quad_terrain_every_steps}
        for robot in self._robots.values():
            kind = robot.cfg.kind
            mapping_only = kind == "quadrotor" and sensing.quad_terrain_tasks
            if self._step % every[kind] == 0 and (
                not mapping_only or robot.task in sensing.quad_terrain_tasks
            ):
                pxy, pz = self.world.sense_terrain(robot.xy, kind, self._rng)
                xs.append(pxy)
                zs.append(pz)
            clear.append(self.world.no_subject_samples(robot.xy, kind, self._rng, hidden_xy))
            for sid in self.world.detect_subjects(robot.xy, kind,
                                                  {s.id: s.true_xy for s in unknown}):
                detections.append((robot.cfg.id, sid))
        return (np.concatenate(xs) if xs else np.zeros((0, 2)),
                np.concatenate(zs) if zs else np.zeros(0),
                np.concatenate(clear).reshape(-1, 2), detections)

    def _report_detections(self, detections: list[tuple[str, str]]) -> None:
        for robot_id, sid in detections:
            subject = self._subjects[sid]
            if subject.status != "unknown":
                continue
            subject.status = "found"
            subject.env = self._environment_of(subject)  # the letter that goes with `found`
            self._emit("found", f"{robot_id} found {sid}", robot_id, sid)
            self._step_automaton(sid, "found")

    def _environment_of(self, subject: _Subject) -> dict[str, bool]:
        """O_E1 from the wind zones, O_E2 from the terrain estimate's slope around the subject
        (SPEC 6), unless a viewer forced them. O_E2 is only evaluated once a subject is found:
        before that nobody knows where to look, and it is the costly one."""
        forced = self._forced_env[subject.id]
        wind, untraversable = forced["wind"], forced["untraversable"]
        if wind is None:
            wind = self.world.wind_at(subject.true_xy)
        if untraversable is None:
            untraversable = (subject.status != "unknown"
                             and self._untraversable_at(subject.true_xy, subject.env))
        return {"wind": bool(wind), "untraversable": bool(untraversable)}

    def _update_environment(self, initial: bool = False) -> None:
        """The automaton steps when O_E1 / O_E2 change for a found subject that is not yet
        picked up (in transit the subject's environment no longer matters)."""
        for subject in self._subjects.values():
            if subject.status in ("carried", "rescued"):
                continue
            env = self._environment_of(subject)
            changed = env != subject.env
            subject.env = env
            if changed and not initial:
                self._emit("environment", f"{subject.id}: wind={env['wind']}, "
                           f"untraversable={env['untraversable']}", subject_id=subject.id)
            if changed and subject.status in ("found", "unsatisfiable"):
                self._step_automaton(subject.id, None)

    def _untraversable_at(self, xy: np.ndarray, current: dict[str, bool]) -> bool:
        """Max slope of the estimate around the subject above the limit; once set it clears
        only below 90 % of the limit, so a changing estimate cannot flip O_E2 every step."""
        env = self.scenario.environment
        ring = xy + env.untraversable_radius_m * _DISK
        slope = float(np.max(self.terrain.slope_magnitude_lookup(ring)))
        limit = env.slope_limit * (UNTRAVERSABLE_HYSTERESIS if current["untraversable"] else 1.0)
        return slope > limit

    def _step_automaton(self, sid: str, robot_obs: str | None) -> None:
        subject = self._subjects[sid]
        before = self.allocator.state(sid)
        if self.allocator.observe(sid, robot_obs, subject.env):
            self._emit("automaton_step",
                       f"{sid}: automaton {before} -> {self.allocator.state(sid)} "
                       f"(waits for {self.allocator.waiting_for(sid)})", subject_id=sid)
        if self.allocator.unsatisfiable(sid) and subject.status == "found":
            subject.status = "unsatisfiable"
            self._emit("unsatisfiable", f"{sid} cannot be rescued under the current "
                       "environment; the mission goes on with the others", subject_id=sid)
        elif subject.status == "unsatisfiable" and not self.allocator.unsatisfiable(sid):
            subject.status = "found"

    def _allocate(self) -> None:
        robots = [(r.cfg.id, r.cfg.kind, tuple(r.xy)) for r in self._robots.values()]
        positions = {s.id: tuple(s.xy) for s in self._subjects.values()}
        allocation = self.allocator.allocate(robots, positions)
        waiting = tuple(allocation.waiting)
        if waiting != self._waiting:
            for w in waiting:
                if w not in self._waiting:
                    self._emit("task_wait", f"{w.subject_id}: {w.task} waits: {w.reason}",
                               subject_id=w.subject_id)
            self._waiting = waiting
        for rid, (task, sid) in allocation.tasks.items():
            robot = self._robots[rid]
            if (task, sid) != (robot.task, robot.subject):
                self._emit("task_change", f"{rid}: {robot.task} -> {task}"
                           + (f" ({sid})" if sid else ""), rid, sid)
                robot.task, robot.subject = task, sid
                robot.steps_since_target = 10**9  # a task change asks for a new target
                robot.choice = None

    def _behaviour(self, robot: _Robot) -> str:
        return self._behaviour_of[robot.task]

    def _set_task_targets(self) -> None:
        """Rescue and mapping targets (paper Sec. V-B, V-C)."""
        R = np.array(self.scenario.map.rescue_xy_m)
        for robot in self._robots.values():
            behaviour = self._behaviour(robot)
            if behaviour == "rescue" and robot.subject is not None:
                subject = self._subjects[robot.subject]
                goal = R if subject.status == "carried" else subject.xy
                team = sorted(r.cfg.id for r in self._robots.values()
                              if r.task == robot.task and r.subject == robot.subject)
                robot.target = tuple(goal + self._carry_offset(robot.cfg.id, team))
            elif behaviour == "mapping":
                # the bipeds rescuing this mapping task's subject (carrying it, or on their way)
                carriers = [r for r in self._robots.values()
                            if r.cfg.kind == "biped" and r.subject == robot.subject
                            and self._behaviour(r) == "rescue"]
                if carriers:
                    centre = np.mean([r.xy for r in carriers], axis=0)
                    robot.target = _clip_to_map(
                        mapping_target(tuple(centre), self.scenario.mission.mapping_orbit_radius_m,
                                       self._step), self.scenario)

    def _carry_offset(self, rid: str, team: list[str]) -> np.ndarray:
        """Bipeds carrying together stand on either side of the subject, a comfortable distance
        apart inside the band [d_l, d_u]; the offset is perpendicular to the line to R."""
        if len(team) < 2:
            return np.zeros(2)
        mpc = self.scenario.mpc
        spacing = 0.5 * (mpc.d_lower_m + mpc.d_upper_m)
        R = np.array(self.scenario.map.rescue_xy_m)
        carrier_xy = np.mean([self._robots[r].xy for r in team], axis=0)
        direction = R - carrier_xy
        if np.linalg.norm(direction) < 1e-6:
            direction = np.array([1.0, 0.0])
        direction = direction / np.linalg.norm(direction)
        normal = np.array([-direction[1], direction[0]])
        k = team.index(rid)
        return normal * spacing * (k - (len(team) - 1) / 2.0)

    def _assign_search_targets(self, force: bool = False) -> None:
        """Consensus-based auction (paper Sec. V-A) when a searching robot reached its target,
        changed task, or has held its target for `retarget_every_steps` (SPEC 2)."""
        cfg = self._assign_cfg
        searchers = [r for r in self._robots.values() if self._behaviour(r) == "search"]
        for r in self._robots.values():
            r.steps_since_target += 1
        force = force or self._force_retarget
        self._force_retarget = False
        if not searchers:
            return
        due = {
            r.cfg.id for r in searchers
            if force
            or r.choice is None
            or np.linalg.norm(r.xy - np.array(r.target)) < cfg.reach_m
            or r.steps_since_target >= cfg.retarget_every_steps
        }
        if not due:
            return
        ucb = self.belief.ucb(self._candidates, cfg.alpha_b)
        result = auction.assign(
            [r.cfg.id for r in searchers],
            np.array([r.xy for r in searchers]),
            [r.cfg.kind for r in searchers],
            self._candidates,
            ucb,
            self.terrain.slope_magnitude_lookup,
            cfg,
            {"biped": self.scenario.biped.v_max_mps,
             "quadrotor": self.scenario.quadrotor.v_max_mps},
            self._rng,
            map_cfg=self.scenario.map,
            keep={r.cfg.id: r.target_index for r in searchers if r.cfg.id not in due},
        )
        # Only the robots that are due get a new target (SPEC 2: per robot); the others keep
        # theirs and the consensus plans around them. Re-auctioning the whole team whenever a
        # fast quadrotor reached its target made slow bipeds turn back and forth.
        for i, r in enumerate(searchers):
            self._last_scores[r.cfg.id] = result.total_scores[i]
            if r.cfg.id not in due:
                continue
            choice = TargetChoice(
                robot_id=r.cfg.id,
                target_m=tuple(float(v) for v in result.target_xy[i]),
                total=float(result.total[i]),
                belief=float(result.belief[i]),
                traversability=float(result.traversability[i]),
                time=float(result.time[i]),
            )
            r.target, r.choice, r.steps_since_target = choice.target_m, choice, 0
            r.target_index = int(result.target_index[i])

    def _solve_mpc(self) -> Plan:
        states = {rid: r.state for rid, r in self._robots.items()}
        targets = {rid: r.target for rid, r in self._robots.items()}
        windows: dict[str, SlopeWindow] = {}
        for rid, r in self._robots.items():
            if r.cfg.kind == "biped":
                pts = window_points(r.xy, self.scenario.mpc)
                windows[rid] = SlopeWindow.from_gradients(
                    r.xy, self.scenario.mpc, self.terrain.gradient(pts)
                )
        carrying_pairs = set()
        for subject in self._subjects.values():
            if subject.status == "carried" and len(subject.carriers) == 2:
                carrying_pairs.add(frozenset(subject.carriers))
        quad_ground = {
            rid: float(self.terrain.elevation_mean(r.xy[None, :])[0])
            for rid, r in self._robots.items() if r.cfg.kind == "quadrotor"
        }
        plan = self._mpc.solve(states, targets, windows, carrying_pairs=carrying_pairs,
                               quad_ground_m=quad_ground, slope_cost=self._slope_cost)
        if plan.fallback is not None:
            self._emit("solver_fallback", f"MPC {plan.status}: fell back to {plan.fallback}")
        self._plan = plan
        return plan

    def _move(self, plan: Plan) -> None:
        """Bipeds take one LIP step on the TRUE terrain; quadrotors fly the nonlinear plant."""
        sc = self.scenario
        for rid, robot in self._robots.items():
            u = plan.first_input(rid)
            if robot.cfg.kind == "biped":
                x, y, _, _, theta = robot.state
                grad = self.world.terrain.gradient(np.array([[x, y]]))[0]
                sag = grad[0] * math.cos(theta) + grad[1] * math.sin(theta)
                robot.state = models.lip_step(robot.state, u, sag, sc.biped, sc.mpc.step_s)
            else:
                robot.state = models.quad_step_plant(robot.state, u, sc.quadrotor, sc.mpc.step_s)
            robot.state[:2] = np.clip(robot.state[:2], 0.0, sc.map.size_m)
        for subject in self._subjects.values():
            if subject.status == "carried":
                subject.xy = np.mean([self._robots[c].xy for c in subject.carriers], axis=0)

    def _pick_up_and_deliver(self) -> None:
        """Capture and delivery radii: 0.5 m (quadrotor), 1.0 m from the subject (bipeds)."""
        sc = self.scenario
        R = np.array(sc.map.rescue_xy_m)
        for subject in self._subjects.values():
            team = [r for r in self._robots.values()
                    if r.subject == subject.id and self._behaviour(r) == "rescue"]
            if not team:
                continue
            kind = team[0].cfg.kind
            radius = (sc.quadrotor.capture_radius_m if kind == "quadrotor"
                      else sc.biped.capture_radius_m)
            if subject.status == "found":
                task = next(t for t in sc.tasks if t.name == team[0].task)
                if len(team) >= task.n_min and all(
                    np.linalg.norm(r.xy - subject.xy) <= radius + self._carry_reach(team)
                    for r in team
                ):
                    subject.status = "carried"
                    subject.carriers = tuple(r.cfg.id for r in team)
                    for r in team:
                        r.carrying = subject.id
                    self._emit("picked_up", f"{subject.id} picked up by "
                               + ", ".join(subject.carriers), subject_id=subject.id)
            elif subject.status == "carried" and np.linalg.norm(subject.xy - R) <= radius:
                subject.status = "rescued"
                subject.rescued_by = kind
                subject.xy = R.copy()
                for cid in subject.carriers:
                    self._robots[cid].carrying = None
                self._emit("delivered", f"{subject.id} delivered to R by {kind}",
                           subject_id=subject.id)
                obs = "rescued_quad" if kind == "quadrotor" else "rescued_biped"
                self._step_automaton(subject.id, obs)
        # Not latched: a viewer may lift the wind that made a subject unsatisfiable.
        complete = all(self.allocator.accepted(s) or self._subjects[s].status == "unsatisfiable"
                       for s in self._subjects)
        if complete and not self._complete:
            self._emit("mission_complete", f"mission complete at step {self._step}")
        self._complete = complete

    def _carry_reach(self, team: list[_Robot]) -> float:
        """Bipeds stand beside the subject, so each may be half the carry spacing further."""
        if len(team) < 2:
            return 0.0
        mpc = self.scenario.mpc
        return 0.25 * (mpc.d_lower_m + mpc.d_upper_m)

    # ------------------------------------------------------------------ records and views
    def _emit(self, kind: str, message: str, robot_id: str | None = None,
              subject_id: str | None = None) -> None:
        self._events.append(Event(self._step, kind, message, robot_id, subject_id))

    def _record(self, ms: dict[str, float], mpc_status: str, terrain_changed: bool,
                t_tick: float | None = None, t_metrics: float | None = None) -> StepRecord:
        metrics = self._metrics()
        if t_metrics is not None:
            ms["metrics"] = _ms(t_metrics)
        if t_tick is not None:
            ms["tick"] = _ms(t_tick)
        robots = []
        for rid, r in self._robots.items():
            lateral = 0.0
            if r.cfg.kind == "biped":
                grad = self.world.terrain.gradient(r.xy[None, :])[0]
                theta = r.state[4]
                lateral = abs(-grad[0] * math.sin(theta) + grad[1] * math.cos(theta))
                heading = float(theta)
            else:
                heading = float(math.atan2(r.state[4], r.state[3])) if np.hypot(
                    r.state[3], r.state[4]) > 0.05 else 0.0
            plan_m = (self._plan.states[rid][:, :3].copy() if self._plan is not None
                      else np.repeat(r.state[None, :3], self.scenario.mpc.horizon + 1, axis=0))
            robots.append(RobotState(
                id=rid, kind=r.cfg.kind, position_m=tuple(float(v) for v in r.state[:3]),
                heading_rad=heading, task=r.task, subject=r.subject,
                target_m=tuple(float(v) for v in r.target), plan_m=plan_m,
                carrying=r.carrying, lateral_slope=float(lateral),
            ))
        subjects = tuple(
            SubjectState(
                id=s.id, true_position_m=tuple(float(v) for v in s.true_xy), status=s.status,
                position_m=tuple(float(v) for v in s.xy),
                automaton_state=self.allocator.state(s.id),
                automaton_waiting_for=self.allocator.waiting_for(s.id),
                rescued_by=s.rescued_by, wind=s.env["wind"],
                untraversable=s.env["untraversable"],
            )
            for s in self._subjects.values()
        )
        return StepRecord(
            step=self._step, t_s=self._step * self.scenario.mpc.step_s, robots=tuple(robots),
            subjects=subjects,
            targets=tuple(r.choice for r in self._robots.values()
                          if r.choice is not None and self._behaviour(r) == "search"),
            events=tuple(self._events),
            metrics=metrics, stage_ms=dict(ms), mpc_status=mpc_status,
            terrain_changed=terrain_changed, mission_complete=self._complete,
        )

    def _metrics(self) -> Metrics:
        """Averages over a fixed grid of cell centres (the terrain GP tracks its variance)."""
        sx, sy = self.scenario.map.size_m
        xs = (np.arange(METRICS_GRID) + 0.5) * sx / METRICS_GRID
        ys = (np.arange(METRICS_GRID) + 0.5) * sy / METRICS_GRID
        return Metrics(
            avg_belief=self.belief.average_mean(xs, ys),
            avg_terrain_std=self.terrain.average_std(xs, ys),
            n_terrain_points=self.terrain.n,
            n_belief_points=self.belief.n,
        )

    def terrain_grid(self) -> GridView:
        g = self.terrain.grid()
        return GridView(g.xs, g.ys, {"mean": g.mean, "std": g.std, "slope": g.slope_mag},
                        self.terrain.version)

    def belief_grid(self) -> GridView:
        g = self.belief.grid()
        return GridView(g.xs, g.ys, {"mean": g.mean, "std": g.std}, self.belief.version)

    def truth_grid(self, n: int = 80) -> GridView:
        sx, sy = self.scenario.map.size_m
        xs, ys = np.linspace(0, sx, n), np.linspace(0, sy, n)
        X, Y = np.meshgrid(xs, ys)
        z = self.world.terrain.elevation(np.column_stack([X.ravel(), Y.ravel()])).reshape(X.shape)
        return GridView(xs, ys, {"elevation": z}, 0)

    def candidates(self) -> np.ndarray:
        return self._candidates

    def candidate_scores(self) -> dict[str, np.ndarray]:
        return dict(self._last_scores)

    def automata(self) -> dict[str, AutomatonView]:
        """Each subject's minimal automaton as plain data (for drawing it)."""
        return {s.id: automaton_view(s.id, self.allocator.automaton(s.id))
                for s in self.scenario.subjects}


def automaton_view(subject_id: str, a: Automaton) -> AutomatonView:
    return AutomatonView(
        subject_id=subject_id, formula=a.formula, atoms=a.atoms, states=a.states,
        initial=a.initial, accepting=tuple(sorted(a.accepting)), sink=a.sink,
        edges=tuple((s, t, guard) for s in a.states for guard, t in a.guards(s)),
        descriptions=tuple(a.describe(s) for s in a.states),
    )


_angles = np.linspace(0.0, 2.0 * math.pi, 12, endpoint=False)
_DISK = np.concatenate([
    np.zeros((1, 2)),
    0.5 * np.column_stack([np.cos(_angles), np.sin(_angles)]),
    np.column_stack([np.cos(_angles), np.sin(_angles)]),
])
"""Unit-disk probe points for the O_E2 slope check around a subject."""


def _check_weights(command: str, **values: float) -> None:
    for name, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{command}.{name}: expected a finite number >= 0, got {value!r}")


def _pick(override: bool | None, default: bool) -> bool:
    return default if override is None else override


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3


def _clip_to_map(xy: tuple[float, float], scenario: Scenario) -> tuple[float, float]:
    sx, sy = scenario.map.size_m
    return (float(np.clip(xy[0], 0.0, sx)), float(np.clip(xy[1], 0.0, sy)))
