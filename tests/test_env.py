"""sar_viz.env: the mission as a PettingZoo ParallelEnv, and a policy over its observations
plugged back into a mission as a search policy (docs/learned.md)."""

from __future__ import annotations

import math
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from gymnasium.utils.env_checker import data_equivalence  # noqa: E402
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

from sar_viz.enums import EventKind, TaskBehaviour  # noqa: E402
from sar_viz.env import ObservationSearch, parallel_env, use_search_policy  # noqa: E402
from sar_viz.mission import Mission  # noqa: E402
from sar_viz.planner.policies import PolicyError, PolicySetup, knowable_scenario  # noqa: E402
from sar_viz.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SIDE = 6
"""tiny: 36 candidates, a 6 x 6 grid of cell centres over 10 x 10 m."""
PITCH = 10.0 / SIDE


def _handmade():
    sys.path.insert(0, str(ROOT / "examples" / "learned_policy"))
    try:
        import handmade_search
    finally:
        sys.path.pop(0)
    return handmade_search


handmade = _handmade()


def _candidates() -> np.ndarray:
    """The candidate grid as docs/learned.md states it (row by row, x fastest)."""
    c = (np.arange(SIDE) + 0.5) * PITCH
    return np.array([(x, y) for y in c for x in c])


@pytest.fixture(scope="module")
def env():
    e = parallel_env("tiny", max_steps=150)
    yield e
    e.close()


def test_parallel_api_test_passes_without_warnings():
    env = parallel_env("tiny", max_steps=6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=10)
    assert env.agents == []  # truncated at max_steps: every agent left
    env.close()


def test_parallel_seed_test_passes():
    parallel_seed_test(lambda: parallel_env("tiny", max_steps=5), num_cycles=10)


def test_spaces_are_one_object_per_agent_and_hold_the_observations(env):
    obs, infos = env.reset(seed=0)
    assert env.possible_agents == ["biped_0", "biped_1", "quad_0", "quad_1"]
    assert env.agents == env.possible_agents
    spaces = {id(env.observation_space(a)) for a in env.agents}
    assert len(spaces) == 4
    for a in env.agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
        assert env.action_space(a).n == SIDE * SIDE
        space = env.observation_space(a)
        assert space.contains(obs[a])
        assert obs[a]["self"].dtype == np.float32 and obs[a]["self"].shape == (10,)
        assert obs[a]["window"].shape == (4, 7, 7)
        assert obs[a]["candidates"].shape == (36, 5)
        assert obs[a]["action_mask"].dtype == np.int8
        assert infos[a] == {"searching": True, "action_used": False, "target_index": -1}
    with pytest.raises(ValueError, match="unknown agent 'nobody'"):
        env.observation_space("nobody")


def test_the_observation_holds_the_estimates_around_the_robot(env):
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step({a: 0 for a in env.agents})
    m = env.mission
    h = PITCH / 2  # the lattice: half the candidate spacing
    cand = _candidates()
    for rid, robot in m.simulator.robots.items():
        o = obs[rid]
        x, y = robot.state[:2]
        jx, jy = round(x / h), round(y / h)
        inside = o["window"][3] > 0
        for row in range(7):
            for col in range(7):
                nx, ny = jx + col - 3, jy + row - 3
                in_map = 0 <= nx <= 2 * SIDE and 0 <= ny <= 2 * SIDE
                assert inside[row, col] == in_map
                if not in_map:
                    assert not o["window"][:, row, col].any()
                    continue
                p = np.array([[nx * h, ny * h]])
                mean, std = m.belief_map.mean_std(p)
                assert o["window"][0, row, col] == pytest.approx(np.clip(mean[0], 0, 1),
                                                                 abs=1e-6)
                assert o["window"][1, row, col] == pytest.approx(
                    np.clip(std[0] / m.scenario.belief.signal_std, 0, 1), abs=1e-5)
                slope = min(m.terrain_map.slope_magnitude(p)[0], 1.0)
                assert o["window"][2, row, col] == pytest.approx(slope, abs=0.03)
        assert o["self"][:2] == pytest.approx([x / 10, y / 10], abs=1e-6)
        assert o["self"][-1] == pytest.approx(4 / 150)  # the step its action is for
        np.testing.assert_allclose(o["candidates"][:, 0], (cand[:, 0] - x) / 10, atol=1e-6)
        np.testing.assert_allclose(o["candidates"][:, 1], (cand[:, 1] - y) / 10, atol=1e-6)
        mean, _ = m.belief_map.mean_std(cand)
        np.testing.assert_allclose(o["candidates"][:, 2], np.clip(mean, 0, 1), atol=1e-6)
        near = (np.abs(cand[:, 0] / h - jx) <= 3.01) & (np.abs(cand[:, 1] / h - jy) <= 3.01)
        np.testing.assert_array_equal(o["candidates"][:, 4] > 0, near)
        # what the planner holds retired at its next assignment: those reached so far, and
        # those a robot stands within reach_m of now
        reached = np.zeros(36, dtype=bool)
        for r in m.simulator.robots.values():
            reached |= np.hypot(*(cand - r.xy).T) <= m.scenario.assignment.reach_m
        np.testing.assert_array_equal(o["action_mask"] == 0, m.planner.retired | reached)


