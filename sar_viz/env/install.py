"""Putting a search policy object (not a registered name) into a mission's planner."""

from __future__ import annotations

from sar_viz.mission import Mission
from sar_viz.planner.policies.protocol import SearchPolicy


def use_search_policy(mission: Mission, name: str, policy: SearchPolicy) -> None:
    """Make `policy` the mission's search policy, shown as `name`, from the next `reset()` on
    and across every later reset (call `mission.reset()` next; `Planner.install_search`)."""
    mission.planner.install_search(name, policy)
