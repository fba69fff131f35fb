"""The planner role: search assignment (`auction`, paper Sec. V-A), the mapping quadrotor's
orbit (`orbit`, Sec. V-C) and the team MPC (`mpc`, paper Sec. VI), composed by `planner`; the
search and motion policies that make those parts swappable (`policies`). It reads the maps (as
`sar_viz.messages.TerrainEstimate` / `BeliefEstimate`) and the robots' own states, never the
ground truth, and imports no other role.

`Planner`, `RobotPlanState` and `RobotView` are imported on first use, so that the scenario
loader can read the policy registry without importing the MPC (CasADi)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sar_viz.planner.planner import Planner, RobotPlanState, RobotView

__all__ = ["Planner", "RobotPlanState", "RobotView"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from sar_viz.planner import planner

        return getattr(planner, name)
    raise AttributeError(f"module 'sar_viz.planner' has no attribute {name!r}")
