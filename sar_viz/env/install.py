"""Putting a search policy object (not a registered name) into a mission's planner."""

from __future__ import annotations

from dataclasses import replace

from sar_viz.mission import Mission
from sar_viz.planner.policies.protocol import SearchPolicy


def use_search_policy(mission: Mission, name: str, policy: SearchPolicy) -> None:
    """Make `policy` the mission's search policy, shown as `name`, from the next `reset()` on
    and across every later reset (call `mission.reset()` next).

    `Planner.reset` makes the scenario's policies again when the planner's names differ from
    the scenario's (a `SetPolicy` lasts until the reset), so the planner's copy of the scenario
    is given the same name and the reset keeps this object; `mission.scenario` is untouched.
    Send such a mission no `SetPolicy` for the search: its next reset would look `name` up in
    the registry, which does not have it."""
    planner = mission.planner
    planner.scenario = replace(planner.scenario,
                               planner=replace(planner.scenario.planner, search=name))
    planner.search, planner.search_name = policy, name