def test_a_seed_gives_the_same_episode_and_no_seed_the_next_of_its_stream(env):
    def episode(seed, steps=4):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for k in range(steps):
            out.append(env.step({a: (7 * k + i) % 36 for i, a in enumerate(env.agents)}))
        return out

    first = episode(3)
    assert data_equivalence(first, episode(3))
    assert not data_equivalence(first[0], episode(4)[0])
    env.reset(seed=3)
    after_three, _ = env.reset()
    env.reset(seed=3)
    assert data_equivalence(after_three, env.reset()[0])
    assert not data_equivalence(after_three, first[0])


def test_actions_count_only_for_due_searchers_and_the_reward_is_the_belief_removed(env):
    obs, _ = env.reset(seed=1)
    initial = env.last_record.metrics.avg_belief
    last, used_any, unused_any = initial, 0, 0
    rng = np.random.default_rng(5)
    for _ in range(25):
        before = {a: env.mission.planner.robots[a].target for a in env.agents}
        actions = {a: int(rng.integers(36)) for a in env.agents}
        obs, rewards, term, trunc, infos = env.step(actions)
        record = env.last_record
        found = sum(e.kind == EventKind.FOUND for e in record.events)
        expected = (last - record.metrics.avg_belief) / initial + found
        last = record.metrics.avg_belief
        assert len(set(rewards.values())) == 1  # one team reward
        assert rewards["biped_0"] == pytest.approx(expected, rel=1e-9, abs=1e-12)
        for a, info in infos.items():
            if not info["searching"]:
                continue
            target = env.mission.planner.robots[a].target
            if info["action_used"]:
                used_any += 1
                assert info["target_index"] == actions[a]
                assert target == pytest.approx(tuple(_candidates()[actions[a]]))
            else:
                unused_any += 1
                assert target == before[a]
    assert used_any and unused_any


def test_handmade_policy_in_the_environment_runs_to_a_complete_mission(env):
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, rewards, term, trunc, infos = env.step(
            {a: handmade.best_belief_in_window(obs[a]) for a in env.agents})
    assert env.mission.complete and all(term.values()) and not any(trunc.values())
    assert env.last_record.step < 150
    with pytest.raises(ValueError, match="the episode is over"):
        env.step({})


def _moved_subjects(scenario):
    """The same mission with its subjects hidden elsewhere (and nothing else changed)."""
    moved = {"S1": (8.6, 5.4), "S2": (5.8, 9.0)}
    return replace(scenario, subjects=tuple(replace(s, position_m=moved[s.id])
                                            for s in scenario.subjects))


def test_observations_do_not_depend_on_where_hidden_subjects_are():
    sc = load_scenario("tiny")
    envs = [parallel_env(sc, max_steps=150), parallel_env(_moved_subjects(sc), max_steps=150)]
    first = [e.reset(seed=0)[0] for e in envs]
    assert data_equivalence(first[0], first[1])
    compared = 0
    for _ in range(150):
        obs = first[0]
        actions = {a: handmade.best_belief_in_window(obs[a]) for a in envs[0].agents}
        out = [e.step(actions) for e in envs]
        if any(any(ev.kind == EventKind.FOUND for ev in e.last_record.events) for e in envs):
            break
        assert data_equivalence(out[0], out[1]), f"step {compared + 1}"
        first = [o[0] for o in out]
        compared += 1
    else:
        pytest.fail("no subject was found in 150 steps")
    assert compared >= 10
    for e in envs:
        e.close()


