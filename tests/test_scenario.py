"""Scenario files: bundled ones load, round-trip, and every bad input is one clear ScenarioError."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import random
import textwrap
import time
import tomllib
import typing
from pathlib import Path
from typing import Any, Literal

import pytest

import sar_viz.config as config_module
import sar_viz.scenario as scenario_module
from sar_viz.config import (
    AssignmentConfig,
    BeliefPointConfig,
    KindWeights,
    MPCConfig,
    RobotConfig,
    Scenario,
    SubjectConfig,
    TaskConfig,
    rule_of,
)
from sar_viz.scenario import (
    ScenarioError,
    check_scenario,
    list_scenarios,
    load_scenario,
    scenario_dirs,
    scenario_from_dict,
    scenario_to_toml,
)

BUNDLED = ("paper_default", "windy", "rugged", "large_team", "tiny")
REPO_SCENARIOS = Path(__file__).resolve().parent.parent / "sar_viz" / "scenarios"


def toml_inline(value: Any) -> str:
    """Test-only TOML writer (inline tables), independent of scenario_to_toml."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_inline(v) for v in value) + "]"
    if isinstance(value, dict):
        items = (f"{json.dumps(k)} = {toml_inline(v)}" for k, v in value.items())
        return "{" + ", ".join(items) + "}"
    raise TypeError(value)


def dict_to_toml(data: dict[str, Any]) -> str:
    return "".join(f"{json.dumps(k)} = {toml_inline(v)}\n" for k, v in data.items())


def tiny_dict() -> dict[str, Any]:
    return tomllib.loads((REPO_SCENARIOS / "tiny.toml").read_text())


