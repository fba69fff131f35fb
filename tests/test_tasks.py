"""Allocation from the subjects' automata: the paper's story lines and a brute-force check."""

from __future__ import annotations

import itertools
import math
import random

import pytest

from sar_viz.config import RobotConfig, Scenario, SubjectConfig, TaskConfig
from sar_viz.scenario import ScenarioError, check_scenario
from sar_viz.supervisor.tasks import UNSATISFIABLE, Allocation, TaskAllocator

NO_ENV = {"wind": False, "untraversable": False}
WIND = {"wind": True, "untraversable": False}
WIND_UNTRAV = {"wind": True, "untraversable": True}

# Paper-like team: bipeds bottom-left, q0 bottom-right, q1 top-left; S1 right, S2 top.
POSITIONS = {
    "biped_0": (1.0, 1.0),
    "biped_1": (2.0, 1.0),
    "quad_0": (18.0, 2.0),
    "quad_1": (3.0, 16.0),
}
SUBJECTS_XY = {"S1": (15.0, 5.0), "S2": (5.0, 15.0)}


def make_scenario(
    positions: dict[str, tuple[float, float]] = POSITIONS,
    subjects: tuple[tuple[str, str], ...] = (("S1", "S1"), ("S2", "S2")),
    **kw,
) -> Scenario:
    robots = tuple(
        RobotConfig(rid, "biped" if rid.startswith("biped") else "quadrotor", (*xy, 0.0))
        for rid, xy in positions.items()
    )
    return Scenario(
        name="test",
        description="test",
        robots=robots,
        subjects=tuple(SubjectConfig(sid, f) for sid, f in subjects),
        **kw,
    )


def team(positions=POSITIONS):
    return [
        (rid, "biped" if rid.startswith("biped") else "quadrotor", xy)
        for rid, xy in positions.items()
    ]


def allocate(alloc: TaskAllocator, positions=POSITIONS, subjects=SUBJECTS_XY) -> Allocation:
    return alloc.allocate(team(positions), subjects)


def search_only(a: Allocation, *robots: str) -> bool:
    return all(a.tasks[r] == ("SEARCH", None) for r in robots)


# ------------------------------------------------------------------------------ story lines


def test_no_wind_s1_by_quad_s2_by_bipeds_with_mapping() -> None:
    alloc = TaskAllocator(make_scenario())
    a = allocate(alloc)
    assert search_only(a, *POSITIONS)
    assert [alloc.next_observation(s) for s in ("S1", "S2")] == ["found", "found"]
    assert a.subjects["S1"].tasks == ("SEARCH",) and a.subjects["S1"].state == 0

    v = alloc.version
    assert alloc.observe("S1", "found", NO_ENV)
    assert alloc.version > v
    assert alloc.next_observation("S1") == "rescued_quad"
    assert alloc.status("S1").obligation.startswith("rescued_quad | F(")
    a = allocate(alloc)
    assert a.tasks["quad_0"] == ("RESCUE_QUAD", "S1")  # nearest quadrotor to S1
    assert search_only(a, "biped_0", "biped_1", "quad_1")

    # no automaton step: the allocation is kept although quad_1 is now much closer to S1
    moved = dict(POSITIONS, quad_1=(15.0, 5.5))
    assert allocate(alloc, moved) is a

    assert alloc.observe("S2", "found", NO_ENV)
    assert alloc.waiting_for("S2") == "rescued_biped"
    a = allocate(alloc, moved)
    assert a.tasks["quad_0"] == ("RESCUE_QUAD", "S1")  # incumbent kept
    assert a.robots_on("RESCUE_BIPED", "S2") == ("biped_0", "biped_1")
    assert a.tasks["quad_1"] == ("MAPPING", "S2")  # the free quadrotor maps around the bipeds
    assert a.waiting == ()

    assert alloc.observe("S1", "rescued_quad", NO_ENV)
    assert alloc.accepted("S1") and alloc.next_observation("S1") is None
    assert alloc.waiting_for("S1") == "accepted"
    a = allocate(alloc, moved)
    assert a.tasks["quad_0"] == ("SEARCH", None)
    assert a.tasks["quad_1"] == ("MAPPING", "S2")

    assert alloc.observe("S2", "rescued_biped", NO_ENV)
    a = allocate(alloc, moved)
    assert all(st.accepted for st in a.subjects.values())
    assert search_only(a, *POSITIONS)
    assert not alloc.observe("S2", "rescued_biped", NO_ENV)  # accepting states are absorbing


