"""The robot kind table: one `KindProfile` per kind, one module per row.

Adding a kind (say a wheeled ground robot) takes: a `RobotKind` member in `sar_viz.enums`, its
literal in `config.RobotKind`, a config section for its dynamics and its sensing keys, a module
here with its profile (dynamics from `sar_viz.kinds.dynamics`, sensing, limits, weights, mesh name)
and its row below, an MPC block for its dynamics in `sar_viz.planner.mpc.team`, and a mesh in
`sar_viz.app.scene.meshes` (docs/architecture.md).
"""

from __future__ import annotations

from sar_viz.enums import RobotKind
from sar_viz.kinds import biped, quadrotor
from sar_viz.kinds.profile import KindProfile, KindSensing, TerrainGradient

__all__ = ["PROFILES", "KindProfile", "KindSensing", "RobotKind", "TerrainGradient", "profile"]

PROFILES: dict[RobotKind, KindProfile] = {p.kind: p for p in (biped.PROFILE, quadrotor.PROFILE)}


def profile(kind: str) -> KindProfile:
    """The profile of a kind (a `RobotKind` or its string); ValueError for an unknown kind."""
    try:
        return PROFILES[RobotKind(kind)]
    except ValueError:
        raise ValueError(f"unknown robot kind {kind!r} (expected one of "
                         f"{', '.join(k.value for k in PROFILES)})") from None
