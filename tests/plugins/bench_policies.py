"""A cheap search policy for the benchmark tests, registered as a plugin by an entry point
(tests/test_benchmark.py writes its dist-info), so that Dask workers find it as they would any
installed plugin: each due searcher goes to the nearest candidate no robot has reached (or
holds), ties to the lower index. No scoring, no randomness."""

from __future__ import annotations

import numpy as np

from sar_viz.planner.policies.protocol import (
    PolicySetup,
    SearchContext,
    SearchOutcome,
    SearchTarget,
)


class NearestSearch:
    """Nearest free candidate (test plugin)."""

    def __init__(self, setup: PolicySetup) -> None:
        self.setup = setup

    def reset(self, seed: int) -> None:
        """Nothing is kept."""

    def choose(self, context: SearchContext) -> SearchOutcome:
        taken = {s.target_index for s in context.searchers if not s.due}
        free = ~context.retired.copy()
        for index in taken:
            if index >= 0:
                free[index] = False
        targets = []
        for searcher in context.due:
            distance = np.linalg.norm(context.candidates - searcher.xy, axis=1)
            distance[~free] = np.inf
            if searcher.target_index >= 0:
                distance[searcher.target_index] = np.inf
            index = int(np.argmin(distance))
            if not np.isfinite(distance[index]):
                index = int(np.argmax(np.linalg.norm(context.candidates - searcher.xy, axis=1)))
            free[index] = False
            xy = context.candidates[index]
            targets.append(SearchTarget(searcher.id, (float(xy[0]), float(xy[1])), index))
        return SearchOutcome(tuple(targets))
