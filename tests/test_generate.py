"""`sar-viz generate`: every generated scenario passes `sar-viz check`, keeps its subjects clear
of the starts, can staff its formulas, follows from its seed, scales with the area like
large_area, and a bad option is one line naming the flag."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sar_viz import cli
from sar_viz.config import MAX_ROBOTS, MAX_SEED, MAX_SUBJECTS, Scenario
from sar_viz.generate import (
    GenerateError,
    GenerateOptions,
    generate_scenario,
    generated_scenario,
    options_from_flags,
    options_from_table,
)
from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario, scenario_from_text
from sar_viz.simulator.world import ProceduralTerrain

ROOT = Path(__file__).resolve().parents[1]

COMBOS: list[dict[str, Any]] = [
    {},
    {"size_m": (10.0, 10.0)},
    {"size_m": (60.0, 40.0), "bipeds": 3, "quadrotors": 1, "subjects": 4},
    {"bipeds": 0, "quadrotors": 3},
    {"bipeds": 1, "quadrotors": 2, "subjects": 3},
    {"bipeds": 4, "quadrotors": 0, "subjects": 3},
    {"bipeds": 1, "quadrotors": 0},
    {"roughness": 0.0},
    {"roughness": 1.0, "wind": True, "subjects": 5},
    {"size_m": (15.0, 80.0), "bipeds": 2, "quadrotors": 5, "subjects": 6, "wind": True},
]
CASES = [(combo, seed) for combo in COMBOS for seed in (0, 1, 7)]
LARGE = {"size_m": (100.0, 100.0), "bipeds": 6, "quadrotors": 6, "subjects": 6, "wind": True}
CASES.append((LARGE, 0))
IDS = [f"{'-'.join(f'{k}={v}' for k, v in combo.items()) or 'defaults'}-s{seed}"
       for combo, seed in CASES]


def _text(combo: dict[str, Any], seed: int) -> str:
    return generate_scenario(GenerateOptions(**combo, seed=seed))


@pytest.fixture(scope="module")
def texts() -> dict[str, str]:
    return {name: _text(combo, seed) for (combo, seed), name in zip(CASES, IDS, strict=True)}


@pytest.fixture(scope="module")
def generated(texts) -> dict[str, Scenario]:
    """The scenario the loader reads from each case's text (every check `check` runs)."""
    return {name: scenario_from_text(text, source=f"{name}.toml") for name, text in texts.items()}


@pytest.mark.parametrize("case", IDS)
def test_a_generated_file_passes_sar_viz_check(case, texts, tmp_path, capsys):
    path = tmp_path / "generated.toml"
    path.write_text(texts[case])
    assert cli.main(["check", str(path)]) == 0
    assert f"{path}: ok" in capsys.readouterr().out


def _robot_observations(formula: str) -> set[str]:
    """The robot-centric atoms a formula names (read from its text, not by the loader)."""
    return set(re.findall(r"\b(found|rescued_quad|rescued_biped)\b", formula))


# The paper's tasks and observation map, which a file leaves out to keep them (SPEC section 6).
PAPER_TASKS = [
    {"name": "SEARCH", "n_min": 1, "robots": ["biped", "quadrotor"]},
    {"name": "RESCUE_QUAD", "n_min": 1, "robots": ["quadrotor"]},
    {"name": "RESCUE_BIPED", "n_min": 2, "robots": ["biped"]},
    {"name": "MAPPING", "n_min": 1, "robots": ["quadrotor"]},
]
PAPER_OBSERVATION_TASKS = {"found": ["SEARCH"], "rescued_quad": ["RESCUE_QUAD"],
                           "rescued_biped": ["RESCUE_BIPED", "MAPPING"]}
PAPER_S1 = "F(found & ((!wind & X rescued_quad) | (wind & !untraversable & X rescued_biped)))"
PAPER_S2 = "F(found & !untraversable & X rescued_biped)"


