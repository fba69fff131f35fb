"""Commands the GUI enqueues for the tick thread (besides the mission's own `record.Command`s).

GUI callbacks run on viser's threads; they only build one of these (or a `record.Command`) and
put it on the app's queue. The tick thread applies them between mission steps, so the mission
and the scene are only ever touched by one thread.
"""

from __future__ import annotations

from dataclasses import dataclass

from sar_viz.record import Command as MissionCommand


@dataclass(frozen=True)
class Play:
    pass


@dataclass(frozen=True)
class Pause:
    pass


@dataclass(frozen=True)
class StepOnce:
    pass


@dataclass(frozen=True)
class Reset:
    seed: int | None = None
    """Seed of the new run (None: keep the current seed)."""


@dataclass(frozen=True)
class LoadScenario:
    name_or_path: str
    seed: int | None = None


@dataclass(frozen=True)
class SetSpeed:
    steps_per_s: float


@dataclass(frozen=True)
class SetDisplay:
    """A display setting of `scene.SceneSettings` (no effect on the mission)."""

    field: str
    value: object


AppCommand = Play | Pause | StepOnce | Reset | LoadScenario | SetSpeed | SetDisplay
AnyCommand = AppCommand | MissionCommand