def write(tmp_path: Path, data: dict[str, Any], name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(dict_to_toml(data))
    return path


# --- bundled scenarios -------------------------------------------------------------------------


def test_bundled_scenarios_are_listed_with_descriptions():
    listed = dict(list_scenarios())
    assert set(BUNDLED) <= set(listed)
    assert all(listed[name].strip() for name in BUNDLED)
    assert any(Path(str(d)).resolve() == REPO_SCENARIOS for d in scenario_dirs())


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenario_loads_and_round_trips(name, tmp_path):
    text = (REPO_SCENARIOS / f"{name}.toml").read_text()
    assert text.startswith("#"), "each bundled file starts with a comment"
    assert "description" in tomllib.loads(text)
    s = load_scenario(name)
    assert s.name == name and s.source.endswith(f"sar_viz/scenarios/{name}.toml")
    out = tmp_path / "resolved.toml"
    out.write_text(scenario_to_toml(s))
    back = load_scenario(out)
    assert back.source == str(out)
    assert dataclasses.replace(back, source=s.source) == s
    # fully resolved: every section and field is written out
    written = tomllib.loads(out.read_text())
    for f in dataclasses.fields(Scenario):
        if f.name != "source":
            assert f.name in written, f.name
    assert set(written["mpc"]) == {f.name for f in dataclasses.fields(MPCConfig)}


def test_paper_default_matches_spec_table_one():
    """SPEC section 2 / the paper's Table I, typed in independently."""
    s = load_scenario("paper_default")
    assert s.map.size_m == (20.0, 20.0) and s.map.rescue_xy_m == (19.0, 19.0)
    assert (s.mpc.horizon, s.mpc.step_s) == (10, 0.4)
    assert (s.mpc.d_lower_m, s.mpc.d_upper_m, s.mpc.eps_m) == (0.9, 2.0, 0.2)
    a = s.assignment
    assert (a.alpha_b, a.n_candidates, a.n_ellipse_samples, a.alpha_t) == (3.0, 100, 15, 1.0)
    assert a.biped == KindWeights(w_b=3.0, w_t=1.0, w_d=1.0)
    assert a.quadrotor == KindWeights(w_b=3.0, w_t=0.0, w_d=0.5)
    assert (s.quadrotor.v_max_mps, s.biped.v_max_mps) == (1.5, 0.4)
    assert s.mission.mapping_orbit_radius_m == 3.0
    assert [r.kind for r in s.robots].count("biped") == 2
    assert [r.kind for r in s.robots].count("quadrotor") == 2
    assert [x.id for x in s.subjects] == ["S1", "S2"]
    assert s.belief.points == () and s.belief.n_random_points == 4
    assert s.belief.confidence_range_m == (1.0, 3.0)
    assert s.terrain_gp.n_initial_samples == 40
    assert s.formulas["S1"] == (
        "F(found & ((!wind & X rescued_quad) | (wind & !untraversable & X rescued_biped)))"
    )
    assert s.formulas["S2"] == "F(found & !untraversable & X rescued_biped)"
    tasks = {t.name: (t.n_min, t.n_max, t.robots) for t in s.tasks}
    assert tasks == {
        "SEARCH": (1, None, ("biped", "quadrotor")),
        "RESCUE_QUAD": (1, 1, ("quadrotor",)),
        "RESCUE_BIPED": (2, 2, ("biped",)),
        "MAPPING": (1, 1, ("quadrotor",)),
    }
    assert s.observation_tasks == {
        "found": ("SEARCH",),
        "rescued_quad": ("RESCUE_QUAD",),
        "rescued_biped": ("RESCUE_BIPED", "MAPPING"),
    }


def test_large_team_and_tiny_shapes():
    big = load_scenario("large_team")
    assert big.map.size_m == (40.0, 40.0) and len(big.subjects) == 3
    assert len(big.robots_of("biped")) == 3 and len(big.robots_of("quadrotor")) == 3
    tiny = load_scenario("tiny")
    assert tiny.map.size_m == (10.0, 10.0) and tiny.assignment.n_candidates == 36
    assert all(x.position_m is not None for x in tiny.subjects)


# --- loading rules -----------------------------------------------------------------------------


def test_a_file_only_overrides_and_ints_are_floats(tmp_path):
    data = tiny_dict()
    minimal = {k: data[k] for k in ("robots", "subjects", "belief")}
    minimal["map"] = {"size_m": [10, 10], "rescue_xy_m": [9, 9]}
    minimal["assignment"] = {"biped": {"w_t": 0}}
    s = load_scenario(write(tmp_path, minimal, "minimal.toml"))
    assert s.name == "minimal" and s.description == ""
    assert (
        s.mpc == MPCConfig()
        and s.tasks == Scenario(name="x", description="", robots=(), subjects=()).tasks
    )
    assert s.map.size_m == (10.0, 10.0) and all(type(v) is float for v in s.map.size_m)
    # a nested table overrides field by field
    assert s.assignment.biped == KindWeights(w_b=3.0, w_t=0.0, w_d=1.0)
    assert s.assignment.quadrotor == AssignmentConfig().quadrotor
    assert s.robots[0] == RobotConfig("biped_0", "biped", (1.0, 1.0, 0.0))


def test_the_documented_example_loads(tmp_path):
    """The format example in the module docstring (copied into docs/scenarios.md) is valid."""
    block = scenario_module.__doc__.split("::\n\n", 1)[1].split("\nOther tables", 1)[0]
    path = tmp_path / "example.toml"
    path.write_text(textwrap.dedent(block))
    s = load_scenario(path)
    assert s.name == "example" and len(s.robots) == 3 and s.subjects[0].position_m == (12.0, 6.0)
    assert s.environment.wind_zones[0].radius_m == 2.5 and len(s.terrain.ridges) == 1


def test_load_by_name_path_and_str_agree():
    by_name = load_scenario("tiny")
    assert load_scenario(REPO_SCENARIOS / "tiny.toml") == dataclasses.replace(
        by_name, source=str(REPO_SCENARIOS / "tiny.toml")
    )
    assert load_scenario(str(REPO_SCENARIOS / "tiny.toml")).name == "tiny"


def test_unknown_names_and_missing_files():
    with pytest.raises(
        ScenarioError,
        match=r"paper_defualt: no such scenario; did you mean "
        r"'paper_default'\?",
    ):
        load_scenario("paper_defualt")
    with pytest.raises(ScenarioError, match="nowhere/x.toml: no such scenario file"):
        load_scenario("nowhere/x.toml")


def test_round_trip_of_optional_values_and_odd_strings(tmp_path):
    base = load_scenario("tiny")
    s = dataclasses.replace(
        base,
        name='odd "name"',
        description='quotes " \\ backslash, tab\t, newline\n, unicode \u00e9\u2192, del \x7f',
        subjects=(SubjectConfig("S1", "S1", None, 1), SubjectConfig("S2", "S2", (7.0, 9.2))),
        tasks=base.tasks + (TaskConfig("EXTRA", "search", 0, None, ("biped",)),),
        formulas={**base.formulas, "with space": "F found"},
        belief=dataclasses.replace(
            base.belief, points=base.belief.points + (BeliefPointConfig((9.2, 9.0), 2.5),)
        ),
    )
    check_scenario(s)
    path = tmp_path / "odd.toml"
    path.write_text(scenario_to_toml(s), encoding="utf-8")
    back = load_scenario(path)
    assert dataclasses.replace(back, source=s.source) == s


def test_check_scenario_catches_programmatic_edits():
    s = load_scenario("tiny")
    bad = dataclasses.replace(s, mpc=dataclasses.replace(s.mpc, horizon=0))
    with pytest.raises(ScenarioError, match=r"tiny.toml: mpc.horizon: expected a positive integer"):
        check_scenario(bad)


# --- errors ------------------------------------------------------------------------------------


def _set(path: str, value: Any):
    """A mutation that sets a dotted path (with [i] indices) in the parsed tiny scenario."""

    def mutate(d: dict[str, Any]) -> None:
        parts = path.replace("[", ".").replace("]", "").split(".")
        node: Any = d
        for p in parts[:-1]:
            node = node[int(p)] if p.isdigit() else node.setdefault(p, {})
        last = parts[-1]
        if last.isdigit():
            node[int(last)] = value
        elif value is _DELETE:
            del node[last]
        else:
            node[last] = value

    return mutate


_DELETE = object()


def _without_biped_1(d):
    d["robots"] = [r for r in d["robots"] if r["id"] != "biped_1"]


def _one_task_unknown_kind(d):
    d["tasks"] = [{"name": "A", "behaviour": "search", "n_min": 1, "robots": ["biped", "tank"]}]


ERROR_CASES = [
    # (mutation, key path in the message, offending value in the message)
    (_set("mpcc", {}), "mpcc", "did you mean 'mpc'"),
    (_set("mpc.horizn", 3), "mpc.horizn", "did you mean 'horizon'"),
    (_set("robots[0].strat", [1, 1, 0]), "robots[0].strat", "did you mean 'start'"),
    (_set("source", "x"), "source", "unknown key"),
    (_set("mpc.horizon", "ten"), "mpc.horizon", "got 'ten'"),
    (_set("mpc.horizon", True), "mpc.horizon", "got true"),
    (_set("mpc.horizon", 2.5), "mpc.horizon", "got 2.5"),
    (_set("mpc.slope_cost", 1), "mpc.slope_cost", "expected true or false, got 1"),
    (_set("biped.v_max_mps", math.nan), "biped.v_max_mps", "got nan"),
    (_set("terrain.base_m", -math.inf), "terrain.base_m", "got -inf"),
    (_set("terrain.tilt", [0.0, math.inf]), "terrain.tilt[1]", "got inf"),
    (_set("mpc", 3), "mpc", "expected a table (MPCConfig), got 3"),
    (_set("map.size_m", [0, 10]), "map.size_m", "got [0.0, 10.0]"),
    (_set("map.size_m", [10, 10, 10]), "map.size_m", "[10, 10, 10]"),
    (_set("robots[1].start", [1, 2]), "robots[1].start", "got [1, 2]"),
    (_set("sensing.quad_terrain_samples", 0), "sensing.quad_terrain_samples", "got 0"),
    (_set("sensing.biped_detect_radius_m", -1.0), "sensing.biped_detect_radius_m", "got -1.0"),
    (
        _set("environment", {"wind_zones": [{"center_m": [5, 5], "radius_m": 0}]}),
        "environment.wind_zones[0].radius_m",
        "got 0.0",
    ),
    (
        _set("environment", {"wind_zones": [{"center_m": [5, 15], "radius_m": 1}]}),
        "environment.wind_zones[0].center_m",
        "got [5.0, 15.0]",
    ),
    (_set("terrain.hills[0].width_m", -2), "terrain.hills[0].width_m", "got -2.0"),
    (_set("terrain.hill_height_m", [1.0, -1.0]), "terrain.hill_height_m", "got [1.0, -1.0]"),
    (_set("terrain.hill_width_m", [-1.0, 1.0]), "terrain.hill_width_m", "got [-1.0, 1.0]"),
    (_set("biped.v_min_mps", 0.5), "biped.v_min_mps", "got 0.5"),
    (_set("mpc.d_upper_m", 0.5), "mpc.d_lower_m", "got 0.9"),
    (_set("robots[2].start", [12, 1, 0]), "robots[2].start", "got [12.0, 1.0, 0.0]"),
    (_set("robots[1].start", [1.0, 1.3, 0.0]), "robots[1].start", "got [1.0, 1.3, 0.0]"),
    (_set("subjects[0].position_m", [-1, 3]), "subjects[0].position_m", "got [-1.0, 3.0]"),
    (_set("belief.points[1].position_m", [3, 11]), "belief.points[1].position_m", "[3.0, 11.0]"),
    (_set("belief.points[0].confidence_m", 0), "belief.points[0].confidence_m", "got 0.0"),
    (_set("map.rescue_xy_m", [11, 9]), "map.rescue_xy_m", "got [11.0, 9.0]"),
    (_set("robots[1].id", "biped_0"), "robots[1].id", "got 'biped_0' (also robots[0].id)"),
    (_set("subjects[1].id", "S1"), "subjects[1].id", "got 'S1'"),
    (_set("robots", _DELETE), "robots", "got none"),
    (_set("robots", []), "robots", "got none"),
    (_set("subjects", _DELETE), "subjects", "got none"),
    (_set("robots[0].kind", _DELETE), "robots[0].kind", "missing required key"),
    (_set("robots[0].kind", "tank"), "robots[0].kind", "got 'tank'"),
    (_set("robots[0].kind", "bipd"), "robots[0].kind", "did you mean 'biped'"),
    (_set("subjects[1].formula", "S9"), "subjects[1].formula", "got 'S9'"),
    (_set("formulas", {"S1": "F(found & windy)", "S2": "F found"}), "formulas.S1", "'windy'"),
    (_set("formulas", {"S1": "  ", "S2": "F found"}), "formulas.S1", "empty string"),
    (_set("subjects[0].near_belief", 5), "subjects[0].near_belief", "got 5"),
    (_set("subjects[0].near_belief", -1), "subjects[0].near_belief", "got -1"),
    (_one_task_unknown_kind, "tasks[0].robots[1]", "got 'tank'"),
    (
        _set(
            "observation_tasks",
            {
                "found": ["SEARCH"],
                "rescued_quad": ["RESCUE_QUADD"],
                "rescued_biped": ["RESCUE_BIPED"],
            },
        ),
        "observation_tasks.rescued_quad[0]",
        "got 'RESCUE_QUADD'",
    ),
    (_set("observation_tasks", {"fond": ["SEARCH"]}), "observation_tasks.fond", "got 'fond'"),
    (
        _set("observation_tasks", {"found": ["SEARCH"]}),
        "observation_tasks.rescued_quad",
        "got nothing",
    ),
    (_without_biped_1, "tasks[2].n_min", "the team has 1 robot(s) of kind biped"),
    (
        _set(
            "tasks",
            [
                {
                    "name": "SEARCH",
                    "behaviour": "search",
                    "n_min": 2,
                    "n_max": 1,
                    "robots": ["biped"],
                }
            ],
        ),
        "tasks[0].n_max",
        "got 1",
    ),
    (
        _set("tasks", [{"name": "SEARCH", "behaviour": "hunt", "n_min": 1, "robots": ["biped"]}]),
        "tasks[0].behaviour",
        "got 'hunt'",
    ),
    (_set("seed", -1), "seed", "got -1"),
    (_set("terrain.seed", -5), "terrain.seed", "got -5"),
    (_set("quadrotor.tilt_max_rad", 2.0), "quadrotor.tilt_max_rad", "got 2.0"),
]


@pytest.mark.parametrize(("mutate", "key", "value"), ERROR_CASES, ids=[c[1] for c in ERROR_CASES])
def test_bad_values_name_file_key_and_value(tmp_path, mutate, key, value):
    data = tiny_dict()
    mutate(data)
    path = write(tmp_path, data)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}: "), message
    assert value in message, message
    assert info.value.key == key and info.value.source == str(path)


