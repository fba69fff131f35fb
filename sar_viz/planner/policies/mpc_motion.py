"""`mpc`: the paper's terrain-aware team MPC (Sec. VI), the default motion policy."""

from __future__ import annotations

from sar_viz.messages import Plan
from sar_viz.planner.mpc.team import TeamMPC
from sar_viz.planner.policies.protocol import MotionRequest, PolicySetup


class MPCMotion:
    """The paper's terrain-aware team MPC (Sec. VI): slope windows, distance band, plants."""

    uses_terrain_windows = True

    def __init__(self, setup: PolicySetup) -> None:
        self.mpc = TeamMPC.for_scenario(setup.scenario, processes=setup.mpc_processes)

    def reset(self) -> None:
        self.mpc.reset()

    def solve(self, request: MotionRequest) -> Plan:
        return self.mpc.solve(request.states, request.targets, request.windows,
                              carrying_pairs=request.carrying_pairs,
                              quad_ground_m=request.ground_m, slope_cost=request.slope_cost)

    def close(self) -> None:
        self.mpc.close()
