"""Checked by mypy (`make test`): the app tests' fake mission offers what viewers use of a
mission (the `SteerableMission` protocol), like `sar_viz.mission.Mission` and the replay do."""

from __future__ import annotations

from fake_mission import FakeMission

from sar_viz.mission import Mission
from sar_viz.record import MissionView, SteerableMission
from sar_viz.runs.replay import ReplayMission


def fake_is_steerable(m: FakeMission) -> SteerableMission:
    return m


def mission_is_steerable(m: Mission) -> SteerableMission:
    return m


def replay_is_a_view(m: ReplayMission) -> MissionView:
    return m