@pytest.mark.parametrize("case", IDS)
def test_subjects_and_belief_points_keep_clear_of_every_start(case, texts):
    data = tomllib.loads(texts[case])  # the file as written, not through the loader
    keep_out = data.get("belief", {}).get("min_start_distance_m", 8.0)
    assert keep_out == 8.0  # the loader's default, not lowered to make room
    w, h = data["map"]["size_m"]
    subjects = [s["position_m"] for s in data["subjects"]]  # the ground truth is written
    points = [p["position_m"] for p in data["belief"]["points"]]
    for x, y in subjects + points:
        assert 0 <= x <= w and 0 <= y <= h
        for robot in data["robots"]:
            assert math.dist((x, y), robot["start"][:2]) >= keep_out
    assert len(points) == 2 * len(subjects)  # the paper's two belief points per subject


@pytest.mark.parametrize("case", IDS)
def test_the_team_can_staff_every_task_each_formula_calls_for(case, texts):
    data = tomllib.loads(texts[case])
    kinds = [r["kind"] for r in data["robots"]]
    tasks = {t["name"]: t for t in data.get("tasks", PAPER_TASKS)}
    observation_tasks = data.get("observation_tasks", PAPER_OBSERVATION_TASKS)
    formulas = data.get("formulas", {"S1": PAPER_S1, "S2": PAPER_S2})
    for subject in data["subjects"]:
        for obs in _robot_observations(formulas[subject["formula"]]):
            for name in observation_tasks[obs]:
                task = tasks[name]
                eligible = sum(k in task["robots"] for k in kinds)
                assert eligible >= task["n_min"], (subject["id"], obs, name)
    # the strongest specification the team can staff, not a weaker one
    bipeds, quads = kinds.count("biped"), kinds.count("quadrotor")
    atoms = set().union(*(_robot_observations(formulas[s["formula"]]) for s in data["subjects"]))
    if bipeds >= 2 and quads >= 1:
        assert atoms == {"found", "rescued_quad", "rescued_biped"}
        assert {s["formula"] for s in data["subjects"]} <= {"S1", "S2"}
        assert formulas["S1"] == PAPER_S1 and formulas["S2"] == PAPER_S2
        assert "MAPPING" in observation_tasks["rescued_biped"]
    elif bipeds >= 2:
        assert atoms == {"found", "rescued_biped"}
    elif quads >= 1:
        assert atoms == {"found", "rescued_quad"}
    else:
        assert atoms == {"found"}


@pytest.mark.parametrize("case", IDS)
def test_wind_zones_cover_subjects_whose_formula_has_a_wind_branch(case, generated):
    sc = generated[case]
    zones = sc.environment.wind_zones
    wanted = "wind=True" in case
    assert bool(zones) == wanted
    if not wanted:
        return
    branch = [s for s in sc.subjects if "wind" in sc.formulas[s.formula]]
    covered = [s for s in branch
               if any(math.dist(s.position_m or (0, 0), z.center_m) <= z.radius_m for z in zones)]
    assert covered and len(covered) >= len(branch) // 2
    for z in zones:  # each zone lies over one of them, not on some empty spot
        assert any(math.dist(s.position_m or (0, 0), z.center_m) <= z.radius_m for s in branch)


def test_same_seed_same_bytes_other_seed_other_file():
    options = GenerateOptions(size_m=(60.0, 40.0), bipeds=3, quadrotors=2, subjects=4,
                              roughness=0.7, wind=True, seed=12)
    first = generate_scenario(options)
    assert generate_scenario(GenerateOptions(size_m=(60, 40), bipeds=3, quadrotors=2,
                                             subjects=4, roughness=0.7, wind=True,
                                             seed=12)) == first
    other = generate_scenario(GenerateOptions(size_m=(60.0, 40.0), bipeds=3, quadrotors=2,
                                              subjects=4, roughness=0.7, wind=True, seed=13))
    assert other != first
    a, b = tomllib.loads(first), tomllib.loads(other)
    assert a["terrain"]["seed"] != b["terrain"]["seed"]
    assert [s["position_m"] for s in a["subjects"]] != [s["position_m"] for s in b["subjects"]]