class Recording(ObservationSearch):
    """The wrapper as it is, noting what it chose and what the planner gave it to choose from."""

    def __init__(self, setup, act):
        super().__init__(setup, act, name=handmade.NAME)
        self.chosen: list[tuple[int, str, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
        self.chosen = []

    def choose(self, context):
        outcome = super().choose(context)
        mean, std = context.belief.mean_std(context.candidates)  # the BeliefMap behind it
        xy = {s.id: s.xy.copy() for s in context.due}
        self.chosen += [(context.step, t.robot_id, t.candidate_index, xy[t.robot_id],
                         context.retired.copy(), mean, std) for t in outcome.targets]
        return outcome


def test_the_handmade_policy_as_a_search_policy_moves_robots_to_its_picks():
    sc = load_scenario("tiny")
    mission = Mission(sc, seed=0)
    policy = Recording(PolicySetup(knowable_scenario(sc)), handmade.best_belief_in_window)
    use_search_policy(mission, handmade.NAME, policy)
    mission.reset(0)
    mission.reset(0)  # it survives resets
    assert mission.planner.search is policy and mission.planner.search_name == handmade.NAME
    cand, h, sigma = _candidates(), PITCH / 2, sc.belief.signal_std
    held: dict[str, tuple[int, float]] = {}
    picks = reached = 0
    for _ in range(60):
        policy.chosen.clear()
        record = mission.step()
        robots = {r.id: r for r in record.robots}
        for step, rid, index, (x, y), retired, mean, std in policy.chosen:
            assert step == record.step
            # the pick, recomputed from the same belief by another route: among the candidates
            # not retired within 3 half-spacings of the robot's lattice node (its 7 x 7
            # window), the best mean + std / sigma
            near = ((np.abs(cand[:, 0] / h - round(x / h)) <= 3.01)
                    & (np.abs(cand[:, 1] / h - round(y / h)) <= 3.01) & ~retired)
            score = np.clip(mean, 0, 1) + np.clip(std / sigma, 0, 1)
            assert near[index]
            assert score[index] == pytest.approx(score[near].max(), abs=1e-5)
            assert robots[rid].target_m == pytest.approx(tuple(cand[index]))
            d = float(np.hypot(*(np.array(robots[rid].position_m[:2]) - cand[index])))
            held[rid] = (index, d)
            picks += 1
        for rid, (index, d0) in list(held.items()):
            if (mission.supervisor.behaviour(rid) is not TaskBehaviour.SEARCH
                    or robots[rid].target_m != pytest.approx(tuple(cand[index]))):
                del held[rid]
                continue
            d = float(np.hypot(*(np.array(robots[rid].position_m[:2]) - cand[index])))
            if d < sc.assignment.reach_m:
                reached += 1
                assert d < d0 or d0 < sc.assignment.reach_m
                del held[rid]
        if mission.done:
            break
    assert picks >= 8 and reached >= 4, (picks, reached)
    mission.close()


def test_a_policy_that_returns_no_candidate_is_reported_and_the_mission_goes_on():
    sc = load_scenario("tiny")
    mission = Mission(sc, seed=0)
    use_search_policy(mission, "broken", ObservationSearch(
        PolicySetup(knowable_scenario(sc)), lambda obs: 99, name="broken"))
    mission.reset(0)
    record = mission.step()
    errors = [e.message for e in record.events if e.kind == EventKind.POLICY_ERROR]
    assert errors == ["search policy 'broken' chose candidate 99 for biped_0, expected 0 to 35"]
    with pytest.raises(PolicyError, match=r"chose 'x' for r, expected a candidate index"):
        ObservationSearch(PolicySetup(knowable_scenario(sc)), lambda o: "x")._index("r", "x")
    mission.close()


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"window_cells": 4}, "window_cells: expected an odd integer from 1 to 63, got 4"),
    ({"max_steps": 0}, "max_steps: expected an integer from 1 to 20000, got 0"),
    ({"seed": -1}, "seed: expected an integer from 0 to 2^32 - 1, got -1"),
    ({"motion": "warp"}, "motion: expected one of "),
    ({"found_bonus": math.nan}, "found_bonus: expected a finite number, got nan"),
    ({"render_mode": "human"}, "render_mode: this environment does not render"),
])
def test_bad_arguments_are_one_line(kwargs, message):
    with pytest.raises(ValueError) as info:
        parallel_env("tiny", **kwargs)
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_bad_actions_are_one_line_and_leave_the_episode_as_it_was(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="call reset"):
        parallel_env("tiny").step({})
    for actions, message in [
        ({"biped_0": 36}, r"actions\['biped_0'\]: expected a candidate index 0 to 35, got 36"),
        ({"biped_0": 1.5}, r"got 1.5"),
        ({"biped_0": True}, r"got True"),
        ({"ghost": 0}, r"'ghost' is not a live agent"),
        ([0, 1], r"expected a dict agent -> candidate index, got list"),
    ]:
        with pytest.raises(ValueError, match=message):
            env.step(actions)
    assert env.mission.step_index == 0
    env.step({"biped_0": np.int64(3)})
    assert env.mission.step_index == 1


def test_without_pettingzoo_the_environment_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pettingzoo", None)
    monkeypatch.delitem(sys.modules, "sar_viz.env.parallel", raising=False)
    with pytest.raises(ModuleNotFoundError) as info:
        parallel_env("tiny")
    assert str(info.value) == ("sar_viz.env.parallel_env needs pettingzoo, which is not "
                               "installed: pip install 'sar_viz[rl]'")
    assert info.value.__cause__ is None and info.value.__suppress_context__
