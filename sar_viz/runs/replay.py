"""A recorded run as a `MissionView`: the viewers' scene and panels draw it like a live mission.

`ReplayMission(read_state_log(run_dir))` answers every MissionView question from the state log
at the step it was `seek`-ed to. Nothing is planned or estimated again, and nothing of
`sar_viz.mission` is imported: the log holds what the live mission offered at each step.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sar_viz.config import Scenario
from sar_viz.record import AutomatonView, GridView, StepRecord
from sar_viz.runs.statelog import EVENT_KINDS, StateLog, read_state_log


class ReplayMission:
    """A recorded mission at one of its steps (`seek`); satisfies `sar_viz.record.MissionView`."""

    def __init__(self, log: StateLog | Path | str, step: int | None = None) -> None:
        """`log`: an opened StateLog, or a run directory / log file to open. Starts at `step`
        (default: the first recorded step)."""
        self.log = log if isinstance(log, StateLog) else read_state_log(log)
        self.scenario: Scenario = self.log.scenario
        """The recorded run's scenario (a plain attribute, as on `Mission`)."""
        self._step = self.log.first_step
        self.seek(self.log.first_step if step is None else step)

    # -- moving through the run ---------------------------------------------------------------
    @property
    def policies(self) -> tuple[str, str]:
        """The search and motion policies the run started with (as `Mission.policies`)."""
        return self.scenario.planner.search, self.scenario.planner.motion

    def clamp(self, step: int) -> int:
        """`step` within the recorded steps."""
        return min(max(int(step), self.log.first_step), self.log.last_step)

    def seek(self, step: int) -> StepRecord:
        """Go to `step` (clamped to the recorded steps); returns its record."""
        self._step = self.clamp(step)
        return self.record

    def next_event_step(self, kinds: Iterable[str] = EVENT_KINDS) -> int | None:
        """The first step after the current one with an event of these kinds."""
        later = [s for s in self.log.event_steps(kinds) if s > self._step]
        return later[0] if later else None

    def previous_event_step(self, kinds: Iterable[str] = EVENT_KINDS) -> int | None:
        """The last step before the current one with an event of these kinds."""
        earlier = [s for s in self.log.event_steps(kinds) if s < self._step]
        return earlier[-1] if earlier else None

    @property
    def record(self) -> StepRecord:
        """The current step's record."""
        return self.log.record(self._step)

    @property
    def last_step(self) -> int:
        return self.log.last_step

    # -- MissionView ---------------------------------------------------------------------------
    @property
    def step_index(self) -> int:
        return self._step

    @property
    def done(self) -> bool:
        """As the live mission said after this step."""
        return self.log.done(self._step)

    @property
    def complete(self) -> bool:
        return self.log.complete(self._step)

    @property
    def initial_record(self) -> StepRecord:
        return self.log.record(self.log.first_step)

    def terrain_grid(self) -> GridView:
        return self.log.terrain_grid(self._step)

    def belief_grid(self) -> GridView:
        return self.log.belief_grid(self._step)

    def truth_grid(self) -> GridView:
        return self.log.truth_grid()

    def candidates(self) -> NDArray[np.float64]:
        return self.log.candidates()

    def candidate_scores(self) -> dict[str, NDArray[np.float64]]:
        return self.log.candidate_scores(self._step)

    def automata(self) -> dict[str, AutomatonView]:
        return self.log.automata()
