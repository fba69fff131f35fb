"""The planner role: search assignment (`auction`, paper Sec. V-A) and the team MPC (`mpc`,
paper Sec. VI), composed by `planner`. It reads the maps and the robots' own states, never the
ground truth."""

from sar_viz.planner.planner import Planner, RobotPlanState, RobotView

__all__ = ["Planner", "RobotPlanState", "RobotView"]
