"""The simulator role: ground truth, the robots' plants, their sensors, pick-up and delivery.

It is the only role that holds the true terrain and where the subjects really are (do-mpc's
`simulator`): the others see the world through its `Measurements` and the pick-ups and
deliveries it reports. Bipeds step by the LIP map on the TRUE terrain, quadrotors fly the
nonlinear plant (each kind's `plant_step`, `sar_viz.kinds`).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sar_viz.config import RobotConfig, Scenario
from sar_viz.enums import RobotKind
from sar_viz.kinds import KindProfile, profile
from sar_viz.messages import (
    CarryTeam,
    Delivery,
    Handover,
    ItemDelivery,
    ItemPickUp,
    Measurements,
    PickUp,
    Plan,
    RescueTeam,
)
from sar_viz.simulator.world import World

FloatArray = NDArray[np.float64]


@dataclass
class SimRobot:
    """A robot's true state (plain data)."""

    cfg: RobotConfig
    profile: KindProfile
    state: FloatArray
    """Biped: (x, y, z, v, theta). Quadrotor: 10-D (x, y, z, vx, vy, vz, thx, thy, wx, wy)."""
    carrying: str | None = None
    """Id of the subject it carries."""

    @property
    def id(self) -> str:
        return self.cfg.id

    @property
    def kind(self) -> RobotKind:
        return self.profile.kind

    @property
    def xy(self) -> FloatArray:
        return self.state[:2]


@dataclass
class SimSubject:
    """A subject's true whereabouts."""

    id: str
    hide_xy: FloatArray
    """Where it hides (its true position until picked up) [m]."""
    xy: FloatArray
    """Where it is now: moves with its carriers [m]."""
    carriers: tuple[str, ...] = ()
    delivered: bool = False

    @property
    def carried(self) -> bool:
        return bool(self.carriers) and not self.delivered


@dataclass
class SimItem:
    """An item's true whereabouts (the team knows them: its own things, docs/missions.md)."""

    id: str
    xy: FloatArray
    """Where it is now: moves with its carriers [m]."""
    carriers: tuple[str, ...] = ()
    delivered: bool = False


def item_start(scenario: Scenario, item_id: str) -> tuple[float, float]:
    """Where an item starts: its point, or its region's anchor."""
    from sar_viz.regions import anchor

    it = next(i for i in scenario.items if i.id == item_id)
    if it.position_m is not None:
        return (float(it.position_m[0]), float(it.position_m[1]))
    return anchor(next(r for r in scenario.regions if r.name == it.region))