def test_wind_adds_zones_to_the_same_map_team_and_subjects():
    calm = tomllib.loads(generate_scenario(GenerateOptions(seed=3)))
    windy = tomllib.loads(generate_scenario(GenerateOptions(seed=3, wind=True)))
    assert "environment" not in calm and windy["environment"]["wind_zones"]
    for key in ("map", "terrain", "robots", "subjects", "belief"):
        assert calm[key] == windy[key], key


def _mean_slope(sc: Scenario) -> float:
    """Mean |gradient| of the true terrain on a 101 x 101 grid."""
    terrain = ProceduralTerrain(sc.terrain, sc.map)
    xs = np.linspace(0.0, sc.map.size_m[0], 101)
    ys = np.linspace(0.0, sc.map.size_m[1], 101)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1)
    return float(np.mean(np.linalg.norm(terrain.gradient(grid), axis=-1)))


@pytest.mark.parametrize("seed", [0, 5])
def test_roughness_zero_is_flatter_than_one(seed):
    slope = {r: _mean_slope(generated_scenario(GenerateOptions(roughness=r, seed=seed)))
             for r in (0.0, 0.5, 1.0)}
    assert slope[0.0] < 1e-12  # a flat plane
    assert slope[0.0] < slope[0.5] < slope[1.0]
    paper = _mean_slope(load_scenario("paper_default"))
    assert 0.5 * paper < slope[0.5] < 2.0 * paper  # the default is the bundled terrain's


@pytest.mark.parametrize("seed", range(4))
def test_subjects_lie_on_traversable_ground_even_at_roughness_one(seed):
    """O_E2 is the estimate's slope around a subject above environment.slope_limit: on the
    true terrain no subject is untraversable by construction."""
    sc = generated_scenario(GenerateOptions(roughness=1.0, bipeds=3, subjects=6, seed=seed))
    terrain = ProceduralTerrain(sc.terrain, sc.map)
    angles = np.linspace(0.0, 2.0 * np.pi, 36, endpoint=False)
    ring = np.concatenate([[[0.0, 0.0]]] + [f * np.column_stack([np.cos(angles), np.sin(angles)])
                                            for f in (0.25, 0.5, 0.75, 1.0)])
    radius = sc.environment.untraversable_radius_m
    for subject in sc.subjects:
        around = np.asarray(subject.position_m) + radius * ring
        assert np.max(np.linalg.norm(terrain.gradient(around), axis=-1)) < \
            sc.environment.slope_limit, subject.id
    assert _mean_slope(sc) > 0.25  # steep ground exists around them


def test_a_100_m_scenario_is_scaled_like_large_area():
    gen = generated_scenario(GenerateOptions(size_m=(100.0, 100.0), bipeds=6, quadrotors=6,
                                             subjects=6))
    ref = load_scenario("large_area")
    assert gen.assignment.n_candidates == ref.assignment.n_candidates == 2500
    assert gen.terrain_gp.n_initial_samples == ref.terrain_gp.n_initial_samples == 1000
    assert gen.terrain.n_random_hills == ref.terrain.n_random_hills == 225
    gen_ridges = gen.terrain.n_random_ridges + len(gen.terrain.ridges)
    assert abs(gen_ridges - (ref.terrain.n_random_ridges + len(ref.terrain.ridges))) <= 1
    assert len(gen.belief.points) == ref.belief.n_random_points == 12
    assert abs(gen.mission.max_steps - ref.mission.max_steps) <= 0.1 * ref.mission.max_steps
    assert [s.formula for s in gen.subjects] == [s.formula for s in ref.subjects]
    assert 0.5 < _mean_slope(gen) / _mean_slope(ref) < 2.0