def test_message_format_matches_the_documented_example(tmp_path):
    data = tiny_dict()
    data["mpc"] = {"horizon": -3}
    path = write(tmp_path, data, "x.toml")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: mpc.horizon: expected a positive integer, got -3"


def test_team_check_only_for_tasks_the_formulas_reach(tmp_path):
    """One biped is fine when no subject's formula can call for the two-biped rescue."""
    data = tiny_dict()
    _without_biped_1(data)
    data["formulas"] = {"S1": "F(found & X rescued_quad)", "S2": "F(found & X rescued_quad)"}
    assert len(load_scenario(write(tmp_path, data)).robots_of("biped")) == 1


def test_toml_syntax_error_names_file_and_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('description = "x"\n[mpc\nhorizon = 3\n')
    with pytest.raises(ScenarioError, match=r"broken.toml: TOML syntax error: .*line 2"):
        load_scenario(path)


# --- fuzz: only ScenarioError or success -------------------------------------------------------

_JUNK = [
    "abc",
    "",
    -1,
    0,
    -2.5,
    1e9,
    math.nan,
    math.inf,
    True,
    [],
    {},
    [1, 2, 3],
    ["x"],
    {"w_b": 1},
    [{"a": 1}],
    10**30,
]


def _leaves(node: Any, path: tuple = ()) -> list[tuple]:
    out = [path] if path else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _leaves(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _leaves(v, path + (i,))
    return out


def _mutate(data: dict[str, Any], rng: random.Random) -> str:
    path = rng.choice(_leaves(data))
    parent: Any = data
    for p in path[:-1]:
        parent = parent[p]
    op = rng.random()
    if op < 0.15 and isinstance(parent, dict):
        del parent[path[-1]]
        return f"del {path}"
    if op < 0.25 and isinstance(parent, dict):
        parent[path[-1] + "x"] = 1
        return f"add {path}x"
    value = copy.deepcopy(rng.choice(_JUNK))
    if isinstance(parent[path[-1]], int | float) and not isinstance(parent[path[-1]], bool):
        if rng.random() < 0.3:
            value = -parent[path[-1]]
    parent[path[-1]] = value
    return f"{path} = {value!r}"


def test_fuzzed_files_give_only_scenario_errors(tmp_path):
    rng = random.Random(1234)
    base = tomllib.loads((REPO_SCENARIOS / "paper_default.toml").read_text())
    base["belief"]["points"] = [{"position_m": [12, 12], "confidence_m": 1}]
    base["environment"] = {"wind_zones": [{"center_m": [9.0, 9.0], "radius_m": 2.0}]}
    base["subjects"][1]["position_m"] = [10.0, 10.0]
    base["subjects"][1]["near_belief"] = 0
    outcomes = {"ok": 0, "error": 0}
    for case in range(200):
        data = copy.deepcopy(base)
        what = [_mutate(data, rng) for _ in range(rng.choice((1, 1, 2)))]
        try:
            scenario_from_dict(data, source="fuzz.toml")
            outcomes["ok"] += 1
        except ScenarioError as exc:
            assert str(exc).startswith("fuzz.toml: "), (case, what, exc)
            outcomes["error"] += 1
        except Exception as exc:  # pragma: no cover - the failure message is the point
            pytest.fail(f"case {case} {what}: {type(exc).__name__}: {exc}")
    assert outcomes["error"] > 100 and outcomes["ok"] > 5, outcomes
    # and through files: random character deletions hit the TOML syntax path
    text = (REPO_SCENARIOS / "tiny.toml").read_text()
    for case in range(20):
        i = rng.randrange(len(text))
        path = tmp_path / f"cut{case}.toml"
        path.write_text(text[:i] + text[i + 1 + rng.randrange(5) :])
        try:
            load_scenario(path)
        except ScenarioError as exc:
            assert str(exc).startswith(str(path)), exc


# --- rules beside the fields -----------------------------------------------------------------


def _config_dataclasses() -> list[type]:
    return [
        obj
        for obj in vars(config_module).values()
        if isinstance(obj, type)
        and dataclasses.is_dataclass(obj)
        and obj.__module__ == config_module.__name__
        and obj is not config_module.Rule
    ]


# Fields no rule can apply to: the loader sets `source`.
_NO_RULE = {("Scenario", "source")}


def _needs_rule(hint: Any) -> bool:
    """Everything but switches, choices among fixed words and nested tables has a rule."""
    optional, inner = scenario_module._is_optional(hint)
    hint = inner if optional else hint
    return not (hint is bool or typing.get_origin(hint) is Literal
                or dataclasses.is_dataclass(hint))


def test_every_field_that_can_be_wrong_has_a_rule_beside_it():
    """A new numeric (or text, or array) field in config.py without a rule fails here."""
    classes = _config_dataclasses()
    assert {"Scenario", "MPCConfig", "HillConfig", "KindWeights"} <= {c.__name__ for c in classes}
    missing, checked = [], 0
    for cls in classes:
        hints = typing.get_type_hints(cls, vars(config_module))
        for f in dataclasses.fields(cls):
            if (cls.__name__, f.name) in _NO_RULE or not _needs_rule(hints[f.name]):
                continue
            rule = rule_of(f)
            if rule is None:
                missing.append(f"{cls.__name__}.{f.name}")
                continue
            checked += 1
            default = (f.default if f.default is not dataclasses.MISSING
                       else f.default_factory() if f.default_factory is not dataclasses.MISSING
                       else None)
            if default is not None:  # every default obeys its own rule
                assert rule.problem(default) is None, (cls.__name__, f.name, default)
    assert not missing, f"fields without a rule: {missing}"
    assert checked > 100


def test_numeric_fields_all_have_range_rules():
    """Every int / float / array-of-numbers field has both a lower and an upper bound."""
    numeric = (int, float)
    for cls in _config_dataclasses():
        hints = typing.get_type_hints(cls, vars(config_module))
        for f in dataclasses.fields(cls):
            _, hint = scenario_module._is_optional(hints[f.name])
            args = typing.get_args(hint)
            is_numbers = hint in numeric or (
                typing.get_origin(hint) is tuple and args and all(a in numeric for a in args)
            )
            if is_numbers:
                rule = rule_of(f)
                assert rule is not None and rule.low is not None and rule.high is not None, (
                    f"{cls.__name__}.{f.name} has no bounded range rule"
                )
                assert math.isfinite(rule.low) and math.isfinite(rule.high)


def test_the_rule_is_read_from_the_field():
    """The loader applies whatever the field declares (not a table of its own)."""
    f = {x.name: x for x in dataclasses.fields(MPCConfig)}["horizon"]
    rule = rule_of(f)
    assert rule is not None and (rule.low, rule.high) == (1, config_module.MAX_HORIZON)
    assert rule.problem(config_module.MAX_HORIZON) is None
    assert rule.problem(config_module.MAX_HORIZON + 1) == (
        f"a positive integer <= {config_module.MAX_HORIZON}"
    )
    assert not hasattr(scenario_module, "_RULES")


# --- upper bounds on costly values, lower bounds against nonsense -----------------------


def _team_area(size_m: tuple[float, float], n_bipeds: int, n_quads: int, n_subjects: int,
               **sections: dict[str, Any]) -> dict[str, Any]:
    """A large-area scenario dict (independent of sar_viz.benchmarks.bounds): robots on a
    1.5 m grid in the start corner, subjects near random belief points."""
    data = tomllib.loads((REPO_SCENARIOS / "paper_default.toml").read_text())
    w, h = size_m
    data["map"] = {"size_m": [w, h], "rescue_xy_m": [w - 1, h - 1]}
    per_row = 6
    data["robots"] = [
        {"id": f"r{i}", "kind": "biped" if i < n_bipeds else "quadrotor",
         "start": [1.0 + 1.5 * (i % per_row), 1.0 + 1.5 * (i // per_row), 0.0]}
        for i in range(n_bipeds + n_quads)
    ]
    data["subjects"] = [{"id": f"S{i}", "formula": ("S1", "S2")[i % 2], "near_belief": i}
                        for i in range(n_subjects)]
    data["belief"] = {"n_random_points": max(4, n_subjects)}
    data["terrain"] = {"n_random_hills": int(w * h / 80), "n_random_ridges": int(w * h / 1600)}
    for section, values in sections.items():
        data.setdefault(section, {}).update(values)
    return data


ADMITTED = {
    "large_area": _team_area((100.0, 100.0), 6, 6, 6, assignment={"n_candidates": 2500},
                             terrain_gp={"n_initial_samples": 1000}, mission={"max_steps": 5000}),
    "120x80": _team_area((120.0, 80.0), 6, 6, 6, assignment={"n_candidates": 2400}),
    "200x200_24_robots": _team_area((200.0, 200.0), 12, 12, 12,
                                    assignment={"n_candidates": 2500},
                                    terrain_gp={"n_initial_samples": 1000},
                                    mission={"max_steps": 5000}),
}


@pytest.mark.parametrize("name", ADMITTED)
def test_bounds_admit_the_planned_large_scenarios(name):
    s = scenario_from_dict(copy.deepcopy(ADMITTED[name]), source=f"{name}.toml")
    assert s.map.size_m[0] >= 100 and len(s.robots) >= 12


def _robots(n: int) -> list[dict[str, Any]]:
    return [{"id": f"r{i}", "kind": "quadrotor", "start": [0.5 + (i % 19), 0.5 + i // 19, 0.0]}
            for i in range(n)]


def _nested_f(n: int) -> str:
    return "F(" * n + "found" + ")" * n


# (mutation of paper_default, key in the message, text the message must contain)
BOUND_CASES = [
    (_set("quadrotor.plant_substeps", 10**7), "quadrotor.plant_substeps", "got 10000000"),
    (_set("quadrotor.plant_substeps", 1e7), "quadrotor.plant_substeps", "got 10000000.0"),
    (_set("mpc.horizon", 100000), "mpc.horizon", "got 100000"),
    (_set("assignment.n_candidates", 10**8), "assignment.n_candidates", "got 100000000"),
    (_set("terrain_gp.display_grid", 100000), "terrain_gp.display_grid", "got 100000"),
    (_set("terrain_gp.slope_grid", 10**18), "terrain_gp.slope_grid", "in [2, 201]"),
    (_set("robots", _robots(200)), "robots", "at most 24 robots, got 200"),
    (_set("terrain.n_random_hills", 10**18), "terrain.n_random_hills", "<= 1000"),
    (_set("belief.samples_per_point", 10**18), "belief.samples_per_point", "<= 100"),
    (_set("mission.max_steps", 10**9), "mission.max_steps", "<= 20000"),
    (_set("map.size_m", [1e308, 1e308]), "map.size_m", "got [1e+308, 1e+308]"),
    (_set("terrain_gp.lengthscale_m", 1e-300), "terrain_gp.lengthscale_m", "got 1e-300"),
    (_set("belief.lengthscale_m", 0.05), "belief.lengthscale_m", "0.25 x belief.cell_m"),
    (_set("environment.wind_zones", [{"center_m": [5, 5], "radius_m": 1e308}]),
     "environment.wind_zones[0].radius_m", "got 1e+308"),
    (_set("environment.wind_zones", [{"center_m": [5, 5], "radius_m": 100}]),
     "environment.wind_zones[0].radius_m", "map's diagonal (28.28 m), got 100"),
    (_set("quadrotor.plant_substeps", 1), "quadrotor.plant_substeps", "RK4 stability"),
    (_set("formulas.S1", "F(found &"), "formulas.S1", "ends where an operand is expected"),
    (_set("formulas.S1", "G(found)"), "formulas.S1", "'G' (always) is not co-safe"),
    (_set("formulas.S1", "!F found"), "formulas.S1", "negated 'F'"),
    (_set("formulas.S1", "!X(found)"), "formulas.S1", "negated 'X'"),
    (_set("formulas.S2", _nested_f(5000)), "formulas.S2", "at most 1000 characters"),
    (_set("formulas.S2", _nested_f(100)), "formulas.S2", "nested deeper than 64 levels"),
    (_set("formulas.S2", " & ".join(f"F({a} & X X X {b})" for a in ("found", "wind",
     "rescued_quad", "rescued_biped", "untraversable") for b in ("found", "wind"))),
     "formulas.S2", "too complex"),
    (_set("formulas.unused", "found U"), "formulas.unused", "operand"),
    (_set("mpc.horizon", [[[[[[[[[[1]]]]]]]]]]), "mpc.horizon[0][0][0][0][0][0][0]",
     "nested arrays"),
    (_set("description", "x" * 1000), "description", "at most 300 characters"),
]


@pytest.mark.parametrize(("mutate", "key", "text"), BOUND_CASES,
                         ids=[f"{i}-{c[1]}" for i, c in enumerate(BOUND_CASES)])
def test_costly_and_degenerate_values_are_refused_with_one_clear_error(tmp_path, mutate, key,
                                                                      text):
    data = tomllib.loads((REPO_SCENARIOS / "paper_default.toml").read_text())
    mutate(data)
    path = write(tmp_path, data)
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert time.perf_counter() - t0 < 30, "check must not hang"
    message = str(info.value)
    assert info.value.key == key, message
    assert message.startswith(f"{path}: {key}: expected "), message
    assert text in message and "\n" not in message, message


def test_deeply_nested_toml_is_one_clean_error(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == (
        f"{path}: line 1: expected arrays and inline tables nested at most "
        f"{scenario_module.MAX_TEXT_NESTING} deep, got more"
    )
    tables = tmp_path / "tables.toml"
    tables.write_text("x = " + "{a = " * 3000 + "1" + "}" * 3000 + "\n")
    with pytest.raises(ScenarioError, match="tables.toml: line 1: expected arrays and inline "
                                            "tables nested at most 16 deep"):
        load_scenario(tables)


# --- the text, bounded before tomllib parses it --------------------------------------------------

_PARTS = 20_000  # tomllib alone: ~10 s and 1.5 GB for one such key (quadratic in the parts)
_BOMB = ".".join(["a"] * _PARTS)
_FILLER = 'description = "two lines before"\n# a comment with "quotes" and [brackets]\n'
_STRINGS = ('a = """ends "" here\\""" [x]\n"""\n'  # a multi-line string holding quotes
            "b = ''''x'''''\n"  # a literal one ending in quotes
            "c = 'lit\\'\n")  # no escapes in literal strings

# (name, text, the message after "<file>: ")
TEXT_BOMBS = [
    ("dotted_key", _FILLER + _BOMB + " = 1\n",
     f"line 3: expected a key of at most 4 dotted parts, got {_PARTS}"),
    ("header", _FILLER + f"[{_BOMB}]\n",
     f"line 3: expected a key of at most 4 dotted parts, got {_PARTS}"),
    ("array_of_tables", f"[[{_BOMB}]]\n",
     f"line 1: expected a key of at most 4 dotted parts, got {_PARTS}"),
    ("inline_table", f"x = [1, {{b = 2}}, {{c = 3, {_BOMB} = 1}}]\n",
     f"line 1: expected a key of at most 4 dotted parts, got {_PARTS}"),
    ("quoted_parts", ".".join(['"a.b"', "'c'"] * 5000) + " = 1\n",
     "line 1: expected a key of at most 4 dotted parts, got 10000"),
    ("after_strings", _STRINGS + _BOMB + " = 1\n",
     f"line 5: expected a key of at most 4 dotted parts, got {_PARTS}"),
    ("after_array", "a = [\n  1, # [\n  [2, 3],\n]\n" + _BOMB + " = 1\n",
     f"line 5: expected a key of at most 4 dotted parts, got {_PARTS}"),
    ("five_parts", "a.b.c.d.e = 1\n", "line 1: expected a key of at most 4 dotted parts, got 5"),
    ("arrays", "x = " + "[" * 17 + "]" * 17 + "\n",
     "line 1: expected arrays and inline tables nested at most 16 deep, got more"),
    ("entries", "".join(f"k{i} = {i}\n" for i in range(20_001)),
     "line 20001: expected at most 20000 keys, table headers and array items in all, got more"),
    ("items", "x = [" + "0, " * 20_001 + "]\n",
     "line 1: expected at most 20000 keys, table headers and array items in all, got more"),
    ("long_line", _FILLER + 'x = "' + "a" * 100_000 + '"\n',
     "line 3: expected a line of at most 100000 characters, got 100006"),
]


@pytest.mark.parametrize(("name", "text", "message"), TEXT_BOMBS, ids=[b[0] for b in TEXT_BOMBS])
def test_text_beyond_the_bounds_is_one_line_naming_the_line_at_once(tmp_path, name, text,
                                                                   message):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    t0 = time.process_time()
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert time.process_time() - t0 < 1.0, "checked in linear time, before tomllib"
    assert str(info.value) == f"{path}: {message}"


# Valid TOML that a scan which misread strings, comments or keys would refuse or misparse
# (LQ and DQ stand for three single and three double quotes).
TRICKY_TOML = "\ufeff" + r"""# a comment with a.b.c.d.e = 1 and "a quote
"a.b.c.d.e.f" = 1
'x.y.z.w.v' = "a.b.c.d.e = 1 [ { # "
s1 = "esc \" quote \\" # trailing [
s2 = 'lit \'
s3 = DQ
multi "" line \DQ still in
[not.a.header.at.all]
DQ
s4 = LQlit ''a.b.c.d.e = 1'' LQ''
s5 = DQends with quotesDQ""
a.b."c.d".e = 1
empty = {}
inline = { k = 1, n.m = { o = [1, {p = 2}] }, q = "}" }
arr = [ # a comment ] {
  1.5, 2e3,
  [ "]" , '[' ],
  {x = 1},
]
date = 1979-05-27T07:32:00Z
[ t . "u" ]  # a header with spaces
v = 1
[[aot.x]]
[[aot.x]]
w = [[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]
""".replace("LQ", "'" * 3).replace("DQ", '"' * 3)


def test_text_within_the_bounds_parses_exactly_as_tomllib_does():
    from sar_viz.toml_text import parse_toml

    texts = [TRICKY_TOML, TRICKY_TOML.replace("\n", "\r\n")]
    texts += [p.read_text() for p in sorted(REPO_SCENARIOS.glob("*.toml"))]
    for text in texts:
        assert parse_toml(text, scenario_module.TEXT_LIMITS) == tomllib.loads(
            text.removeprefix("\ufeff"))


def test_the_largest_scenario_the_bounds_admit_is_within_the_text_bounds(tmp_path):
    base = load_scenario("large_area")
    hills = tuple(config_module.HillConfig((1.0 + i % 90, 1.0 + i // 90), 0.5, 1.5)
                  for i in range(config_module.MAX_HILLS))
    ridges = tuple(config_module.RidgeConfig((1.0, 1.0 + i / 10), (20.0, 2.0 + i / 10), 0.3, 1.0)
                   for i in range(config_module.MAX_RIDGES))
    zones = tuple(config_module.WindZoneConfig((5.0 + i, 5.0), 1.0)
                  for i in range(config_module.MAX_WIND_ZONES))
    big = dataclasses.replace(
        base, terrain=dataclasses.replace(base.terrain, hills=hills, ridges=ridges),
        environment=dataclasses.replace(base.environment, wind_zones=zones))
    path = tmp_path / "big.toml"
    path.write_text(scenario_to_toml(big))
    assert load_scenario(path) == dataclasses.replace(big, source=str(path))


def _random_key(rng: random.Random, parts: int) -> str:
    words = ["a", "b_1", "-c", '"d.e"', "'f g'", '"h\\"i"', "3"]
    return rng.choice([".", " . "]).join(rng.choice(words) for _ in range(parts))


def _random_value(rng: random.Random, depth: int) -> str:
    pick = rng.randrange(6 if depth < 3 else 3)
    if pick == 0:
        return rng.choice(["1", "-2.5e3", "true", "1979-05-27", "0x1F", "inf"])
    if pick == 1:
        return rng.choice(['"x.y.z.w.v = 1"', "'[{'", '"#"', '"\\""', "'''a\nb'''",
                           '"""c"\n"""'])
    if pick == 2:
        return "{}"
    items = [_random_value(rng, depth + 1) for _ in range(rng.randrange(4))]
    if pick == 3:
        return "[" + rng.choice([", ", ",\n  "]).join(items) + "]"
    if pick == 4:
        return "[" + ", ".join(items) + (", " if items else "") + "]"
    keys = [f"k{i}" for i in range(len(items))]
    return "{" + ", ".join(f"{k} = {v}" for k, v in zip(keys, items, strict=True)) + "}"


def test_random_documents_are_refused_exactly_when_a_key_has_too_many_parts():
    """Generated TOML, keys of 1 to 6 parts (quoted ones holding dots) in every place a key
    stands: refused iff one has more than MAX_KEY_PARTS, else parsed as tomllib does."""
    from sar_viz.toml_text import TomlTextError, parse_toml

    rng = random.Random(4)
    compared = {"refused": 0, "parsed": 0}
    for _ in range(400):
        lines, most = [], 0
        for i in range(rng.randrange(1, 6)):
            parts = rng.randrange(1, 7)
            where = rng.randrange(3)
            if where == 0:  # a header: its own parts and the table's name
                lines.append(f"[{_random_key(rng, parts)}.t{i}]")
                lines.append(f"v = {_random_value(rng, 0)}")
                parts += 1
            elif where == 1:
                lines.append(f"x{i}.{_random_key(rng, parts - 1)} = {_random_value(rng, 0)}"
                             if parts > 1 else f"x{i} = {_random_value(rng, 0)}")
            else:  # in an inline table
                lines.append(f"y{i} = {{ {_random_key(rng, parts)} = {_random_value(rng, 0)} }}")
            most = max(most, parts)
        text = "\n".join(lines) + "\n"
        try:
            reference = tomllib.loads(text)
        except tomllib.TOMLDecodeError:
            continue  # the generator's keys may clash; only valid documents are compared
        try:
            parsed = parse_toml(text, scenario_module.TEXT_LIMITS)
        except TomlTextError as exc:
            assert most > scenario_module.MAX_KEY_PARTS, (text, exc)
            assert "dotted parts" in str(exc)
            compared["refused"] += 1
        else:
            assert most <= scenario_module.MAX_KEY_PARTS, text
            assert parsed == reference
            compared["parsed"] += 1
    assert min(compared.values()) > 50, compared


def test_a_leading_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_text("\ufeff" + (REPO_SCENARIOS / "tiny.toml").read_text(), encoding="utf-8")
    assert load_scenario(path) == dataclasses.replace(load_scenario("tiny"), source=str(path),
                                                      name="bom")


def test_a_huge_file_is_refused_before_reading(tmp_path):
    path = tmp_path / "huge.toml"
    path.write_text("# " + "x" * (scenario_module.MAX_FILE_BYTES + 10) + "\n")
    with pytest.raises(ScenarioError, match=r"huge.toml: expected a file of at most \d+ bytes"):
        load_scenario(path)


# --- fuzz: what loads also builds and steps ---------------------------------------------------

FUZZ_VALUES = (0, -1, 1e308, 1e-300, 10**18)


def _fuzz_base() -> dict[str, Any]:
    """The fully resolved paper_default (every key present) plus the optional tables, so every
    numeric key of every section is perturbed."""
    data = tomllib.loads(scenario_to_toml(load_scenario("paper_default")))
    data["environment"]["wind_zones"] = [{"center_m": [12.0, 6.0], "radius_m": 2.5}]
    data["subjects"][1]["position_m"] = [10.0, 10.0]
    data["belief"]["points"] = [{"position_m": [12.0, 6.5], "confidence_m": 1.5},
                                {"position_m": [5.0, 15.0], "confidence_m": 2.0}]
    return data


def _leaf(data: Any, path: tuple) -> Any:
    for p in path:
        data = data[p]
    return data


def _numeric_leaves(node: Any, path: tuple = ()) -> list[tuple]:
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in _numeric_leaves(v, path + (k,))]
    if isinstance(node, list):
        return [p for i, v in enumerate(node) for p in _numeric_leaves(v, path + (i,))]
    return [path] if isinstance(node, int | float) and not isinstance(node, bool) else []


def _rule_at(scenario: Scenario, path: tuple) -> config_module.Rule | None:
    """The rule of the config field a TOML leaf path ends in (`robots.0.start.2` -> start)."""
    obj: Any = scenario
    rule = None
    for p in path:
        if isinstance(p, int):
            if isinstance(obj, tuple) and dataclasses.is_dataclass(obj[p]):
                obj = obj[p]
                continue
            return rule  # an element of an array of numbers: the array's rule
        fields = {f.name: f for f in dataclasses.fields(obj)}
        rule, obj = rule_of(fields[p]), getattr(obj, p)
    return rule


def fuzz_cases() -> list[tuple[str, Any, dict[str, Any]]]:
    """(key, value, scenario dict): every numeric key of `_fuzz_base` set to each FUZZ_VALUE
    and to the two ends of its rule's range (the bounds must admit values that run)."""
    base = _fuzz_base()
    scenario = scenario_from_dict(copy.deepcopy(base), source="base.toml")
    out = []
    for path in _numeric_leaves(base):
        rule = _rule_at(scenario, path)
        assert rule is not None and rule.low is not None and rule.high is not None, path
        ends: tuple[Any, ...] = (rule.low, rule.high)
        if isinstance(_leaf(base, path), int):
            ends = (math.ceil(rule.low), math.floor(rule.high))
        for value in FUZZ_VALUES + ends:
            data = copy.deepcopy(base)
            node: Any = data
            for p in path[:-1]:
                node = node[p]
            node[path[-1]] = value
            out.append((".".join(map(str, path)), value, data))
    return out


_STEP_RUNNER = r"""
import json, sys, time
from sar_viz.mission import Mission
from sar_viz.scenario import scenario_from_dict
for line in sys.stdin:
    case = json.loads(line)
    t0 = time.perf_counter()
    try:
        mission = Mission(scenario_from_dict(case["data"], source="fuzz.toml"), seed=0)
        for _ in range(3):
            mission.step()
        error = None
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}"
    print(json.dumps({"key": case["key"], "value": case["value"], "error": error,
                      "s": time.perf_counter() - t0}), flush=True)
"""


def run_missions(cases: list[tuple[str, Any, dict[str, Any]]], per_case_s: float = 60.0):
    """Build each scenario's Mission and step it 3 times in a child process (a hang in C code
    cannot be interrupted in-process); returns one result dict per case, or fails the test if
    the child does not finish within per_case_s a case."""
    import subprocess
    import sys

    lines = "".join(json.dumps({"key": k, "value": v, "data": d}) + "\n" for k, v, d in cases)
    try:
        out = subprocess.run([sys.executable, "-c", _STEP_RUNNER], input=lines, text=True,
                             capture_output=True, timeout=30 + per_case_s * len(cases))
    except subprocess.TimeoutExpired as exc:
        done = (exc.stdout or b"").count(b"\n") if isinstance(exc.stdout, bytes) else 0
        pytest.fail(f"a mission hung (about case {done}: {cases[done][:2]})")
    assert out.returncode == 0, out.stderr[-2000:]
    return [json.loads(line) for line in out.stdout.splitlines()]


def _loaded_fuzz_cases() -> tuple[list, int]:
    loaded, refused = [], 0
    for key, value, data in fuzz_cases():
        try:
            scenario_from_dict(copy.deepcopy(data), source="fuzz.toml")
        except ScenarioError as exc:
            message = str(exc)
            assert message.startswith("fuzz.toml: ") and exc.key and "got " in message, message
            assert "\n" not in message
            refused += 1
            continue
        loaded.append((key, value, data))
    return loaded, refused


def test_fuzzed_numbers_are_refused_or_run(request):
    """Every numeric key of paper_default set to 0, -1, 1e308, 1e-300, 10**18 and to both ends
    of its range: the loader refuses it with one ScenarioError naming the key and the value, or
    the mission builds and takes 3 steps in bounded time.

    A seeded sample of the loaded cases is run (all of them with SAR_VIZ_EXHAUSTIVE=1, ~10 min
    on 2 shared cores)."""
    loaded, refused = _loaded_fuzz_cases()
    assert refused > 400 and len(loaded) > 200, (refused, len(loaded))
    if not os.environ.get("SAR_VIZ_EXHAUSTIVE"):
        loaded = random.Random(13).sample(loaded, 12)
    results = run_missions(loaded)
    failures = [r for r in results if r["error"] is not None or r["s"] > 60]
    assert len(results) == len(loaded)
    assert not failures, failures


def test_belief_points_and_subjects_must_keep_clear_of_the_starts(tmp_path):
    from sar_viz.scenario import ScenarioError

    text = (REPO_SCENARIOS / "tiny.toml").read_text()
    bad = tmp_path / "close.toml"
    bad.write_text(text.replace("position_m = [7.0, 9.2]", "position_m = [3.0, 5.0]"))
    with pytest.raises(ScenarioError) as err:
        load_scenario(bad)
    message = str(err.value)
    assert "subjects[1].position_m" in message and "min_start_distance_m = 8" in message
    assert "2.69 m from quad_1's start" in message  # the nearest start, named
    roomy = tmp_path / "roomy.toml"
    roomy.write_text(text.replace("position_m = [7.0, 9.2]", "position_m = [3.0, 5.0]")
                     .replace("[belief]", "[belief]\nmin_start_distance_m = 2.0"))
    assert load_scenario(roomy).belief.min_start_distance_m == 2.0
    crowded = tmp_path / "crowded.toml"
    crowded.write_text((REPO_SCENARIOS / "large_team.toml").read_text()
                       .replace("[belief]", "[belief]\nmin_start_distance_m = 60.0"))
    with pytest.raises(ScenarioError, match="belief.min_start_distance_m: expected a distance "
                                            "that leaves room"):
        load_scenario(crowded)
