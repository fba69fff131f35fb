"""The planner role: search assignment and the team MPC (do-mpc's `controller`).

Each tick it gives every robot a target (paper Sec. V: the consensus-based auction for the
searchers, the subject or R for rescuers, an orbit around the carriers for the mapper) and
plans the team's next N steps with the terrain-aware MPC (paper Sec. VI), building each walking
robot's terrain window from the terrain estimate. It reads the maps, never the ground truth.

`Planner` is the role's composition root: it takes the `Scenario` and hands each part its own
sections (the auction its `AssignmentConfig` and `MapConfig`, the MPC its `MPCConfig`, kind
sections and the team's ids through `TeamMPC.for_scenario`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sar_viz.config import AssignmentConfig, KindWeights, Scenario
from sar_viz.enums import EventKind, SubjectStatus, TaskBehaviour
from sar_viz.events import EventLog
from sar_viz.kinds import PROFILES, KindProfile
from sar_viz.messages import BeliefEstimate, Plan, TerrainEstimate
from sar_viz.planner import auction
from sar_viz.planner.mpc.team import SlopeWindow, TeamMPC, window_spacing_m
from sar_viz.planner.orbit import mapping_target
from sar_viz.record import Command, SetAblation, SetAlphas, SetWeights, TargetChoice

FloatArray = NDArray[np.float64]
NEW_TARGET_NOW = 10**9
"""`steps_since_target` of a robot that must get a new search target at the next assignment."""


@dataclass
class RobotPlanState:
    """What the planner keeps per robot between ticks (plain data)."""

    target: tuple[float, float]
    """Current navigation target [m]."""
    choice: TargetChoice | None = None
    """The search target's candidate and score terms (None: not chosen by the auction)."""
    target_index: int = -1
    """Index of the search target among the candidates (-1: not a search target)."""
    steps_since_target: int = 0


@dataclass(frozen=True)
class RobotView:
    """What the planner needs to know of a robot this tick."""

    id: str
    profile: KindProfile
    state: FloatArray
    task: str
    subject_id: str | None
    behaviour: TaskBehaviour

    @property
    def xy(self) -> FloatArray:
        return self.state[:2]


