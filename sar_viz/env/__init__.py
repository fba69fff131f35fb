"""Learning search policies: the mission as a PettingZoo environment, and back.

`parallel_env(scenario="tiny", seed=None, ...)` returns a PettingZoo `ParallelEnv` whose agents
are the robots and whose actions pick search targets among the planner's candidates
(`SearchParallelEnv`; docs/learned.md). It needs pettingzoo (`pip install 'sar_viz[rl]'`),
imported only when it is called. `ObservationSearch` plugs a trained observation -> action
function into a mission as a search policy, and needs only numpy.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from sar_viz.config import Scenario
from sar_viz.env.external import EXTERNAL_SEARCH, ExternalSearch
from sar_viz.env.install import use_search_policy
from sar_viz.env.observation import (
    CANDIDATE_FEATURES,
    DEFAULT_WINDOW_CELLS,
    OBSERVATION_KEYS,
    SELF_FEATURES,
    WINDOW_CHANNELS,
    Observation,
    ObservationLayout,
    RobotFacts,
    observe,
)
from sar_viz.env.policy_search import ObservationSearch, PolicyFunction

if TYPE_CHECKING:
    from sar_viz.env.parallel import SearchParallelEnv

__all__ = [
    "CANDIDATE_FEATURES",
    "DEFAULT_WINDOW_CELLS",
    "EXTERNAL_SEARCH",
    "OBSERVATION_KEYS",
    "SELF_FEATURES",
    "WINDOW_CHANNELS",
    "ExternalSearch",
    "Observation",
    "ObservationLayout",
    "ObservationSearch",
    "PolicyFunction",
    "RobotFacts",
    "observe",
    "parallel_env",
    "use_search_policy",
]

RL_EXTRA = "pip install 'sar_viz[rl]'"


def parallel_env(scenario: str | Path | Scenario = "tiny", seed: int | None = None,
                 **kwargs: Any) -> SearchParallelEnv:
    """The mission as a PettingZoo `ParallelEnv` (`SearchParallelEnv`, its keyword arguments:
    max_steps, window_cells, found_bonus, motion, mission_options, render_mode).
    ModuleNotFoundError, one line naming what to install, without pettingzoo or gymnasium."""
    try:
        from sar_viz.env.parallel import SearchParallelEnv
    except ModuleNotFoundError as exc:
        missing = (exc.name or "").partition(".")[0]
        if missing not in ("pettingzoo", "gymnasium"):
            raise
        raise ModuleNotFoundError(f"sar_viz.env.parallel_env needs {missing}, which is not "
                                  f"installed: {RL_EXTRA}") from None
    return SearchParallelEnv(scenario, seed, **kwargs)