def test_the_team_starts_in_a_corner_and_r_lies_opposite():
    corners = set()
    for seed in range(8):
        sc = generated_scenario(GenerateOptions(size_m=(40.0, 30.0), bipeds=3, quadrotors=3,
                                                seed=seed))
        w, h = sc.map.size_m
        starts = np.array([r.start[:2] for r in sc.robots])
        corner = (starts[:, 0].mean() > w / 2, starts[:, 1].mean() > h / 2)
        corners.add(corner)
        near = np.array([w if corner[0] else 0.0, h if corner[1] else 0.0])
        assert np.max(np.abs(starts - near)) < 5.0  # a 3 x 2 grid, 1.5 m apart, 1 m in
        rx, ry = sc.map.rescue_xy_m
        assert (rx > w / 2) != corner[0] and (ry > h / 2) != corner[1]
        bipeds = [r.start[:2] for r in sc.robots if r.kind == "biped"]
        assert min(math.dist(a, b) for i, a in enumerate(bipeds) for b in bipeds[i + 1:]) >= 1.5
    assert len(corners) > 1  # the seed picks the corner


def test_a_generated_mission_steps_20_times():
    sc = generated_scenario(GenerateOptions(wind=True, roughness=0.8, seed=4))
    mission = Mission(sc, seed=0, mpc_processes=1)
    try:
        records = [mission.step() for _ in range(20)]
    finally:
        mission.close()
    assert [r.step for r in records] == list(range(1, 21))
    assert all(math.isfinite(v) for r in records for robot in r.robots for v in robot.position_m)
    moved = [math.dist(a.position_m[:2], b.position_m[:2])
             for a, b in zip(records[0].robots, records[-1].robots, strict=True)]
    assert max(moved) > 1.0  # the team set off searching


# --- bad options: one error naming the flag --------------------------------------------------

BAD_FLAGS = [
    ({"size": "5x5"}, "--size", "'5x5'"),
    ({"size": "600x20"}, "--size", "'600x20'"),
    ({"size": "20"}, "--size", "'20'"),
    ({"size": "nanxnan"}, "--size", "'nanxnan'"),
    ({"bipeds": "25"}, "--bipeds", "got 25"),
    ({"bipeds": "-1"}, "--bipeds", "got -1"),
    ({"bipeds": "two"}, "--bipeds", "got 'two'"),
    ({"bipeds": "20", "quadrotors": "10"}, "--bipeds", "20 + 10 = 30"),
    ({"bipeds": "0", "quadrotors": "0"}, "--bipeds", "0 + 0 = 0"),
    ({"quadrotors": "1e3"}, "--quadrotors", "got '1e3'"),
    ({"subjects": "0"}, "--subjects", "got 0"),
    ({"subjects": str(MAX_SUBJECTS + 1)}, "--subjects", f"got {MAX_SUBJECTS + 1}"),
    ({"roughness": "1.5"}, "--roughness", "got 1.5"),
    ({"roughness": "-0.1"}, "--roughness", "got -0.1"),
    ({"roughness": "nan"}, "--roughness", "got nan"),
    ({"roughness": "inf"}, "--roughness", "got inf"),
    ({"roughness": "rough"}, "--roughness", "got 'rough'"),
    ({"seed": "-1"}, "--seed", "got -1"),
    ({"seed": str(MAX_SEED + 1)}, "--seed", f"got {MAX_SEED + 1}"),
    ({"wind": True, "quadrotors": "0"}, "--wind", "0 quadrotor(s)"),
    ({"wind": True, "bipeds": "1"}, "--wind", "1 biped(s)"),
]


@pytest.mark.parametrize(("flags", "flag", "shown"), BAD_FLAGS,
                         ids=[str(f) for f, _, _ in BAD_FLAGS])
def test_a_bad_option_is_one_error_naming_the_flag_and_value(flags, flag, shown):
    with pytest.raises(GenerateError) as err:
        options_from_flags(**flags)
    message = str(err.value)
    assert message.startswith(f"{flag}: expected ") and shown in message
    assert "\n" not in message


def test_a_map_without_room_for_the_keep_out_is_refused_naming_size():
    options = GenerateOptions(size_m=(10.0, 10.0), bipeds=5, quadrotors=4)
    with pytest.raises(GenerateError, match=r"^--size: .*min_start_distance_m = 8 m .*got 10x10$"):
        generate_scenario(options)


