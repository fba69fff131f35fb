"""`SearchParallelEnv`: the mission as a PettingZoo `ParallelEnv` whose agents pick search targets.

One `step(actions)` is one mission step. The agents are the scenario's robots, all of them for
the whole episode: PettingZoo does not let an agent come back once it terminated, and a robot
that rescued its subject searches again. A robot that is not searching (rescue, mapping) is a
no-op agent: its observation says so (`searching` is 0) and its action is not used. A searching
robot's action is used only when the planner asks for its target this step (it reached its
target, changed task, or held it `retarget_every_steps`: the search policy is asked only for the
due robots); `infos[agent]["action_used"]` says whether it was. The action of a robot that is
due and sent none is a no-op too (it keeps its target and is asked again next step).

Reward: one team reward, the same for every agent: the decrease of the average belief this step
over the average belief at reset (the paper's Fig. 5a measure; the episode's total is the share
of the initial belief removed), plus `found_bonus` per subject first found this step. All agents
terminate when the mission is complete and are truncated at `max_steps`.

The mission (and its team MPC, ~1 s to build) is made once, at the first `reset`.
"""

from __future__ import annotations

import math
import operator
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from sar_viz.config import MAX_STEPS, Scenario
from sar_viz.enums import SubjectStatus, TaskBehaviour
from sar_viz.env.external import EXTERNAL_SEARCH, ExternalSearch
from sar_viz.env.install import use_search_policy
from sar_viz.env.observation import (
    DEFAULT_WINDOW_CELLS,
    Observation,
    ObservationLayout,
    RobotFacts,
    observation_bounds,
    observe,
)
from sar_viz.env.text import shown
from sar_viz.mission import Mission, MissionOptions
from sar_viz.planner.policies import registry
from sar_viz.record import StepRecord
from sar_viz.scenario import load_scenario

ENV_NAME = "sar_viz_search_v0"
SEED_LIMIT = 2**32
"""Seeds are integers in [0, 2^32) (what numpy's generators take from a plain int and more)."""


