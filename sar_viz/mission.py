"""One search-and-rescue mission: reset(seed) then step() -> StepRecord, one walking step D each.

A mission is four roles (do-mpc's model / controller / simulator / estimator split, DESIGN.md):

    simulator   ground truth, the robots' plants, sensors, pick-up and delivery
    estimator   the terrain and belief maps (GPs, paper Sec. III)
    supervisor  the subjects' automata, environment observations, task allocation (Sec. IV)
    planner     search assignment and the team MPC (Sec. V, VI)

and `step()` is the paper's loop, one line a role. No file I/O, no plotting, no viser here.
Viewers send `record.Command`s through `apply()`, which take effect between steps.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from sar_viz.config import MAX_WIND_ZONES, ROBOT_KINDS, Scenario, TaskConfig, WindZoneConfig
from sar_viz.enums import EventKind, SubjectStatus
from sar_viz.estimator.belief_process import BeliefProcess, RemoteBeliefMap
from sar_viz.estimator.estimator import METRICS_GRID, Estimator
from sar_viz.estimator.maps import BeliefMap, TerrainMap, uses_local_gp
from sar_viz.events import EventLog
from sar_viz.kinds import profile
from sar_viz.messages import CarryTeam, PickUp, RescueTeam
from sar_viz.planner.planner import Planner, RobotView
from sar_viz.planner.policies import PolicyError, registry
from sar_viz.record import (
    AddWindZone,
    AutomatonView,
    Command,
    GridView,
    ItemState,
    Metrics,
    RemoveWindZone,
    RobotState,
    SetAblation,
    SetAlphas,
    SetEnvironment,
    SetPolicy,
    SetWeights,
    StepRecord,
    SubjectState,
)
from sar_viz.regions import anchor
from sar_viz.simulator.simulator import Simulator
from sar_viz.simulator.world import World, draw_belief_points
from sar_viz.supervisor.scltl import Automaton
from sar_viz.supervisor.supervisor import UNTRAVERSABLE_HYSTERESIS, Supervisor
from sar_viz.timing import StageClock

__all__ = ["METRICS_GRID", "STAGES", "UNTRAVERSABLE_HYSTERESIS", "WIND_MID_RADIUS_M", "Mission",
           "MissionOptions", "automaton_view"]

STAGES = ("sense", "maps", "automata", "allocate", "assign", "mpc", "move", "metrics")
WIND_MID_RADIUS_M = 1.5
"""Radius of the wind zone `MissionOptions.wind_mid` raises at a found subject [m]."""
FloatArray = NDArray[np.float64]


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
    wind_mid: bool = False
    """Wind rises at a subject's location right after it is found (a wind zone of radius
    `WIND_MID_RADIUS_M` appears there at the end of that step, after its rescuers were
    allocated), for every subject whose formula observes `wind`: the next step observes O_E1 and
    the automaton hands the subject over mid-mission (paper Fig. 5e, SPEC section 6)."""

    def as_dict(self) -> dict[str, bool | None]:
        return {
            "conflict_resolution": self.conflict_resolution,
            "traversability": self.traversability,
            "slope_cost": self.slope_cost,
            "wind": self.wind,
            "untraversable": self.untraversable,
            "wind_mid": self.wind_mid,
        }


class Mission:
    """A whole mission. Expensive pieces (the team MPC) are built once and survive `reset`
    (which renews only the MPC's block solvers' state, FATROP's, which would otherwise carry
    over: a reset mission is the same as a new one, to the bit)."""

    def __init__(self, scenario: Scenario, seed: int | None = None,
                 options: MissionOptions | None = None, *, mpc_processes: int = 1,
                 belief_process: bool = False) -> None:
        """`mpc_processes=2` solves the MPC's blocks on two processes, this one and a helper
        (the same records as one, to the bit: `sar_viz.planner.mpc.pool`); `belief_process`
        keeps a large map's belief in a helper process, which learns a step's data while this
        one learns the terrain's (the same records, to the bit:
        `sar_viz.estimator.belief_process`). `close()` stops the helpers, as do collecting the
        mission and leaving the interpreter."""
        self.scenario = scenario
        self.options = options or MissionOptions()
        self.events = EventLog()
        self.planner = Planner(scenario, mpc_processes=mpc_processes)
        # only a map on the local GP learns in the helper (an exact-GP map is cheap)
        self._belief_host = (BeliefProcess.start() if belief_process and uses_local_gp(
            scenario.map, scenario.belief.cell_m) else None)
        self._pending: list[Command] = []
        self.seed = scenario.seed if seed is None else seed
        self.reset(self.seed)

    @classmethod
    def on_processes(cls, scenario: Scenario, processes: int, *, seed: int | None = None,
                     options: MissionOptions | None = None) -> Mission:
        """A mission on `processes` processes, as `serve`, `run` and `bench` run one: with
        two, both helpers, the MPC's second lane and (on a large map) the belief map's. They
        work in different stages of the tick, so two cores suffice for both."""
        return cls(scenario, seed=seed, options=options, mpc_processes=processes,
                   belief_process=int(processes) > 1)

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Stop the helper processes, if any (the mission still steps, in one process)."""
        self.planner.close()
        if self._belief_host is not None:
            self._belief_host.close()

    def reset(self, seed: int | None = None) -> StepRecord:
        """A new mission with `seed` (None: the current one); returns its step-0 record."""
        sc, opt = self.scenario, self.options
        self.seed = self.seed if seed is None else seed
        self._rng = np.random.default_rng(self.seed)
        self._step = 0
        self.events.begin(0)
        # The order of the draws is the mission's: belief points, subjects, terrain data T,
        # belief samples; then per step sensing and the auction's ellipse samples.
        belief_points = draw_belief_points(sc, self._rng)
        self.world = World(sc, belief_points, self._rng)
        self.simulator = Simulator(sc, self.world)
        self.estimator = Estimator(sc, self.world.initial_terrain_data(self._rng), belief_points,
                                   self._rng, belief_host=self._belief_host)
        self.supervisor = Supervisor(sc, self.events,
                                     {"wind": opt.wind, "untraversable": opt.untraversable})
        self.planner.reset(
            replace(sc.assignment,
                    conflict_resolution=_pick(opt.conflict_resolution,
                                              sc.assignment.conflict_resolution),
                    traversability=_pick(opt.traversability, sc.assignment.traversability)),
            _pick(opt.slope_cost, sc.mpc.slope_cost),
            self.seed,
        )
        self._update_environment(initial=True)
        self._update_propositions()
        self._allocate()
        self.planner.assign_search_targets(self._robot_views(), self.belief_map, self.terrain_map,
                                           self._rng, force=True)
        if self.planner.policy_failure is not None:
            self.events.emit(EventKind.POLICY_ERROR, str(self.planner.policy_failure))
        self._wind_rising: list[str] = []
        """Subjects at which `wind_mid` raises wind at the end of this step."""
        self.initial_record = self._record(self.estimator.metrics(),
                                           {s: 0.0 for s in STAGES} | {"tick": 0.0}, "ok",
                                           terrain_changed=True)
        """The step-0 record of the last reset (what `reset()` returned)."""
        return self.initial_record

    @property
    def step_index(self) -> int:
        return self._step

    @property
    def policies(self) -> tuple[str, str]:
        """The search and motion policies planning now (the scenario's, or a `SetPolicy`'s)."""
        return self.planner.search_name, self.planner.motion_name

    @property
    def complete(self) -> bool:
        """Every subject is rescued (its automaton accepted) or cannot be (unsatisfiable), and
        the mission automaton, if any, accepted or was violated (docs/missions.md)."""
        return self.supervisor.complete

    @property
    def done(self) -> bool:
        """Complete, or at the scenario's step limit (`mission.max_steps`)."""
        return self.complete or self._step >= self.scenario.mission.max_steps

    @property
    def terrain_map(self) -> TerrainMap:
        """The terrain estimate (`data()`, `predict(xy)`, ...)."""
        return self.estimator.terrain_map

    @property
    def belief_map(self) -> BeliefMap | RemoteBeliefMap:
        """The subject-location belief (with `belief_process`, on a large map, a
        `RemoteBeliefMap`: the same methods, its state in the helper process)."""
        return self.estimator.belief_map

    @property
    def belief_helper_pid(self) -> int | None:
        """The belief map's helper process while it runs (`belief_process`)."""
        host = self._belief_host
        return None if host is None else host.pid

    def belief_helper_peak_rss_mb(self) -> float | None:
        """The belief map's helper's peak resident memory so far [MB] (None: none runs)."""
        host = self._belief_host
        return None if host is None or not host.alive else host.peak_rss_mb()

    @property
    def terrain(self) -> TerrainMap:
        warnings.warn("Mission.terrain is deprecated; use Mission.terrain_map",
                      DeprecationWarning, stacklevel=2)
        return self.terrain_map

    @property
    def belief(self) -> BeliefMap | RemoteBeliefMap:
        warnings.warn("Mission.belief is deprecated; use Mission.belief_map",
                      DeprecationWarning, stacklevel=2)
        return self.belief_map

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
            ids = [s.id for s in self.scenario.subjects]
            if command.subject is not None and command.subject not in ids:
                raise ValueError(f"SetEnvironment.subject: expected one of {sorted(ids)}, "
                                 f"got {command.subject!r}")
        elif isinstance(command, AddWindZone):
            _check_wind_zone(command, self.scenario.map.size_m)
            n = self._wind_zone_count_after_pending()
            if n >= MAX_WIND_ZONES:  # the scenario loader's bound holds for added zones too
                raise ValueError(f"AddWindZone: expected at most {MAX_WIND_ZONES} wind zones, "
                                 f"the mission has {n} already")
        elif isinstance(command, RemoveWindZone):
            n = self._wind_zone_count_after_pending()
            index = command.index
            if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n:
                raise ValueError(f"RemoveWindZone.index: expected an index of a wind zone "
                                 f"(0 to {n - 1}), got {index!r}" if n else
                                 f"RemoveWindZone.index: there is no wind zone, got {index!r}")
        elif isinstance(command, SetPolicy):
            roles: tuple[tuple[registry.Role, str | None], ...] = (
                ("search", command.search), ("motion", command.motion))
            for role, name in roles:
                if name is not None and name not in registry.names(role):
                    raise ValueError(f"SetPolicy.{role}: expected one of "
                                     f"{', '.join(registry.names(role))}, got {name!r}")
        elif not isinstance(command, SetAblation):
            raise ValueError(f"not a mission command: {command!r}")
        self._pending.append(command)

    def _wind_zone_count_after_pending(self) -> int:
        """How many wind zones the world has once the queued commands took effect."""
        n = len(self.world.wind_zones)
        for cmd in self._pending:
            n += isinstance(cmd, AddWindZone) - isinstance(cmd, RemoveWindZone)
        return n

    # ------------------------------------------------------------------ the loop
    def step(self) -> StepRecord:
        """One walking step of the whole team (the paper's Fig. 1 loop)."""
        clock = StageClock()
        self._step += 1
        self.events.begin(self._step)
        self._apply_pending()
        sim, est, sup, plan = self.simulator, self.estimator, self.supervisor, self.planner

        with clock("sense"):
            y = sim.sense(self._step, {r: t for r, (t, _) in sup.tasks.items()}, sup.hidden(),
                          self._rng)
        with clock("maps"):
            terrain_changed = est.update(y)
        with clock("automata"):
            hidden = sup.hidden()
            sup.report_detections(y.detections, self._subject_xy(), self.world.wind_at,
                                  self.terrain_map.slope_magnitude)
            if self.options.wind_mid:
                self._wind_rising = [sid for sid in hidden - sup.hidden()
                                     if self._reads_wind(sid)]
            self._update_environment()
            self._update_propositions()
        with clock("allocate"):
            self._allocate()
        with clock("assign"):
            robots = self._robot_views()
            plan.set_task_targets(robots, self._subject_xy(), self._statuses(), self._step,
                                  self._carry_goals())
            plan.assign_search_targets(robots, self.belief_map, self.terrain_map, self._rng,
                                       step=self._step)
        with clock("mpc"):
            motion = plan.plan_motion(robots, self.terrain_map, self._carrying_pairs(),
                                      self.events)
        if plan.policy_failure is not None:
            self.events.emit(EventKind.POLICY_ERROR, str(plan.policy_failure))
        with clock("move"):
            sim.move(motion)
            self._hand_over()
            self._raise_wind()
        with clock("metrics"):
            metrics = est.metrics()
        status = "ok" if motion.fallback is None else f"fallback_{motion.fallback}"
        return self._record(metrics, clock.ms | {"tick": clock.total_ms()}, status,
                            terrain_changed)

    # ------------------------------------------------------------------ glue between the roles
    def _apply_pending(self) -> None:
        for cmd in self._pending:
            if isinstance(cmd, SetEnvironment):
                self.supervisor.set_forced(cmd.subject, cmd.wind, cmd.untraversable)
            elif isinstance(cmd, AddWindZone):
                # The ground truth changes; this step's automata stage observes it (O_E1) at
                # the found subjects, as it does a scenario zone (paper Sec. IV).
                zone = WindZoneConfig((float(cmd.center_m[0]), float(cmd.center_m[1])),
                                      float(cmd.radius_m))
                self.world.wind_zones = (*self.world.wind_zones, zone)
            elif isinstance(cmd, RemoveWindZone):
                zones = self.world.wind_zones
                self.world.wind_zones = zones[:cmd.index] + zones[cmd.index + 1:]
            else:
                try:
                    self.planner.apply(cmd)
                except PolicyError as exc:  # a plugin that cannot be made: keep the policies
                    self.events.emit(EventKind.POLICY_ERROR, str(exc))
        self._pending = []

    def _subject_xy(self) -> dict[str, FloatArray]:
        return {sid: s.xy for sid, s in self.simulator.subjects.items()}

    def _statuses(self) -> dict[str, SubjectStatus]:
        return {sid: k.status for sid, k in self.supervisor.subjects.items()}

    def _update_environment(self, initial: bool = False) -> None:
        self.supervisor.update_environment(
            {sid: s.hide_xy for sid, s in self.simulator.subjects.items()}, self.world.wind_at,
            self.terrain_map.slope_magnitude, initial=initial)

    def _update_propositions(self) -> None:
        """The declared propositions from the robots' own positions and the terrain estimate
        (nothing happens in a scenario that declares none)."""
        if self.supervisor.propositions is None:
            return
        robots = [(r.id, r.kind.value, (float(r.xy[0]), float(r.xy[1])))
                  for r in self.simulator.robots.values()]
        items = {i: (bool(it.carriers), it.delivered) for i, it in self.simulator.items.items()}
        self.supervisor.update_propositions(
            robots, self._step * self.scenario.mpc.step_s,
            lambda xy: self.terrain_map.predict(xy)[1], items, self.world.wind_mask,
            self.terrain_map.slope_magnitude)

    def _allocate(self) -> None:
        robots = [(r.id, r.kind.value, (float(r.xy[0]), float(r.xy[1])))
                  for r in self.simulator.robots.values()]
        # the team knows where a subject is once it is found (and then where it is carried)
        positions = {sid: (float(s.xy[0]), float(s.xy[1]))
                     for sid, s in self.simulator.subjects.items()
                     if self.supervisor.status(sid) is not SubjectStatus.UNKNOWN}
        for change in self.supervisor.allocate(robots, positions):
            self.planner.on_task_change(change.robot_id)

    def _robot_views(self) -> list[RobotView]:
        sup = self.supervisor
        return [RobotView(r.id, r.profile, r.state, *sup.tasks[r.id], sup.behaviour(r.id))
                for r in self.simulator.robots.values()]

    def _reads_wind(self, subject_id: str) -> bool:
        """The subject's formula reads O_E1 (under the name its scenario gives it)."""
        allocator = self.supervisor.allocator
        wind = allocator.atoms.environment.get("wind")
        return wind is not None and wind in allocator.automaton(subject_id).atoms

    def _raise_wind(self) -> None:
        """`wind_mid`: the environment changes at the subjects found this step (ground truth: a
        wind zone appears; the team observes it through O_E1 from the next step on)."""
        for sid in self._wind_rising:
            xy = self.simulator.subjects[sid].hide_xy
            zone = WindZoneConfig((float(xy[0]), float(xy[1])), WIND_MID_RADIUS_M)
            self.world.wind_zones = (*self.world.wind_zones, zone)
        self._wind_rising = []

    def _carrying_pairs(self) -> set[frozenset[str]]:
        pairs = {frozenset(s.carriers) for s in self.simulator.subjects.values()
                 if s.carried and len(s.carriers) == 2}
        return pairs | {frozenset(it.carriers) for it in self.simulator.items.values()
                        if len(it.carriers) == 2}

    def _carry_destination(self, task: TaskConfig) -> tuple[tuple[float, float] | None, float]:
        """Where a carry task delivers (None: its subject is not found yet) and within what
        distance of it: a region's anchor (a disc's radius; a polygon: the capture radius), a
        found subject's position (the carriers' capture radius)."""
        capture = max(p.capture_radius_m(self.scenario) for p in
                      (profile(k) for k in task.robots))
        if task.to_subject is not None:
            if self.supervisor.status(task.to_subject) is SubjectStatus.UNKNOWN:
                return None, capture
            xy = self.simulator.subjects[task.to_subject].xy
            return (float(xy[0]), float(xy[1])), capture
        region = next(r for r in self.scenario.regions if r.name == task.region)
        return anchor(region), region.radius_m if region.radius_m is not None else capture

    def _carry_goals(self) -> dict[str, tuple[float, float]]:
        """Per carry task: where its robots go now (the item, then its destination)."""
        goals = {}
        for t in self.scenario.tasks:
            if t.behaviour != "carry":
                continue
            item = self.simulator.items[str(t.item)]
            dest = self._carry_destination(t)[0]
            goal = dest if item.carriers and dest is not None else tuple(item.xy)
            goals[t.name] = (float(goal[0]), float(goal[1]))
        return goals

    def _hand_over(self) -> None:
        """Pick-ups and deliveries of this step, reported to the supervisor."""
        sup = self.supervisor
        teams = [RescueTeam(sid, team, task.n_min, sup.status(sid) is SubjectStatus.FOUND)
                 for sid, team, task in sup.rescue_teams()]
        for handover in self.simulator.pick_up_and_deliver(teams):
            if isinstance(handover, PickUp):
                sup.report_pickup(handover)
            else:
                sup.report_delivery(handover)
        if self.simulator.items:
            carries = [CarryTeam(str(t.item), team, t.n_min, *self._carry_destination(t))
                       for t, team in sup.carry_teams()]
            for item_handover in self.simulator.carry_items(carries):
                sup.report_item(item_handover)
        sup.update_complete(self._step)

    # ------------------------------------------------------------------ records and views
    def _record(self, metrics: Metrics, ms: dict[str, float], mpc_status: str,
                terrain_changed: bool) -> StepRecord:
        sup, plan = self.supervisor, self.planner
        horizon = self.scenario.mpc.horizon
        robots = []
        for rid, r in self.simulator.robots.items():
            task, subject = sup.tasks[rid]
            plan_m = (plan.plan.states[rid][:, :3].copy() if plan.plan is not None
                      else np.repeat(r.state[None, :3], horizon + 1, axis=0))
            target = plan.robots[rid].target
            terms = dict(plan.plan.costs.get(rid, {})) if plan.plan is not None else {}
            robots.append(RobotState(
                id=rid, kind=r.kind, position_m=(float(r.state[0]), float(r.state[1]),
                                                 float(r.state[2])),
                heading_rad=r.profile.heading_rad(r.state), task=task, subject=subject,
                target_m=(float(target[0]), float(target[1])), plan_m=plan_m,
                carrying=r.carrying, lateral_slope=float(self.simulator.lateral_slope(rid)),
                plan_cost=float(sum(terms.values())) if terms else math.nan,
                plan_cost_terms=terms,
            ))
        subjects = []
        for sid, s in self.simulator.subjects.items():
            k = sup.subjects[sid]
            subjects.append(SubjectState(
                id=sid, true_position_m=(float(s.hide_xy[0]), float(s.hide_xy[1])),
                status=k.status, position_m=(float(s.xy[0]), float(s.xy[1])),
                automaton_state=sup.allocator.state(sid),
                automaton_waiting_for=sup.allocator.waiting_for(sid),
                rescued_by=k.rescued_by, wind=k.env["wind"], untraversable=k.env["untraversable"],
            ))
        targets = tuple(c for rid, p in plan.robots.items()
                        if (c := p.choice) is not None and sup.behaviour(rid).value == "search")
        return StepRecord(
            step=self._step, t_s=self._step * self.scenario.mpc.step_s, robots=tuple(robots),
            subjects=tuple(subjects), targets=targets, events=self.events.events(),
            metrics=metrics, stage_ms=ms, mpc_status=mpc_status,
            terrain_changed=terrain_changed, mission_complete=self.complete,
            conflicts=plan.conflicts, extra=self._mission_extra(),
            items=tuple(ItemState(it.id, (float(it.xy[0]), float(it.xy[1])), it.carriers,
                                  it.delivered) for it in self.simulator.items.values()),
        )

    def _mission_extra(self) -> dict[str, object]:
        """`StepRecord.extra` of a scenario with declared propositions (docs/missions.md): the
        true ones, and the mission automaton's state, what it waits for (the closest goal) and
        every goal it pursues at once (`MissionTracker.next_propositions`). Empty otherwise,
        so the paper's scenarios record exactly what they did before."""
        sup = self.supervisor
        if sup.propositions is None:
            return {}
        extra: dict[str, object] = {"propositions": sorted(sup.propositions.true())}
        mission = sup.allocator.mission
        if mission is not None:
            extra["mission"] = {"state": mission.state, "accepted": mission.accepted,
                                "violated": mission.violated,
                                "waiting_for": sup.allocator.mission_waiting_for(),
                                "pursuing": list(mission.next_propositions())}
        return extra

    def terrain_grid(self) -> GridView:
        return self.estimator.terrain_grid()

    def belief_grid(self) -> GridView:
        return self.estimator.belief_grid()

    def truth_grid(self, n: int = 80) -> GridView:
        """The TRUE terrain on an n x n grid, for display only (the planner never sees it)."""
        sx, sy = self.scenario.map.size_m
        xs, ys = np.linspace(0, sx, n), np.linspace(0, sy, n)
        return GridView(xs, ys, {"elevation": self.world.terrain.grid(xs, ys)}, 0)

    def candidates(self) -> FloatArray:
        return self.planner.candidates

    def candidate_scores(self) -> dict[str, FloatArray]:
        return dict(self.planner.last_scores)

    def automata(self) -> dict[str, AutomatonView]:
        """Each subject's minimal automaton as plain data (for drawing it)."""
        return {s.id: automaton_view(s.id, self.supervisor.allocator.automaton(s.id))
                for s in self.scenario.subjects}


