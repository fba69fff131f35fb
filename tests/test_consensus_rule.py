"""The consensus rule in a mission (`assignment.consensus`, issue 27) and the conflict counts of
a run: `paper` moves robots that were not due when they are in a conflict (Sec. V-A2),
`due_only` never does; the counts in summary.json are those of the steps in the state log. The
rule itself is checked against brute force in test_auction.py."""

from __future__ import annotations

import json
from dataclasses import replace
from importlib import resources

import pytest

from sar_viz.config import Scenario
from sar_viz.mission import Mission, MissionOptions
from sar_viz.record import ConflictCounts
from sar_viz.runs.runner import run_mission
from sar_viz.scenario import ScenarioError, load_scenario, scenario_from_text


def _rule(sc: Scenario, rule: str) -> Scenario:
    return replace(sc, assignment=replace(sc.assignment, consensus=rule))


def _watched(mission: Mission) -> list:
    """Every (context, outcome) the mission's search policy gives, in order."""
    seen: list = []
    choose = mission.planner.search.choose

    def spy(context):
        outcome = choose(context)
        seen.append((context, outcome))
        return outcome

    mission.planner.search.choose = spy  # type: ignore[method-assign]
    return seen


@pytest.mark.parametrize("rule", ["paper", "due_only"])
def test_only_the_paper_rule_moves_robots_that_were_not_due(rule):
    mission = Mission(_rule(load_scenario("tiny"), rule), seed=0)
    seen = _watched(mission)
    moved = 0
    total = ConflictCounts()
    try:
        for _ in range(150):
            n_before = len(seen)
            record = mission.step()
            targets = {r.id: r.target_m for r in record.robots}
            for context, outcome in seen[n_before:]:
                due = {s.id for s in context.searchers if s.due}
                for t in outcome.reassigned:
                    assert t.robot_id not in due
                    assert targets[t.robot_id] == pytest.approx(t.target_m)
                    moved += 1
                total = total + outcome.conflicts
            assert record.conflicts == sum((o.conflicts for _, o in seen[n_before:]),
                                           ConflictCounts())
    finally:
        mission.close()
    assert total.same_target + total.crossing > 0 and total.resolved > 0
    if rule == "paper":
        assert moved > 0
    else:
        assert moved == 0


def test_the_rules_give_different_missions_and_due_only_is_the_default():
    assert load_scenario("paper_default").assignment.consensus == "due_only"
    sc = load_scenario("tiny")
    runs = {}
    for rule in ("paper", "due_only"):
        mission = Mission(_rule(sc, rule), seed=0)
        try:
            runs[rule] = [tuple(r.target_m for r in mission.step().robots) for _ in range(120)]
        finally:
            mission.close()
    assert runs["paper"] != runs["due_only"]


def test_the_consensus_key_is_checked_by_the_loader():
    text = (resources.files("sar_viz") / "scenarios" / "tiny.toml").read_text()
    assert "\n[assignment]\n" in text

    def with_rule(value: str) -> str:
        return text.replace("\n[assignment]\n", f"\n[assignment]\nconsensus = {value}\n")

    assert scenario_from_text(with_rule('"paper"'), "a.toml").assignment.consensus == "paper"
    with pytest.raises(ScenarioError) as err:
        scenario_from_text(with_rule('"both"'), "a.toml")
    message = str(err.value)
    assert "a.toml" in message and "consensus" in message and "both" in message
    assert "\n" not in message


def test_summary_counts_the_conflicts_of_the_logged_steps(tmp_path):
    sc = _rule(load_scenario("tiny"), "paper")
    summary = run_mission(sc, 0, MissionOptions(), tmp_path / "run", steps=80, progress=False,
                          plots=None)
    from sar_viz.runs.replay import ReplayMission

    replay = ReplayMission(tmp_path / "run")
    logged = sum((replay.seek(k).conflicts for k in range(0, 81)), ConflictCounts())
    assert logged.same_target + logged.crossing > 0
    assert summary.conflicts == logged.as_dict()
    data = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert data["conflicts"] == logged.as_dict()
