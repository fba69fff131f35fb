"""`ObservationSearch`: a policy trained on the environment, as a search policy of a mission.

It builds each due robot's observation exactly as the environment does (`observe`, from the
`SearchContext` only) and asks the policy's function for a candidate index. A package registers
one under the entry-point group `sar_viz.search_policies` with a factory such as

    def make(setup: PolicySetup) -> ObservationSearch:
        return ObservationSearch(setup, my_trained_policy)

(`examples/learned_policy/`), and it is then chosen like a built-in (`[planner] search`,
`--search`, the GUI's dropdown). No pettingzoo is needed to run it.
"""

from __future__ import annotations

import operator
from collections.abc import Callable

from sar_viz.env.observation import (
    DEFAULT_WINDOW_CELLS,
    Observation,
    ObservationLayout,
    RobotFacts,
    observe,
)
from sar_viz.env.text import shown
from sar_viz.planner.policies.protocol import (
    PolicyError,
    PolicySetup,
    SearchContext,
    SearchOutcome,
    SearchTarget,
)

PolicyFunction = Callable[[Observation], object]
"""An observation -> action function: the action is a candidate index (an int)."""


class ObservationSearch:
    """Each due robot goes to the candidate `act(observation)` picks."""

    def __init__(self, setup: PolicySetup, act: PolicyFunction, *, name: str = "learned",
                 window_cells: int = DEFAULT_WINDOW_CELLS, max_steps: int | None = None) -> None:
        """`window_cells` and `max_steps` as the environment the policy was trained on had them
        (`parallel_env(window_cells=..., max_steps=...)`; the step feature is step / max_steps);
        `name` names the policy in its error messages."""
        self.layout = ObservationLayout.for_scenario(setup.scenario, window_cells, max_steps)
        self.act = act
        self.name = name

    def reset(self, seed: int) -> None:
        """Nothing is kept between calls (a stateful policy resets itself here)."""

    def choose(self, context: SearchContext) -> SearchOutcome:
        due = context.due
        robots = [RobotFacts(s.id, s.kind, s.state, True, s.target_m) for s in due]
        observations = observe(self.layout, robots, context.belief, context.terrain,
                               context.retired, context.step)
        targets = []
        for s in due:
            index = self._index(s.id, self.act(observations[s.id]))
            x, y = context.candidates[index]
            targets.append(SearchTarget(s.id, (float(x), float(y)), index))
        return SearchOutcome(tuple(targets))

    def _index(self, robot_id: str, action: object) -> int:
        """The action as a candidate index; PolicyError (one line) when it is none."""
        t = self.layout.n_candidates
        try:
            if isinstance(action, bool):
                raise TypeError
            index = operator.index(action)  # type: ignore[arg-type]
        except TypeError:
            raise PolicyError(f"search policy {self.name!r} chose {shown(action)} for "
                              f"{robot_id}, expected a candidate index 0 to {t - 1}") from None
        if not 0 <= index < t:
            raise PolicyError(f"search policy {self.name!r} chose candidate {index} for "
                              f"{robot_id}, expected 0 to {t - 1}")
        return index