class Simulator:
    """True robots and subjects of one mission over `world`."""

    def __init__(self, scenario: Scenario, world: World) -> None:
        self.scenario = scenario
        self.world = world
        self.robots: dict[str, SimRobot] = {}
        for r in scenario.robots:
            prof = profile(r.kind)
            ground = float(world.terrain.elevation(np.array([[r.start[0], r.start[1]]]))[0])
            self.robots[r.id] = SimRobot(r, prof, prof.initial_state(scenario, r.start, ground))
        for kind in dict.fromkeys(r.kind for r in scenario.robots):
            profile(kind).prepare(scenario)
        self.subjects: dict[str, SimSubject] = {
            s.id: SimSubject(s.id, np.array(p, float), np.array(p, float))
            for s, p in zip(scenario.subjects, world.subject_positions, strict=True)
        }
        self.items: dict[str, SimItem] = {
            it.id: SimItem(it.id, np.array(item_start(scenario, it.id), float))
            for it in scenario.items}

    # -- sensors ---------------------------------------------------------------------------------
    def sense(self, step: int, tasks: Mapping[str, str], hidden: Collection[str],
              rng: np.random.Generator) -> Measurements:
        """Every robot's elevation samples, "no subject" samples and detections (SPEC 2).

        `tasks` is each robot's task name (a kind may sense terrain only on some tasks);
        `hidden` the subjects not found yet: only those can be detected. "No subject" reports
        cover the detection footprint wherever the hidden subjects are (a sensor never consults
        the position of a subject it has not detected; one inside the footprint is detected).
        """
        xs: list[FloatArray] = []
        noise: list[FloatArray] = []
        clear: list[FloatArray] = []
        detections: list[tuple[str, str]] = []
        unknown_ids = tuple(sid for sid in self.subjects if sid in hidden)
        unknown_xy = np.array([self.subjects[sid].hide_xy[:2] for sid in unknown_ids],
                              dtype=float).reshape(-1, 2)
        for robot in self.robots.values():
            sensing = robot.profile.sensing(self.scenario)
            if step % sensing.terrain_every_steps == 0 and (
                not sensing.terrain_tasks or tasks[robot.id] in sensing.terrain_tasks
            ):
                pxy, pn = self.world.draw_terrain_samples(robot.xy, robot.kind, rng,
                                                          self.footprint_radius_m(robot.id))
                xs.append(pxy)
                noise.append(pn)
            clear.append(self.world.no_subject_samples(robot.xy, robot.kind, rng))
            for sid in self.world.detect_among(robot.xy, robot.kind, unknown_ids, unknown_xy):
                detections.append((robot.id, sid))
        # every robot's points measured in one evaluation of the ground truth (the draws above
        # are in `sense_terrain`'s order: the same points and noise as one call per robot)
        terrain_xy = np.concatenate(xs) if xs else np.zeros((0, 2))
        return Measurements(
            terrain_xy=terrain_xy,
            terrain_z=(self.world.measure_elevations(terrain_xy, np.concatenate(noise)) if xs
                       else np.zeros(0)),
            clear_xy=np.concatenate(clear).reshape(-1, 2),
            detections=tuple(detections),
        )

    def footprint_radius_m(self, robot_id: str) -> float:
        """What a robot's range sensor sees now: a flying robot's footprint grows with its
        height above the TRUE ground (its sensor measures ranges, not the map)."""
        robot = self.robots[robot_id]
        sensing = robot.profile.sensing(self.scenario)
        if not sensing.height_follows_state:
            return sensing.footprint_radius_m()
        ground = float(self.world.terrain.elevation(robot.xy[None, :])[0])
        return sensing.footprint_radius_m(float(robot.state[2]) - ground)

    # -- plants ----------------------------------------------------------------------------------
    def move(self, plan: Plan) -> None:
        """Apply each robot's first planned input to its plant; carried subjects ride along."""
        size = self.scenario.map.size_m
        for rid, robot in self.robots.items():
            robot.state = robot.profile.plant_step(self.scenario, robot.state,
                                                   plan.first_input(rid),
                                                   self.world.terrain.gradient)
            robot.state[:2] = np.clip(robot.state[:2], 0.0, size)
        for subject in self.subjects.values():
            if subject.carried:
                subject.xy = np.mean([self.robots[c].xy for c in subject.carriers], axis=0)
        for item in self.items.values():
            if item.carriers:
                item.xy = np.mean([self.robots[c].xy for c in item.carriers], axis=0)

    def lateral_slope(self, robot_id: str) -> float:
        """|lateral slope| of the TRUE terrain under a ground robot in its heading frame (paper
        Fig. 5b), 0 for a robot that flies."""
        robot = self.robots[robot_id]
        if not robot.profile.walks_on_terrain:
            return 0.0
        grad = self.world.terrain.gradient(robot.xy[None, :])[0]
        theta = robot.profile.heading_rad(robot.state)
        return abs(float(-grad[0] * math.sin(theta) + grad[1] * math.cos(theta)))

    # -- pick-up and delivery (SPEC section 2: capture radii) ----------------------------------
    def pick_up_and_deliver(self, teams: Sequence[RescueTeam]) -> list[Handover]:
        """A team picks its subject up when at least n_min of them are all within the capture
        radius (bipeds: plus half the carry spacing, they stand beside it); a carried subject is
        delivered within the capture radius of R. Handovers come in the order of `teams`."""
        out: list[Handover] = []
        R = np.array(self.scenario.map.rescue_xy_m)
        for team in teams:
            subject = self.subjects[team.subject_id]
            members = [self.robots[r] for r in team.robot_ids]
            if not members or subject.delivered:
                continue
            kind = members[0].profile
            radius = kind.capture_radius_m(self.scenario)
            if not subject.carriers:
                reach = radius + self._carry_reach(len(members))
                if team.may_pick_up and len(members) >= team.n_min and all(
                    np.linalg.norm(r.xy - subject.xy) <= reach for r in members
                ):
                    subject.carriers = tuple(r.id for r in members)
                    for r in members:
                        r.carrying = subject.id
                    out.append(PickUp(subject.id, subject.carriers))
            elif np.linalg.norm(subject.xy - R) <= radius:
                subject.delivered = True
                subject.xy = R.copy()
                for cid in subject.carriers:
                    self.robots[cid].carrying = None
                out.append(Delivery(subject.id, kind.kind))
        return out

    def carry_items(self, teams: Sequence[CarryTeam]) -> list[ItemPickUp | ItemDelivery]:
        """Items, as subjects are (`pick_up_and_deliver`'s radii): a team picks its item up when
        at least n_min of them are within the capture radius (plus the carry reach), and puts
        it down within its destination's radius. Carriers no longer on the item's task put it
        down where they are (it waits there for its next team)."""
        out: list[ItemPickUp | ItemDelivery] = []
        on_task = {t.item_id: t for t in teams}
        for item in self.items.values():
            team = on_task.get(item.id)
            if item.carriers and (team is None
                                  or not set(item.carriers) <= set(team.robot_ids)):
                self._put_down(item)
        for team in teams:
            item = self.items[team.item_id]
            members = [self.robots[r] for r in team.robot_ids]
            if not members or item.delivered:
                continue
            radius = members[0].profile.capture_radius_m(self.scenario)
            if not item.carriers:
                reach = radius + self._carry_reach(len(members))
                if len(members) >= team.n_min and all(
                    np.linalg.norm(r.xy - item.xy) <= reach for r in members
                ):
                    item.carriers = tuple(r.id for r in members)
                    out.append(ItemPickUp(item.id, item.carriers))
            elif team.destination is not None and np.linalg.norm(
                    item.xy - np.asarray(team.destination)) <= team.radius_m:
                item.delivered = True
                self._put_down(item)
                out.append(ItemDelivery(item.id, (float(item.xy[0]), float(item.xy[1]))))
        return out

    def _put_down(self, item: SimItem) -> None:
        item.carriers = ()

    def _carry_reach(self, n_carriers: int) -> float:
        """Carriers stand beside the subject, each half the carry spacing from it."""
        if n_carriers < 2:
            return 0.0
        mpc = self.scenario.mpc
        return 0.25 * (mpc.d_lower_m + mpc.d_upper_m)
