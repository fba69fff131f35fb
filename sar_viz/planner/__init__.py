"""The planner role: search assignment (`auction`, paper Sec. V-A), the mapping quadrotor's
orbit (`orbit`, Sec. V-C) and the team MPC (`mpc`, paper Sec. VI), composed by `planner`. It
reads the maps (as `sar_viz.messages.TerrainEstimate` / `BeliefEstimate`) and the robots' own
states, never the ground truth, and imports no other role."""

from sar_viz.planner.planner import Planner, RobotPlanState, RobotView

__all__ = ["Planner", "RobotPlanState", "RobotView"]
