"""What the scene's layers read: the display settings and the part of a mission they draw."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sar_viz.config import Scenario
from sar_viz.record import GridView


class SceneSource(Protocol):
    """The part of `record.MissionView` the scene reads (every MissionView is one; the scene
    benchmark's synthetic mission is one too)."""

    @property
    def scenario(self) -> Scenario: ...
    def terrain_grid(self) -> GridView: ...
    def belief_grid(self) -> GridView: ...
    def truth_grid(self) -> GridView: ...
    def candidates(self) -> np.ndarray: ...
    def candidate_scores(self) -> dict[str, np.ndarray]: ...


COLOUR_MODES = ("belief", "std", "slope")
"""What can colour the terrain estimate: the belief map, the terrain GP's std or its slope."""


@dataclass
class SceneSettings:
    """Display choices set from the GUI (read by the tick thread only)."""

    terrain_colour: str = "belief"
    """What colours the terrain estimate: one of `COLOUR_MODES`."""
    show_truth: bool = False
    """Show the true terrain as a faint wireframe (off: the costliest layer to draw in a
    software renderer, and not what the robots know)."""
    score_robot: str | None = None
    """Whose candidate scores size and colour the candidates (None or unknown: the first robot
    that has scores)."""
    grid_refresh_hz: float = 2.0
    """Upper bound on terrain / belief refreshes per second."""
    follow: str | None = None
    """Robot id the cameras follow (None: free camera)."""
    selected: str | None = None
    """`robot:<id>` or `subject:<id>` clicked in the scene (None: nothing)."""

    @property
    def colour_mode(self) -> str:
        """What colours the terrain estimate: `belief`, `std` or `slope`."""
        return self.terrain_colour if self.terrain_colour in COLOUR_MODES else COLOUR_MODES[0]