def test_wind_from_start_s1_goes_to_bipeds_and_s2_waits_for_them() -> None:
    alloc = TaskAllocator(make_scenario())
    assert alloc.observe("S1", "found", WIND)
    assert alloc.next_observation("S1") == "rescued_biped"
    assert alloc.status("S1").tasks == ("RESCUE_BIPED", "MAPPING")
    a = allocate(alloc)
    assert a.robots_on("RESCUE_BIPED", "S1") == ("biped_0", "biped_1")
    # mapping quadrotor: the one nearest to the carrying bipeds (centroid (1.5, 1))
    assert math.dist((1.5, 1.0), POSITIONS["quad_1"]) < math.dist((1.5, 1.0), POSITIONS["quad_0"])
    assert a.robots_on("MAPPING", "S1") == ("quad_1",)

    # S2 found: it needs the same two bipeds; S1 (earlier in the scenario) keeps them
    alloc.observe("S2", "found", NO_ENV)
    a = allocate(alloc)
    assert a.robots_on("RESCUE_BIPED", "S1") == ("biped_0", "biped_1")
    assert {(w.subject_id, w.task) for w in a.waiting} == {
        ("S2", "RESCUE_BIPED"),
        ("S2", "MAPPING"),
    }
    assert a.tasks["quad_0"] == ("SEARCH", None)

    alloc.observe("S1", "rescued_biped", WIND)
    assert alloc.accepted("S1")
    a = allocate(alloc)
    assert a.robots_on("RESCUE_BIPED", "S2") == ("biped_0", "biped_1")
    assert len(a.robots_on("MAPPING", "S2")) == 1 and a.waiting == ()


def test_wind_switched_on_hands_s1_from_quad_to_bipeds() -> None:
    alloc = TaskAllocator(make_scenario())
    aut = alloc.automaton("S1")
    alloc.observe("S1", "found", NO_ENV)
    waiting_quad = alloc.state("S1")
    assert allocate(alloc).tasks["quad_0"] == ("RESCUE_QUAD", "S1")

    # environment change for a subject that is not found: recorded, no step
    assert not alloc.observe("S2", None, WIND)
    assert alloc.state("S2") == 0 and alloc.next_observation("S2") == "found"
    # unchanged environment: no step
    assert not alloc.observe("S1", None, NO_ENV)

    v = alloc.version
    assert alloc.observe("S1", None, WIND)  # quad on its way, wind comes up at S1
    assert alloc.version > v
    assert alloc.state("S1") == aut.step(waiting_quad, {"found", "wind"})
    assert alloc.next_observation("S1") == "rescued_biped"
    a = allocate(alloc)
    assert a.tasks["quad_0"] != ("RESCUE_QUAD", "S1")
    assert a.robots_on("RESCUE_QUAD") == ()
    assert a.robots_on("RESCUE_BIPED", "S1") == ("biped_0", "biped_1")
    assert len(a.robots_on("MAPPING", "S1")) == 1

    # a quadrotor report no longer satisfies S1 in wind; the wind dropping hands it back
    assert not alloc.observe("S1", "rescued_quad", WIND) and not alloc.accepted("S1")
    assert alloc.observe("S1", None, NO_ENV)
    assert alloc.state("S1") == waiting_quad
    assert allocate(alloc).tasks["quad_0"] == ("RESCUE_QUAD", "S1")