class Planner:
    """Search assignment + team MPC. The MPC (CasADi, IPOPT) is built once and survives resets."""

    def __init__(self, scenario: Scenario, *, mpc_processes: int = 1) -> None:
        """`mpc_processes=2` solves the MPC's blocks on two processes (the same plans;
        `sar_viz.planner.mpc.pool`)."""
        self.scenario = scenario
        self.mpc = TeamMPC.for_scenario(scenario, processes=mpc_processes)
        self.candidates = auction.candidate_grid(scenario.map.size_m,
                                                 scenario.assignment.n_candidates)
        self.assign_cfg: AssignmentConfig = scenario.assignment
        self.slope_cost = scenario.mpc.slope_cost
        self.robots: dict[str, RobotPlanState] = {}
        self.last_scores: dict[str, FloatArray] = {}
        self.plan: Plan | None = None
        self.retired = np.zeros(len(self.candidates), dtype=bool)
        """Candidates some robot has reached (`AssignmentConfig.retire_reached`)."""
        self._force_retarget = False
        self._v_max = {k.value: p.v_max_mps(scenario) for k, p in PROFILES.items()}
        self._carry_sides: dict[str, tuple[str, ...]] = {}
        """Per subject, its rescue team ordered along the offset normal (see `_carry_offset`)."""

    def reset(self, assign_cfg: AssignmentConfig, slope_cost: bool) -> None:
        """A new mission: targets at the robots' starts, a cold MPC."""
        self.assign_cfg = assign_cfg
        self.slope_cost = slope_cost
        self.robots = {r.id: RobotPlanState(target=(r.start[0], r.start[1]))
                       for r in self.scenario.robots}
        self.last_scores = {}
        self.plan = None
        self.retired[:] = False
        self._force_retarget = False
        self._carry_sides = {}
        self.mpc.reset()

    def apply(self, command: Command) -> None:
        """Weights, alphas and ablations take effect at the next assignment, for everyone."""
        cfg = self.assign_cfg
        if isinstance(command, SetWeights):
            # AssignmentConfig has one KindWeights field per kind, named by the kind
            weights: dict[str, Any] = {
                command.kind: KindWeights(w_b=command.w_b, w_t=command.w_t, w_d=command.w_d)}
            self.assign_cfg = replace(cfg, **weights)
        elif isinstance(command, SetAlphas):
            self.assign_cfg = replace(cfg, alpha_b=command.alpha_b, alpha_t=command.alpha_t)
        elif isinstance(command, SetAblation):
            self.assign_cfg = replace(cfg, conflict_resolution=command.conflict_resolution,
                                      traversability=command.traversability)
            self.slope_cost = command.slope_cost
        else:
            return
        self._force_retarget = True

    def on_task_change(self, robot_id: str) -> None:
        """A robot that changed task gets a new target at the next assignment."""
        state = self.robots[robot_id]
        state.steps_since_target = NEW_TARGET_NOW
        state.choice = None

    # -- targets of rescue and mapping (paper Sec. V-B, V-C) -----------------------------------
    def set_task_targets(self, robots: Sequence[RobotView], subject_xy: Mapping[str, FloatArray],
                         subject_status: Mapping[str, SubjectStatus], step: int) -> None:
        """Rescuers go to their subject (carriers to R); the mapper orbits the carriers."""
        R = np.array(self.scenario.map.rescue_xy_m)
        for robot in robots:
            if robot.behaviour is TaskBehaviour.RESCUE and robot.subject_id is not None:
                carried = subject_status[robot.subject_id] is SubjectStatus.CARRIED
                goal = R if carried else subject_xy[robot.subject_id]
                team = sorted((r for r in robots
                               if r.task == robot.task and r.subject_id == robot.subject_id),
                              key=lambda r: r.id)
                self.robots[robot.id].target = tuple(
                    goal + self._carry_offset(robot.id, robot.subject_id, team, R))
            elif robot.behaviour is TaskBehaviour.MAPPING:
                # the robots rescuing this mapping task's subject (carrying it, or on their way)
                carriers = [r for r in robots if r.subject_id == robot.subject_id
                            and r.behaviour is TaskBehaviour.RESCUE]
                if carriers:
                    centre = np.mean([r.xy for r in carriers], axis=0)
                    orbit = mapping_target(tuple(centre),
                                           self.scenario.mission.mapping_orbit_radius_m, step)
                    self.robots[robot.id].target = self._clip_to_map(orbit)

    def _carry_offset(self, rid: str, subject_id: str, team: list[RobotView],
                      R: FloatArray) -> FloatArray:
        """Robots carrying together stand on either side of the subject, a comfortable distance
        apart inside the band [d_l, d_u]; the offset is perpendicular to the line to R.

        Each robot takes the side it is on when the team forms (its order along the normal),
        and keeps it while the team lasts. Sides by robot id made two bipeds that approached
        from the "wrong" sides cross each other, which the band's lower edge forbids: they
        pressed together at d_l - eps and every MPC tick of the pair took 200-500 ms."""
        if len(team) < 2:
            return np.zeros(2)
        mpc = self.scenario.mpc
        spacing = 0.5 * (mpc.d_lower_m + mpc.d_upper_m)
        direction = R - np.mean([r.xy for r in team], axis=0)
        if np.linalg.norm(direction) < 1e-6:
            direction = np.array([1.0, 0.0])
        direction = direction / np.linalg.norm(direction)
        normal = np.array([-direction[1], direction[0]])
        order = self._carry_sides.get(subject_id)
        if order is None or sorted(order) != [r.id for r in team]:
            order = tuple(r.id for r in sorted(team, key=lambda r: float(r.xy @ normal)))
            self._carry_sides[subject_id] = order
        k = order.index(rid)
        offset: FloatArray = normal * spacing * (k - (len(team) - 1) / 2.0)
        return offset

    def _clip_to_map(self, xy: tuple[float, float]) -> tuple[float, float]:
        sx, sy = self.scenario.map.size_m
        return (float(np.clip(xy[0], 0.0, sx)), float(np.clip(xy[1], 0.0, sy)))

    # -- search assignment (paper Sec. V-A) -----------------------------------------------------
    def assign_search_targets(self, robots: Sequence[RobotView], belief: BeliefEstimate,
                              terrain: TerrainEstimate, rng: np.random.Generator,
                              force: bool = False) -> None:
        """Consensus-based auction when a searching robot reached its target, changed task, or
        has held its target for `retarget_every_steps` (SPEC 2)."""
        cfg = self.assign_cfg
        searchers = [r for r in robots if r.behaviour is TaskBehaviour.SEARCH]
        for state in self.robots.values():
            state.steps_since_target += 1
        if cfg.retire_reached:
            self._retire_reached(robots)
        force = force or self._force_retarget
        self._force_retarget = False
        if not searchers:
            return
        due = {
            r.id for r in searchers
            if force
            or self.robots[r.id].choice is None
            or np.linalg.norm(r.xy - np.array(self.robots[r.id].target)) < cfg.reach_m
            or self.robots[r.id].steps_since_target >= cfg.retarget_every_steps
        }
        if not due:
            return
        result = auction.assign(auction.AssignmentInputs(
            robot_ids=[r.id for r in searchers],
            robot_xy=np.array([r.xy for r in searchers]),
            robot_kinds=[r.profile.kind.value for r in searchers],
            candidates=self.candidates,
            # only where the auction needs it (bounded mode scores a bounded set per robot)
            belief_ucb=lambda idx: belief.ucb(self.candidates[idx], cfg.alpha_b),
            slope_magnitude=terrain.slope_magnitude_lookup,
            cfg=cfg,
            v_max_by_kind=self._v_max,
            map_cfg=self.scenario.map,
            step_s=self.scenario.mpc.step_s,
            retired=self.retired if cfg.retire_reached else None,
            keep={r.id: self.robots[r.id].target_index for r in searchers if r.id not in due},
        ), rng)
        # Only the robots that are due get a new target (SPEC 2: per robot); the others keep
        # theirs and the consensus plans around them. Re-auctioning the whole team whenever a
        # fast quadrotor reached its target made slow bipeds turn back and forth.
        for i, r in enumerate(searchers):
            self.last_scores[r.id] = result.total_scores[i]
            if r.id not in due:
                continue
            choice = TargetChoice(
                robot_id=r.id,
                target_m=(float(result.target_xy[i][0]), float(result.target_xy[i][1])),
                total=float(result.total[i]),
                belief=float(result.belief[i]),
                traversability=float(result.traversability[i]),
                time=float(result.time[i]),
            )
            state = self.robots[r.id]
            state.target, state.choice, state.steps_since_target = choice.target_m, choice, 0
            state.target_index = int(result.target_index[i])

    def _retire_reached(self, robots: Sequence[RobotView]) -> None:
        """Candidates within `reach_m` of any robot are explored: no longer targets, until
        every candidate is (then the search starts over)."""
        reach2 = self.assign_cfg.reach_m ** 2
        for r in robots:
            d = self.candidates - r.xy
            self.retired |= d[:, 0] ** 2 + d[:, 1] ** 2 <= reach2
        if self.retired.all():
            self.retired[:] = False

    # -- the team MPC (paper Sec. VI) -----------------------------------------------------------
    def _window(self, xy: FloatArray, terrain: TerrainEstimate) -> SlopeWindow:
        """A biped's terrain window: the map's mean gradient on the window's k x k grid
        (`window_points` order: row i * k + j is x index i, y index j)."""
        cfg = self.scenario.mpc
        k, h = cfg.window_cells, window_spacing_m(cfg)
        origin = np.asarray(xy, dtype=float) - cfg.window_half_m
        gx, gy = terrain.gradient_grid(origin[0] + h * np.arange(k), origin[1] + h * np.arange(k))
        grads = np.stack([gx.T, gy.T], axis=-1).reshape(-1, 2)  # image (y, x) -> (x, y) rows
        return SlopeWindow.from_gradients(xy, cfg, grads)

    def plan_motion(self, robots: Sequence[RobotView], terrain: TerrainEstimate,
                    carrying_pairs: set[frozenset[str]], events: EventLog) -> Plan:
        """Plan every robot's next N steps toward its target."""
        states = {r.id: r.state for r in robots}
        targets = {r.id: self.robots[r.id].target for r in robots}
        windows: dict[str, SlopeWindow] = {}
        ground: dict[str, float] = {}
        for r in robots:
            if r.profile.walks_on_terrain:
                windows[r.id] = self._window(r.xy, terrain)
            else:
                ground[r.id] = float(terrain.elevation_mean(r.xy[None, :])[0])
        plan = self.mpc.solve(states, targets, windows, carrying_pairs=carrying_pairs,
                              quad_ground_m=ground, slope_cost=self.slope_cost)
        if plan.fallback is not None:
            events.emit(EventKind.SOLVER_FALLBACK,
                        f"MPC {plan.status}: fell back to {plan.fallback}")
        self.plan = plan
        return plan
