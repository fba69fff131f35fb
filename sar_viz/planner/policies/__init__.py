"""Search and motion policies: the planner's swappable parts (`protocol`), the registry of
built-ins and plugins (`registry`), the paper's defaults (`auction_search`, `mpc_motion`), the
baselines (`baselines`) and what the planner checks of a policy's answer (`checks`).

Importing this package is cheap: a policy's module (and CasADi, for `mpc`) is imported when the
policy is first made.
"""

from sar_viz.planner.policies.protocol import (
    MOTION_GROUP,
    SEARCH_GROUP,
    MotionPolicy,
    MotionRequest,
    PolicyError,
    PolicySetup,
    SearchContext,
    Searcher,
    SearchOutcome,
    SearchPolicy,
    SearchTarget,
    knowable_scenario,
)

__all__ = [
    "MOTION_GROUP",
    "SEARCH_GROUP",
    "MotionPolicy",
    "MotionRequest",
    "PolicyError",
    "PolicySetup",
    "SearchContext",
    "SearchOutcome",
    "SearchPolicy",
    "SearchTarget",
    "Searcher",
    "knowable_scenario",
]