def test_wind_and_untraversable_make_s1_unsatisfiable_s2_continues() -> None:
    alloc = TaskAllocator(make_scenario())
    alloc.observe("S1", "found", WIND_UNTRAV)
    assert alloc.state("S1") == 0  # the automaton did not move
    assert alloc.next_observation("S1") == UNSATISFIABLE and alloc.unsatisfiable("S1")
    st = alloc.status("S1")
    assert st.unsatisfiable and st.waiting_for is None and st.tasks == () and st.found

    alloc.observe("S2", "found", WIND)  # wind does not matter to S2
    a = allocate(alloc)
    assert not a.subjects["S2"].unsatisfiable
    assert a.robots_on("RESCUE_BIPED", "S2") == ("biped_0", "biped_1")
    assert len(a.robots_on("MAPPING", "S2")) == 1
    assert a.robots_on("RESCUE_BIPED", "S1") == () and a.robots_on("RESCUE_QUAD") == ()

    # the terrain turns out traversable after all while S2 is being carried: S1 wants the
    # bipeds, but the incumbents stay on S2 and S1's rescue waits
    assert alloc.observe("S1", None, WIND)
    assert alloc.next_observation("S1") == "rescued_biped"
    a = allocate(alloc)
    assert a.robots_on("RESCUE_BIPED", "S2") == ("biped_0", "biped_1")
    assert ("S1", "RESCUE_BIPED") in {(w.subject_id, w.task) for w in a.waiting}


def test_unsatisfiable_before_found_with_the_environment_held() -> None:
    alloc = TaskAllocator(make_scenario())
    assert not alloc.observe("S1", None, WIND_UNTRAV)  # not found: no step
    assert alloc.next_observation("S1") == UNSATISFIABLE
    assert not alloc.observe("S1", None, WIND)
    assert alloc.next_observation("S1") == "found"


# ------------------------------------------------------------------------------ brute force


def brute_force_nearest(pool, xy, ref, k) -> float:
    """Smallest total distance to `ref` of any k robots of `pool`."""
    return min(sum(math.dist(xy[r], ref) for r in c) for c in itertools.combinations(pool, k))


@pytest.mark.parametrize("seed", range(6))
def test_three_by_three_allocation_respects_kinds_counts_and_nearest(seed: int) -> None:
    rng = random.Random(seed)
    ids = [f"biped_{i}" for i in range(3)] + [f"quad_{i}" for i in range(3)]
    positions = {r: (rng.uniform(0, 20), rng.uniform(0, 20)) for r in ids}
    subjects_xy = {s: (rng.uniform(0, 20), rng.uniform(0, 20)) for s in ("S1", "S2", "S3")}
    order = [("S1", "S1"), ("S2", "S2"), ("S3", "S2")]
    rng.shuffle(order)
    sc = make_scenario(positions, tuple(order))
    alloc = TaskAllocator(sc)
    for sid, _ in order:
        alloc.observe(sid, "found", WIND if sid == "S1" and seed % 2 else NO_ENV)
    a = alloc.allocate(team(positions), subjects_xy)
    kind = {r.id: r.kind for r in sc.robots}
    tasks = {t.name: t for t in sc.tasks}

    taken: set[str] = set()
    for sid, _ in order:  # scenario order is priority order
        names = sorted(a.subjects[sid].tasks, key=lambda n: tasks[n].behaviour != "rescue")
        for name in names:
            task = tasks[name]
            chosen = a.robots_on(name, sid)
            assert all(kind[r] in task.robots for r in chosen)
            free = [r for r in ids if r not in taken]
            eligible = [r for r in free if kind[r] in task.robots]
            waits = (sid, name) in {(w.subject_id, w.task) for w in a.waiting}
            if task.behaviour == "rescue":
                ref = subjects_xy[sid]
            else:
                carriers = [
                    xy for r, xy in positions.items() if a.tasks[r][1] == sid and r in taken
                ]
                if not carriers:
                    assert waits and not chosen
                    continue
                ref = tuple(sum(c[i] for c in carriers) / len(carriers) for i in (0, 1))
            if len(eligible) < task.n_min:
                assert waits and not chosen
                continue
            assert not waits
            assert len(chosen) == min(task.n_max, len(eligible))
            best = brute_force_nearest(eligible, positions, ref, len(chosen))
            assert sum(math.dist(positions[r], ref) for r in chosen) == pytest.approx(best)
            taken.update(chosen)
    for r in ids:
        if r not in taken:
            assert a.tasks[r] == ("SEARCH", None)
    # 3 bipeds, and S2-formula subjects need 2 each: at most one biped rescue is staffed
    assert len([r for r in ids if a.tasks[r][0] == "RESCUE_BIPED"]) <= 2


