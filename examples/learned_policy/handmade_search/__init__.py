"""A fixed, hand-made policy over sar_viz.env's observations, plugged in as a search policy.

`best_belief_in_window` stands where a trained network would: a function of one robot's
observation (`sar_viz.env.observation`) that returns a candidate index. `make` is the factory
the entry point `handmade-window` names: `ObservationSearch` builds the observation from what
the planner gives a search policy and asks the function.
"""

from __future__ import annotations

import numpy as np

from sar_viz.env import CANDIDATE_FEATURES, Observation, ObservationSearch
from sar_viz.planner.policies import PolicySetup

NAME = "handmade-window"
_MEAN = CANDIDATE_FEATURES.index("belief_mean")
_STD = CANDIDATE_FEATURES.index("belief_std")
_IN_WINDOW = CANDIDATE_FEATURES.index("in_window")


def best_belief_in_window(obs: Observation) -> int:
    """The candidate of the robot's window with the highest belief mean plus scaled std (an
    upper confidence bound, as the paper's S_b) among those not retired; the best of all
    candidates not retired when none of the window's is; ties go to the lowest index."""
    candidates = obs["candidates"]
    allowed = obs["action_mask"].astype(bool)
    in_window = allowed & (candidates[:, _IN_WINDOW] > 0.5)
    if in_window.any():
        allowed = in_window
    elif not allowed.any():
        allowed = np.ones_like(allowed)
    score = candidates[:, _MEAN].astype(np.float64) + candidates[:, _STD]
    return int(np.argmax(np.where(allowed, score, -np.inf)))


def make(setup: PolicySetup) -> ObservationSearch:
    """Hand-made: each due searcher goes to the best-belief candidate of its window."""
    return ObservationSearch(setup, best_belief_in_window, name=NAME)