class SearchParallelEnv(ParallelEnv):  # type: ignore[misc]  # pettingzoo ships no types
    """Searching robots as agents; an action is a candidate index (`Discrete(T)`)."""

    metadata: dict[str, Any] = {"name": ENV_NAME, "render_modes": [],
                                "is_parallelizable": True}

    def __init__(self, scenario: str | Path | Scenario = "tiny", seed: int | None = None, *,
                 max_steps: int | None = None, window_cells: int = DEFAULT_WINDOW_CELLS,
                 found_bonus: float = 1.0, motion: str | None = None,
                 mission_options: MissionOptions | None = None,
                 render_mode: str | None = None) -> None:
        """`scenario`: a bundled name, a TOML path or a `Scenario`; `seed`: the first episode's
        (None: the scenario's); `max_steps`: the truncation step (None: the scenario's
        `mission.max_steps`); `window_cells`: the windows' side k (odd); `motion`: a
        registered motion policy instead of the scenario's (`direct` trains faster than the MPC
        where it is installed). ValueError (one line) for a bad value."""
        if render_mode is not None:
            raise ValueError(f"render_mode: this environment does not render, got "
                             f"{render_mode!r} (expected None)")
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if max_steps is not None:
            if (isinstance(max_steps, bool) or not isinstance(max_steps, int)
                    or not 1 <= max_steps <= MAX_STEPS):
                raise ValueError(f"max_steps: expected an integer from 1 to {MAX_STEPS}, got "
                                 f"{max_steps!r}")
            sc = replace(sc, mission=replace(sc.mission, max_steps=max_steps))
        if motion is not None:
            if motion not in registry.names("motion"):
                raise ValueError(f"motion: expected one of {', '.join(registry.names('motion'))}"
                                 f", got {shown(motion)}")
            sc = replace(sc, planner=replace(sc.planner, motion=motion))
        if not (isinstance(found_bonus, int | float) and not isinstance(found_bonus, bool)
                and math.isfinite(found_bonus)):
            raise ValueError(f"found_bonus: expected a finite number, got {found_bonus!r}")
        self._base_seed = sc.seed if seed is None else _checked_seed(seed)
        self.scenario = sc
        self.layout = ObservationLayout.for_scenario(sc, window_cells)
        self.found_bonus = float(found_bonus)
        self.mission_options = mission_options
        self.render_mode = None
        self.possible_agents: list[str] = [r.id for r in sc.robots]
        self.agents: list[str] = []
        low_high = observation_bounds(self.layout)
        self.observation_spaces = {
            a: gymnasium.spaces.Dict({key: gymnasium.spaces.Box(lo, hi, shape, dtype)
                                      for key, (lo, hi, shape, dtype) in low_high.items()})
            for a in self.possible_agents}
        self.action_spaces = {a: gymnasium.spaces.Discrete(self.layout.n_candidates)
                              for a in self.possible_agents}
        self.mission: Mission | None = None
        """The mission being played (None before the first reset)."""
        self.last_record: StepRecord | None = None
        """The mission's record of the last step (its metrics, events, subjects' statuses)."""
        self._search = ExternalSearch()
        self._seeds: np.random.Generator | None = None
        self._initial_belief = 1.0
        self._last_belief = 0.0
        self._found: set[str] = set()

    # -- spaces (the same object at every call: PettingZoo seeds them) ---------------------
    def observation_space(self, agent: str) -> gymnasium.spaces.Space[Any]:
        return self.observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> gymnasium.spaces.Space[Any]:
        return self.action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self.observation_spaces:
            raise ValueError(f"unknown agent {shown(agent)} (expected one of "
                             f"{', '.join(self.possible_agents)})")
        return agent

    # -- the episode -----------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[dict[str, Observation], dict[str, dict[str, Any]]]:
        """A new episode. `seed` given: the mission with that seed (the same episode at every
        reset with it); None: the next seed of the stream the last seed started (the first
        reset without one starts from the constructor's seed). `options` is not used."""
        if seed is not None:
            episode = _checked_seed(seed)
            self._seeds = np.random.default_rng(episode)
        elif self._seeds is None:
            episode = self._base_seed
            self._seeds = np.random.default_rng(episode)
        else:
            episode = int(self._seeds.integers(SEED_LIMIT))
        if self.mission is None:
            self.mission = Mission(self.scenario, seed=episode, options=self.mission_options)
            use_search_policy(self.mission, EXTERNAL_SEARCH, self._search)
        self.last_record = self.mission.reset(episode)
        self.agents = list(self.possible_agents)
        self._last_belief = self.last_record.metrics.avg_belief
        # a map with no belief at all (no belief points) rewards the raw decrease
        self._initial_belief = self._last_belief if self._last_belief > 0.0 else 1.0
        self._found = self._found_now()
        return self._observe(), {a: self._info(a, False) for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[
            dict[str, Observation], dict[str, float], dict[str, bool], dict[str, bool],
            dict[str, dict[str, Any]]]:
        """One mission step with these candidates for the robots the planner asks about."""
        if self.mission is None or not self.agents:
            raise ValueError("step: the episode is over (or not started): call reset() first")
        self._search.pending = self._checked(actions)
        self._search.used = set()
        try:
            self.last_record = record = self.mission.step()
        finally:
            self._search.pending = {}
        belief = record.metrics.avg_belief
        found = self._found_now()
        reward = ((self._last_belief - belief) / self._initial_belief
                  + self.found_bonus * len(found - self._found))
        self._last_belief, self._found = belief, found
        complete = self.mission.complete
        truncated = not complete and self.mission.step_index >= self.scenario.mission.max_steps
        agents = self.agents
        observations = self._observe()
        infos = {a: self._info(a, a in self._search.used) for a in agents}
        if complete or truncated:
            self.agents = []
        return (observations, dict.fromkeys(agents, float(reward)),
                dict.fromkeys(agents, complete), dict.fromkeys(agents, truncated), infos)

    def render(self) -> None:
        """Nothing: the GUI (`sar-viz serve`) shows missions."""
        return None

    def close(self) -> None:
        if self.mission is not None:
            self.mission.close()

    # -- helpers ---------------------------------------------------------------------------
    def _checked(self, actions: object) -> dict[str, int]:
        if not isinstance(actions, dict):
            raise ValueError(f"actions: expected a dict agent -> candidate index, got "
                             f"{type(actions).__name__}")
        t = self.layout.n_candidates
        out: dict[str, int] = {}
        for agent, action in actions.items():
            if agent not in self.agents:
                raise ValueError(f"actions: {shown(agent)} is not a live agent (expected "
                                 f"some of {', '.join(self.agents)})")
            try:
                if isinstance(action, bool):
                    raise TypeError
                index = operator.index(action)
            except TypeError:
                raise ValueError(f"actions[{agent!r}]: expected a candidate index 0 to {t - 1},"
                                 f" got {shown(action)}") from None
            if not 0 <= index < t:
                raise ValueError(f"actions[{agent!r}]: expected a candidate index 0 to {t - 1},"
                                 f" got {index}")
            out[agent] = index
        return out

    def _found_now(self) -> set[str]:
        assert self.mission is not None
        sup = self.mission.supervisor
        return {s.id for s in self.scenario.subjects
                if sup.status(s.id) is not SubjectStatus.UNKNOWN}

    def _observe(self) -> dict[str, Observation]:
        """Each agent's observation for the step to come (the step its action is for)."""
        m = self.mission
        assert m is not None
        planner, sup = m.planner, m.supervisor
        robots = [RobotFacts(rid, r.kind.value, r.state,
                             sup.behaviour(rid) is TaskBehaviour.SEARCH,
                             planner.robots[rid].target)
                  for rid, r in m.simulator.robots.items() if rid in self.agents]
        return observe(self.layout, robots, m.belief_map, m.terrain_map, self._retired_next(),
                       m.step_index + 1)

    def _retired_next(self) -> NDArray[np.bool_]:
        """The candidates the planner will hold retired when it next asks for targets: it first
        retires those a robot is now within `reach_m` of (as `Planner._retire_reached`), so the
        mask matches what a plugged-in policy is given (`SearchContext.retired`)."""
        m = self.mission
        assert m is not None
        planner = m.planner
        retired = planner.retired.copy()
        if planner.assign_cfg.retire_reached:
            reach2 = planner.assign_cfg.reach_m ** 2
            for r in m.simulator.robots.values():
                d = planner.candidates - r.xy
                retired |= d[:, 0] ** 2 + d[:, 1] ** 2 <= reach2
            if retired.all():
                retired[:] = False
        return retired

    def _info(self, agent: str, used: bool) -> dict[str, Any]:
        assert self.mission is not None
        return {"searching": self.mission.supervisor.behaviour(agent) is TaskBehaviour.SEARCH,
                "action_used": used,
                "target_index": int(self.mission.planner.robots[agent].target_index)}


def _checked_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not (
            0 <= int(seed) < SEED_LIMIT):
        raise ValueError(f"seed: expected an integer from 0 to 2^32 - 1, got {shown(seed)}")
    return int(seed)