def automaton_view(subject_id: str, a: Automaton) -> AutomatonView:
    return AutomatonView(
        subject_id=subject_id, formula=a.formula, atoms=a.atoms, states=a.states,
        initial=a.initial, accepting=tuple(sorted(a.accepting)), sink=a.sink,
        edges=tuple((s, t, guard) for s in a.states for guard, t in a.guards(s)),
        descriptions=tuple(a.describe(s) for s in a.states),
    )


def _check_weights(command: str, **values: float) -> None:
    for name, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{command}.{name}: expected a finite number >= 0, got {value!r}")


def _check_wind_zone(command: AddWindZone, size_m: tuple[float, float]) -> None:
    center, radius = command.center_m, command.radius_m
    w, h = size_m
    ok = (isinstance(center, tuple | list) and len(center) == 2
          and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                  for v in center))
    if not ok or not (0.0 <= center[0] <= w and 0.0 <= center[1] <= h):
        raise ValueError(f"AddWindZone.center_m: expected a point inside the map [0, {w:g}] x "
                         f"[0, {h:g}], got {center!r}")
    # At most the map's diagonal, as the scenario loader's zones: a larger one covers no more,
    # and the wind test squares it (1e308 overflowed mid-run).
    diagonal = math.hypot(w, h)
    if not (isinstance(radius, int | float) and not isinstance(radius, bool)
            and math.isfinite(radius) and 0.0 < radius <= diagonal):
        raise ValueError(f"AddWindZone.radius_m: expected a number in (0, {diagonal:.4g}] (the "
                         f"map's diagonal), got {radius!r}")


def _pick(override: bool | None, default: bool) -> bool:
    return default if override is None else override