def test_custom_tasks_counts_between_n_min_and_n_max() -> None:
    tasks = (
        TaskConfig("SEARCH", "search", 1, None, ("biped", "quadrotor")),
        TaskConfig("RESCUE_ANY", "rescue", 2, 3, ("biped", "quadrotor")),
    )
    sc = make_scenario(
        subjects=(("A", "any"), ("B", "any")),
        tasks=tasks,
        observation_tasks={"found": ("SEARCH",), "rescued_quad": ("RESCUE_ANY",)},
        formulas={"any": "F(found & X rescued_quad)"},
    )
    alloc = TaskAllocator(sc)
    alloc.observe("A", "found", NO_ENV)
    alloc.observe("B", "found", NO_ENV)
    where = {"A": (0.0, 0.0), "B": (20.0, 20.0)}
    a = alloc.allocate(team(), where)
    assert a.robots_on("RESCUE_ANY", "A") == ("biped_0", "biped_1", "quad_1")  # n_max nearest
    assert a.robots_on("RESCUE_ANY", "B") == ()  # one robot left < n_min
    assert [(w.subject_id, w.task) for w in a.waiting] == [("B", "RESCUE_ANY")]
    # a busy incumbent stays; a busy free robot is not picked
    b = alloc.allocate(team(), where, busy=("quad_1",))
    assert b is not a and b.tasks == a.tasks
    fresh = TaskAllocator(sc)
    fresh.observe("A", "found", NO_ENV)
    c = fresh.allocate(team(), where, busy=("quad_1",))
    assert c.robots_on("RESCUE_ANY", "A") == ("biped_0", "biped_1", "quad_0")
    assert c.tasks["quad_1"] == ("SEARCH", None)


def test_priority_follows_scenario_order() -> None:
    # both subjects need the two bipeds, which stand next to S2
    for order, winner in (
        ((("S1", "S2b"), ("S2", "S2b")), "S1"),
        ((("S2", "S2b"), ("S1", "S2b")), "S2"),
    ):
        sc = make_scenario(subjects=order, formulas={"S2b": "F(found & X rescued_biped)"})
        alloc = TaskAllocator(sc)
        for sid, _ in order:
            alloc.observe(sid, "found", NO_ENV)
        a = alloc.allocate(team(), {"S1": (19.0, 19.0), "S2": (1.5, 1.5)})
        assert a.robots_on("RESCUE_BIPED", winner) == ("biped_0", "biped_1")


def test_subjects_with_shared_formula_have_independent_states() -> None:
    sc = make_scenario(subjects=(("S1", "S2"), ("S2", "S2"), ("S3", "S2")))
    alloc = TaskAllocator(sc)
    alloc.observe("S2", "found", NO_ENV)
    assert [alloc.waiting_for(s) for s in ("S1", "S2", "S3")] == ["found", "rescued_biped", "found"]


# ------------------------------------------------------------------------------ errors, orbit


def test_scenario_errors() -> None:
    """The allocator takes scenarios as the loader checked them; these the loader refuses."""
    cases = [
        ({"formulas": {"S1": "F fire", "S2": "F found"}}, "formulas.S1", "unknown atom 'fire'"),
        ({"formulas": {"S1": "G found", "S2": "F found"}}, "formulas.S1", "not co-safe"),
        ({"subjects": (("S1", "nope"),)}, "subjects[0].formula", "got 'nope'"),
        ({"observation_tasks": {"found": ("LOOK",)}}, "observation_tasks.found[0]", "'LOOK'"),
    ]
    for kw, key, detail in cases:
        with pytest.raises(ScenarioError) as info:
            check_scenario(make_scenario(**kw))
        assert info.value.key == key and detail in str(info.value), info.value
    alloc = TaskAllocator(make_scenario())
    with pytest.raises(ValueError, match="unknown environment observation"):
        alloc.observe("S1", None, {"rain": True})
    with pytest.raises(ValueError, match="unknown robot observation"):
        alloc.observe("S1", "wind", NO_ENV)