def test_the_largest_options_generate_and_load_quickly():
    import time

    t0 = time.perf_counter()
    sc = generated_scenario(GenerateOptions(size_m=(500.0, 500.0), bipeds=MAX_ROBOTS // 2,
                                            quadrotors=MAX_ROBOTS // 2, subjects=MAX_SUBJECTS,
                                            roughness=1.0, wind=True, seed=MAX_SEED))
    assert time.perf_counter() - t0 < 10.0
    assert len(sc.robots) == MAX_ROBOTS and len(sc.subjects) == MAX_SUBJECTS
    assert sc.terrain.n_random_hills == 1000 and sc.assignment.n_candidates == 2500


def test_options_from_a_suite_table():
    options = options_from_table({"size": "60x40", "bipeds": 3, "wind": True, "seed": 2})
    assert options == GenerateOptions(size_m=(60.0, 40.0), bipeds=3, wind=True, seed=2)
    assert options_from_table({"size": [60, 40]}) == GenerateOptions(size_m=(60.0, 40.0))
    for table, option in [({"bipeds": True}, "bipeds"), ({"bipeds": 2.0}, "bipeds"),
                          ({"size": 60}, "size_m"), ({"roughnes": 0.3}, "roughnes"),
                          ({"wind": "yes"}, "wind")]:
        with pytest.raises(GenerateError) as err:
            options_from_table(table)
        assert err.value.option == option
    with pytest.raises(GenerateError, match="did you mean 'roughness'"):
        options_from_table({"roughnes": 0.3})


# --- the command ------------------------------------------------------------------------------


def _sar_viz(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sar_viz", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


def test_the_command_writes_checks_and_refuses_to_overwrite(tmp_path):
    flags = ["--size", "30x25", "--bipeds", "3", "--quadrotors", "2", "--subjects", "3",
             "--roughness", "0.6", "--wind", "--seed", "9"]
    done = _sar_viz("generate", "--out", "gen.toml", *flags, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    written = (tmp_path / "gen.toml").read_text()
    assert written == generate_scenario(GenerateOptions(
        size_m=(30.0, 25.0), bipeds=3, quadrotors=2, subjects=3, roughness=0.6, wind=True,
        seed=9))  # another process, the same bytes
    assert "wrote gen.toml" in done.stdout
    assert cli.main(["check", str(tmp_path / "gen.toml")]) == 0

    again = _sar_viz("generate", "--out", "gen.toml", "--seed", "1", cwd=tmp_path)
    assert again.returncode == 1
    assert again.stderr.strip().splitlines() == [
        "error: --out gen.toml: the file exists (left as it was); pass --force to replace it"]
    assert (tmp_path / "gen.toml").read_text() == written

    bad = _sar_viz("generate", "--out", "bad.toml", "--bipeds", "30", cwd=tmp_path)
    assert bad.returncode == 1 and "Traceback" not in bad.stderr
    assert bad.stderr.strip().splitlines() == [
        "error: --bipeds: expected an integer in [0, 24], got 30"]
    assert not (tmp_path / "bad.toml").exists()


def test_force_replaces_a_file_but_never_a_link_or_a_folder(tmp_path, capsys):
    target = tmp_path / "mine.toml"
    target.write_text("# the user's own file\n")
    link = tmp_path / "link.toml"
    link.symlink_to(target)
    (tmp_path / "folder").mkdir()
    for out in (link, tmp_path / "folder"):
        assert cli.main(["generate", "--out", str(out), "--force"]) == 1
        assert "nothing was written" in capsys.readouterr().err
    assert target.read_text() == "# the user's own file\n"
    assert cli.main(["generate", "--out", str(target), "--force", "--seed", "2"]) == 0
    assert target.read_text() == generate_scenario(GenerateOptions(seed=2))
    assert cli.main(["generate", "--out", str(tmp_path / "new" / "sub" / "g.toml")]) == 0
    assert (tmp_path / "new" / "sub" / "g.toml").is_file()
