"""Live wind: clicks that drop wind zones into the running mission, or lift them again.

Nothing here imports viser. A dropped zone goes through `Mission.apply` (`record.AddWindZone`),
the command path the Wind checkbox takes, so the mission validates it and a recording logs it;
the subjects inside it observe O_E1 from the next step on.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from sar_viz.app.edit.editing import EditError
from sar_viz.config import WindZoneConfig
from sar_viz.record import AddWindZone, Command, MissionView, RemoveWindZone

LIVE_WIND_NOTE = "Live wind: a click drops a wind zone of this radius into the running " \
                 "mission (clicking inside one you dropped lifts it)"
"""The `Live wind` checkbox's hint."""


class LiveWind:
    """The wind zones dropped into the running mission (`bind` starts them over)."""

    def __init__(self) -> None:
        self.on = False
        """`Live wind` is checked: a click drops or lifts a zone (when not editing)."""
        self.zones: list[WindZoneConfig] = []
        """Wind zones dropped into the running mission, in the order `World.wind_zones` has
        them after the scenario's own (indices of `RemoveWindZone` follow from it)."""
        self._n_scenario_zones = 0

    def bind(self, mission: MissionView) -> None:
        """A mission was (re)installed: it has only its scenario's zones."""
        self._n_scenario_zones = len(mission.scenario.environment.wind_zones)
        self.zones = []

    def click(self, xy: tuple[float, float], radius_m: float,
              apply: Callable[[Command], None]) -> str:
        """Lift the dropped zone `xy` is inside, or drop one of `radius_m` at `xy`, through
        `apply` (the mission's command path); what was done, as a note. EditError when the
        mission refuses it."""
        for k, zone in enumerate(self.zones):
            if math.dist(zone.center_m, xy) <= zone.radius_m:
                try:
                    apply(RemoveWindZone(self._n_scenario_zones + k))
                except ValueError as exc:
                    raise EditError(str(exc)) from None
                del self.zones[k]
                return (f"wind zone at ({zone.center_m[0]:.1f}, {zone.center_m[1]:.1f}) "
                        "lifted (from the next step)")
        radius = float(radius_m)
        try:
            apply(AddWindZone(xy, radius))
        except ValueError as exc:
            raise EditError(str(exc)) from None
        self.zones.append(WindZoneConfig(xy, radius))
        return (f"wind zone of {radius:g} m dropped at ({xy[0]:.1f}, {xy[1]:.1f}) "
                "(observed from the next step)")
