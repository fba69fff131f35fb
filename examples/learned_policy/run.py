"""The hand-made policy two ways: acting in the PettingZoo environment, and as a mission's search
policy. No training: a trained policy takes its place the same way (docs/learned.md).

    python examples/learned_policy/run.py [--scenario tiny] [--steps 80] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # run without installing the example

from handmade_search import NAME, best_belief_in_window, make  # noqa: E402

from sar_viz.env import parallel_env, use_search_policy  # noqa: E402
from sar_viz.mission import Mission  # noqa: E402
from sar_viz.planner.policies import PolicySetup, knowable_scenario  # noqa: E402
from sar_viz.scenario import load_scenario  # noqa: E402


def in_the_environment(scenario: str, steps: int, seed: int) -> None:
    """The policy as the environment's agents: every agent acts every step."""
    env = parallel_env(scenario, max_steps=steps)
    obs, _ = env.reset(seed=seed)
    total, used = 0.0, 0
    while env.agents:
        actions = {a: best_belief_in_window(obs[a]) for a in env.agents}
        obs, rewards, _, _, infos = env.step(actions)
        total += next(iter(rewards.values()))
        used += sum(info["action_used"] for info in infos.values())
    assert env.last_record is not None
    found = sum(s.status != "unknown" for s in env.last_record.subjects)
    print(f"environment: {env.last_record.step} steps, team return {total:.3f}, "
          f"{used} actions used, {found} subjects found")
    env.close()


def in_a_mission(scenario: str, steps: int, seed: int) -> None:
    """The same function as the search policy of a plain mission (what the entry point
    `handmade-window` gives a scenario that names it)."""
    sc = load_scenario(scenario)
    mission = Mission(sc, seed=seed)
    use_search_policy(mission, NAME, make(PolicySetup(knowable_scenario(sc))))
    mission.reset(seed)
    record = mission.initial_record
    while not mission.done and mission.step_index < steps:
        record = mission.step()
    found = sum(s.status != "unknown" for s in record.subjects)
    print(f"mission ({NAME}): {record.step} steps, {found} subjects found, average belief "
          f"{record.metrics.avg_belief:.4f}")
    mission.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="tiny")
    parser.add_argument("--steps", type=int, default=80)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    in_the_environment(args.scenario, args.steps, args.seed)
    in_a_mission(args.scenario, args.steps, args.seed)


if __name__ == "__main__":
    main()
