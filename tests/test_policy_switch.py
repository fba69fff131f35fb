"""Choosing, switching and failing policies, end to end: a `SetPolicy` is a command like any
other (a recorded session replays to the same rows), a policy that fails ends a headless run
with one line naming it and leaves the run directory whole, and a name that is not installed
is refused before anything starts."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sar_viz import cli
from sar_viz.mission import Mission, MissionOptions
from sar_viz.planner.policies import (
    PolicySetup,
    SearchContext,
    SearchOutcome,
    SearchTarget,
    registry,
)
from sar_viz.record import SetPolicy
from sar_viz.runs.runner import run_mission
from sar_viz.runs.steering import ScheduledCommand, SteeringError, command_from_json
from sar_viz.scenario import load_scenario


class NearestCandidate:
    """Test policy: every due robot takes the candidate nearest to it that is not retired."""

    def __init__(self, setup: PolicySetup) -> None:
        self.resets: list[int] = []

    def reset(self, seed: int) -> None:
        self.resets.append(seed)

    def choose(self, context: SearchContext) -> SearchOutcome:
        out = []
        for s in context.due:
            d = np.hypot(*(context.candidates - s.xy).T)
            d[context.retired] = np.inf
            d[d < context.assignment.reach_m] = np.inf
            i = int(np.argmin(d))
            out.append(SearchTarget(s.id, tuple(context.candidates[i]), i))
        return SearchOutcome(tuple(out))


class Raises:
    """Test policy: fails at its first call."""

    def __init__(self, setup: PolicySetup) -> None:
        pass

    def reset(self, seed: int) -> None:
        pass

    def choose(self, context: SearchContext) -> SearchOutcome:
        raise RuntimeError("boom")


@pytest.fixture(autouse=True)
def test_policies(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(registry._BUILTIN_SEARCH, "nearest_test",
                        f"{__name__}:NearestCandidate")
    monkeypatch.setitem(registry._BUILTIN_SEARCH, "raises_test", f"{__name__}:Raises")
    monkeypatch.setitem(registry._BUILTIN_SEARCH, "unmakeable_test", f"{__name__}:Unmakeable")


class Unmakeable:
    """Test policy: its factory raises (a plugin whose constructor fails)."""

    def __init__(self, setup: PolicySetup) -> None:
        raise ValueError("no model file")


def _fingerprint(record) -> tuple:
    return (tuple((r.id, r.position_m, r.target_m, r.task) for r in record.robots),
            record.metrics.avg_belief)


def test_a_switch_recorded_live_replays_from_the_commands_file(tmp_path) -> None:
    sc = load_scenario("tiny")
    live = Mission(sc, seed=3)
    rows = [_fingerprint(live.initial_record)]
    for _ in range(10):
        rows.append(_fingerprint(live.step()))
    assert live.policies == ("auction", "mpc")
    live.apply(SetPolicy(search="nearest_test"))  # given at step 10: in effect at step 11
    for _ in range(15):
        rows.append(_fingerprint(live.step()))
    assert live.policies == ("nearest_test", "mpc")
    # the switch took effect at step 11, and not before
    pure = Mission(sc, seed=3)
    unswitched = [_fingerprint(pure.initial_record), *(_fingerprint(pure.step())
                                                       for _ in range(25))]
    assert rows[:11] == unswitched[:11] and rows[11:] != unswitched[11:]
    summary = run_mission(sc, 3, MissionOptions(), tmp_path / "run", steps=25, progress=False,
                          plots=None, record=True,
                          commands=[ScheduledCommand(11, SetPolicy(search="nearest_test"))])
    assert summary.steps_run == 25
    from sar_viz.runs.replay import ReplayMission

    replay = ReplayMission(tmp_path / "run")
    replayed = [_fingerprint(replay.seek(k)) for k in range(26)]
    assert replayed == rows
    assert (tmp_path / "run" / "commands.jsonl").read_text().count("SetPolicy") == 1


def test_a_reset_returns_to_the_scenarios_policy() -> None:
    sc = load_scenario("tiny")
    mission = Mission(sc, seed=1)
    fresh = [_fingerprint(mission.step()) for _ in range(8)]
    mission.apply(SetPolicy(search="nearest_test"))
    for _ in range(5):
        mission.step()
    mission.reset(1)
    assert mission.policies == ("auction", "mpc")
    assert [_fingerprint(mission.step()) for _ in range(8)] == fresh


def test_a_failing_policy_ends_the_run_with_one_line(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    code = cli.main(["run", "--scenario", "tiny", "--search", "raises_test", "--quiet",
                     "--out", str(out)])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: search policy 'raises_test' raised RuntimeError: boom (at step 0; "
                   f"the run in {out} ends at that step)"], err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["stop_reason"].startswith("policy error: ")
    assert summary["steps_run"] == 0
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) == 2  # header and step 0, whole


def test_a_policy_that_fails_mid_mission_keeps_the_robots_targets() -> None:
    sc = load_scenario("tiny")
    mission = Mission(sc, seed=2)
    for _ in range(5):
        before = mission.step()
    mission.apply(SetPolicy(search="raises_test"))
    record = mission.step()
    failed = [e for e in record.events if e.kind == "policy_error"]
    assert len(failed) == 1 and "search policy 'raises_test' raised RuntimeError: boom" in \
        failed[0].message
    assert [r.target_m for r in record.robots] == [r.target_m for r in before.robots]
    mission.apply(SetPolicy(search="auction"))  # the mission goes on with another policy
    after = mission.step()
    assert not [e for e in after.events if e.kind == "policy_error"]


def test_names_that_are_not_installed_are_refused_before_anything_runs(tmp_path) -> None:
    mission = Mission(load_scenario("tiny"), seed=0)
    with pytest.raises(ValueError, match="SetPolicy.search: expected one of auction, "):
        mission.apply(SetPolicy(search="nope"))
    with pytest.raises(SteeringError, match="args of SetPolicy: motion: expected one of mpc"):
        command_from_json('{"step": 3, "command": "SetPolicy", "args": {"motion": "nope"}}')
    assert command_from_json('{"step": 3, "command": "SetPolicy", "args": {"search": '
                             '"nearest_test"}}').command == SetPolicy(search="nearest_test")
    from sar_viz.scenario import ScenarioError, scenario_from_dict, scenario_to_toml

    tiny = load_scenario("tiny")
    text = tmp_path / "s.toml"
    text.write_text(scenario_to_toml(dataclasses.replace(
        tiny, planner=dataclasses.replace(tiny.planner, search="nope"))))

    with pytest.raises(ScenarioError, match=r"planner.search: expected one of auction, .*"
                                            r"got 'nope'"):
        load_scenario(str(text))
    # ... but a recorded run's scenario loads without its policy installed (replays need none)
    sc = dataclasses.replace(load_scenario("tiny"),
                             planner=dataclasses.replace(load_scenario("tiny").planner,
                                                         search="not_here"))
    import tomllib

    from sar_viz.scenario import scenario_to_toml

    back = scenario_from_dict(tomllib.loads(scenario_to_toml(sc)), installed_policies=False)
    assert back.planner.search == "not_here"


def test_a_switch_to_a_policy_that_cannot_be_made_keeps_the_policies_and_says_so() -> None:
    mission = Mission(load_scenario("tiny"), seed=0)
    for _ in range(3):
        before = mission.step()
    mission.apply(SetPolicy(search="unmakeable_test"))
    record = mission.step()
    assert record.step == before.step + 1 and mission.policies == ("auction", "mpc")
    failed = [e.message for e in record.events if e.kind == "policy_error"]
    assert failed == ["search policy 'unmakeable_test' (built-in): could not be made: "
                      "ValueError: no model file"], failed
    assert mission.step().step == record.step + 1  # and it goes on


def test_summary_has_the_lateral_slope_while_searching(tmp_path) -> None:
    """Recomputed from the state log: the bipeds' |lateral slope| on the steps their task was
    SEARCH, pooled; beside the whole-mission figure."""
    sc = load_scenario("tiny")
    summary = run_mission(sc, 0, MissionOptions(), tmp_path / "run", steps=60, progress=False,
                          plots=None)
    from sar_viz.runs.replay import ReplayMission

    replay = ReplayMission(tmp_path / "run")
    slopes = [abs(r.lateral_slope) for k in range(1, 61) for r in replay.seek(k).robots
              if r.kind == "biped" and r.task == "SEARCH"]
    assert slopes and summary.mean_lateral_slope_search == pytest.approx(np.mean(slopes),
                                                                          rel=1e-12)
    data = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert data["mean_lateral_slope_search"] == summary.mean_lateral_slope_search
