"""`ExternalSearch`: a search policy whose choices come from outside the mission.

The environment (`sar_viz.env.parallel`) puts each agent's action (a candidate index) in
`pending` before it steps the mission; when the planner asks for the targets of the robots that
are due one this step, each due robot with a pending action gets that candidate, and its id is
added to `used`. Robots that are not due keep their targets (their actions are not used, as the
planner asks a search policy only for the due robots), and a due robot without an action keeps
its current target (a no-op: it is asked again at the next step).
"""

from __future__ import annotations

from sar_viz.planner.policies.protocol import SearchContext, SearchOutcome, SearchTarget

EXTERNAL_SEARCH = "external"
"""The name the planner shows for this policy (it is not in the registry: it is useful only
inside the environment, which installs it with `use_search_policy`)."""


class ExternalSearch:
    """Targets from the pending actions (candidate indices), for the due robots only."""

    def __init__(self) -> None:
        self.pending: dict[str, int] = {}
        """robot id -> candidate index, for the next step (checked by the environment)."""
        self.used: set[str] = set()
        """The robots whose pending action became their target."""

    def reset(self, seed: int) -> None:
        """A new mission: nothing pending."""
        self.pending.clear()
        self.used.clear()

    def choose(self, context: SearchContext) -> SearchOutcome:
        targets = []
        for s in context.due:
            index = self.pending.get(s.id)
            if index is None:
                targets.append(SearchTarget(s.id, s.target_m, s.target_index))
                continue
            x, y = context.candidates[index]
            targets.append(SearchTarget(s.id, (float(x), float(y)), index))
            self.used.add(s.id)
        return SearchOutcome(tuple(targets))
