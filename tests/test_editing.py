"""Planning the mission in the browser, in-process.

Clicks are simulated by calling the Edit folder's scene-click callback with a ray, the way
viser calls it for a browser's `ScenePointerMessage`; widgets are driven by assigning their
values (viser runs their callbacks, as for a browser's update).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import subprocess
import sys
import types
from collections.abc import Iterator
from pathlib import Path

import fake_mission as fm
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from sar_viz.app import ViserApp
from sar_viz.app.commands import PlaceProps
from sar_viz.app.edit.editing import (
    PLACE_KINDS,
    EditState,
    save_name_problem,
    scenario_from_upload,
    validated,
)
from sar_viz.app.edit.picking import ray_hit_heightfield
from sar_viz.config import RobotConfig, SubjectConfig
from sar_viz.mission import Mission
from sar_viz.record import AddWindZone, RemoveWindZone, SetEnvironment
from sar_viz.runs.files import RefusedWrite, SaveFolder, write_text_in
from sar_viz.scenario import ScenarioError, load_scenario, scenario_to_toml

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def app(tmp_path: Path) -> Iterator[ViserApp]:
    viser_app = ViserApp(fm.fake_scenario(), seed=1, host="127.0.0.1", port=free_port(),
                         mission_factory=fm.make_mission, load_scenario=fm.load_scenario,
                         list_scenarios=fm.list_scenarios, steps_per_s=30.0,
                         save_dir=tmp_path)
    viser_app.start()
    try:
        yield viser_app
    finally:
        viser_app.stop()


def surface(app: ViserApp):
    g = app.mission.terrain_grid()
    return RegularGridInterpolator((g.ys, g.xs), g.layers["mean"])


def ray_to(app: ViserApp, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """A camera ray that meets the terrain estimate at (x, y), seen from above and aside."""
    z = float(surface(app)((y, x)))
    origin = np.array([x - 3.0, y - 5.0, z + 14.0])
    return origin, np.array([x, y, z]) - origin


def click(app: ViserApp, origin, direction, client_id: int = 0) -> None:
    app.editor.on_click(types.SimpleNamespace(client_id=client_id, ray_origin=tuple(origin),
                                              ray_direction=tuple(direction)))
    assert app.wait_idle()


def click_at(app: ViserApp, x: float, y: float, client_id: int = 0) -> None:
    click(app, *ray_to(app, x, y), client_id=client_id)


def set_widget(app: ViserApp, widget, value) -> None:
    widget.value = value
    assert app.wait_idle()


def enter_edit(app: ViserApp) -> None:
    set_widget(app, app.editor.widgets.mode, True)
    assert app.editor.active and not app.playing


# -- ray casting against an independent reference ---------------------------------------------


def brute_force_hit(origin, direction, f, t_max: float, n: int = 400_000) -> np.ndarray | None:
    """The first sample along the ray below the surface right after one above it (dense
    sampling, scipy's interpolant): a ray that enters the map under the surface's edge hits it
    only where it comes down onto it from above, as a camera sees the mesh."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    ts = np.linspace(0.0, t_max, n)
    pts = np.asarray(origin, float) + ts[:, None] * d
    inside = (pts[:, 0] >= f.grid[1][0]) & (pts[:, 0] <= f.grid[1][-1]) & \
             (pts[:, 1] >= f.grid[0][0]) & (pts[:, 1] <= f.grid[0][-1])
    below = np.zeros(n, bool)
    above = np.zeros(n, bool)
    height = f(np.column_stack([pts[inside, 1], pts[inside, 0]]))
    below[inside] = pts[inside, 2] <= height
    above[inside] = pts[inside, 2] > height
    idx = np.nonzero(above[:-1] & below[1:])[0]
    return pts[idx[0] + 1] if len(idx) else None


@pytest.mark.parametrize("seed", range(6))
def test_ray_hits_the_height_field_where_dense_sampling_does(seed: int) -> None:
    rng = np.random.default_rng(seed)
    xs, ys = np.linspace(0, 20, 41), np.linspace(0, 15, 31)
    gx, gy = np.meshgrid(xs, ys)
    z = 0.8 * np.sin(gx / 2.0 + seed) * np.cos(gy / 3.0) + 0.03 * gx  # hills that occlude
    f = RegularGridInterpolator((ys, xs), z)
    for _ in range(20):
        origin = np.array([rng.uniform(-5, 25), rng.uniform(-5, 20), rng.uniform(3, 15)])
        target = np.array([rng.uniform(0, 20), rng.uniform(0, 15), 0.0])
        direction = target - origin
        hit = ray_hit_heightfield(origin, direction, xs, ys, z)
        ref = brute_force_hit(origin, direction, f, 60.0)
        if ref is None:
            assert hit is None
            continue
        assert hit is not None
        assert abs(hit[2] - float(f((hit[1], hit[0])))) < 1e-6, "on the surface"
        assert np.linalg.norm(hit - ref) < 2e-3, (hit, ref)  # the first crossing, not a later one


def test_ray_misses_and_bad_rays_give_none() -> None:
    xs, ys = np.linspace(0, 10, 11), np.linspace(0, 10, 11)
    z = np.zeros((11, 11))
    assert ray_hit_heightfield((5, 5, 5), (0, 0, 1), xs, ys, z) is None  # looking up
    assert ray_hit_heightfield((-5, 5, 5), (-1, 0, -0.1), xs, ys, z) is None  # beside the map
    assert ray_hit_heightfield((5, 5, 5), (0, 0, 0), xs, ys, z) is None
    assert ray_hit_heightfield((5, 5, 5), (math.nan, 0, -1), xs, ys, z) is None
    assert ray_hit_heightfield((1e300, 5, 5), (0, 0, -1), xs, ys, z) is None
    hit = ray_hit_heightfield((5, 5, 1e15), (1e-9, 0, -1e15), xs, ys, z)  # huge but a ray
    assert hit is not None and abs(hit[0] - 5) < 1e-3 and abs(hit[2]) < 1e-9
    straight = ray_hit_heightfield((3, 4, 9), (0, 0, -1), xs, ys, z + 0.5)
    assert np.allclose(straight, (3, 4, 0.5))


# -- placing each item type, applying, and the mission's scenario ------------------------------


def test_placing_each_kind_and_applying_runs_the_edited_scenario(app: ViserApp) -> None:
    ed = app.editor
    base = app.mission.scenario
    enter_edit(app)
    placed = {"subject": (10.0, 15.0), "belief point": (12.0, 4.0), "wind zone": (6.0, 16.0),
              "robot start": (8.0, 2.0), "R": (17.0, 18.0)}
    assert set(placed) == set(PLACE_KINDS)
    set_widget(app, ed.widgets.confidence, 2.5)
    set_widget(app, ed.widgets.wind_radius, 3.0)
    for kind, (x, y) in placed.items():
        set_widget(app, ed.widgets.place, kind)
        if kind == "robot start":
            set_widget(app, ed.widgets.robot_kind, "quadrotor")
            set_widget(app, ed.widgets.heading, 90.0)
        click_at(app, x, y)
        assert ed.status.problem == "", ed.status.problem
    # Every item is drawn for everyone, where it will be used.
    names = ed.node_names()
    assert any(n.startswith("/edit/items/subject_") for n in names)
    assert any(n.endswith("/disc") for n in names)  # the wind zone as a disc
    assert "/edit/gizmo" in names  # the last placed is selected
    set_widget(app, ed.widgets.apply, True)
    sc = app.mission.scenario
    assert app.scenario_label == "fake_tiny (edited)" and sc is not base
    new_subject = sc.subjects[-1]
    assert new_subject.id == "S3" and new_subject.formula == "S1"
    assert np.allclose(new_subject.position_m, placed["subject"], atol=1e-3)
    # The fake's belief points were drawn: they became explicit where the seed put them, and
    # the placed one was added.
    drawn = EditState(base, 1).drawn_belief_points()
    assert [p.position_m for p in sc.belief.points[:-1]] == [p.position_m for p in drawn]
    assert np.allclose(sc.belief.points[-1].position_m, placed["belief point"], atol=1e-3)
    assert sc.belief.points[-1].confidence_m == 2.5
    zone = sc.environment.wind_zones[-1]
    assert np.allclose(zone.center_m, placed["wind zone"], atol=1e-3) and zone.radius_m == 3.0
    robot = sc.robots[-1]
    assert robot.id == "quad_2" and robot.kind == "quadrotor"
    assert np.allclose(robot.start, (*placed["robot start"], math.pi / 2), atol=1e-3)
    assert np.allclose(sc.map.rescue_xy_m, placed["R"], atol=1e-3)
    # The rest of the scenario is the running one's.
    assert sc.mpc == base.mpc and sc.terrain == base.terrain and sc.formulas == base.formulas
    assert "/subjects/S3" in app.server.scene._handle_from_node_name
    assert not ed.active and "applied by client" in ed.widgets.status.content
    # The planned items are the mission's own now: none of them stays drawn beside it.
    assert not [n for n in ed.node_names()
                if n.startswith(("/edit/items/", "/edit/labels/", "/edit/keepout/", "/edit/gizmo"))]


def test_select_drag_and_delete(app: ViserApp) -> None:
    ed = app.editor
    enter_edit(app)
    robot_key = next(k for k, r in ed.state.robots.items() if r.id == "quad_0")
    x, y, _ = ed.state.robots[robot_key].start
    click_at(app, x, y)  # on the item: selects it, places nothing
    assert ed.selected == robot_key and len(ed.state.robots) == 4
    assert ed.widgets.place.value == "robot start" and ed.widgets.robot_id.value == "quad_0"
    # The gizmo is dragged (viser's callback gets the new position, then the end).
    gizmo = ed.drawing.gizmo
    assert gizmo is not None
    gizmo.position = (9.0, 7.0, 0.0)
    ed._enqueue(ed_move(robot_key, (9.0, 7.0), final=True))
    assert app.wait_idle()
    assert ed.state.robots[robot_key].start[:2] == (9.0, 7.0)
    set_widget(app, ed.widgets.heading, -45.0)  # properties edit the selected item
    assert math.isclose(ed.state.robots[robot_key].start[2], math.radians(-45.0))
    set_widget(app, ed.widgets.delete, True)
    assert robot_key not in ed.state.robots and ed.selected is None
    set_widget(app, ed.widgets.discard, True)
    assert not ed.state.changed and len(ed.state.robots) == 4


def ed_move(key: str, xy, final: bool):
    from sar_viz.app.commands import MoveItem

    return MoveItem(0, key, xy, final)


# -- where things may go: the keep-out discs, the x / y fields, the labels ---------------------


@pytest.fixture
def tiny_app(tmp_path: Path) -> Iterator[ViserApp]:
    """The real `tiny` scenario (8 m keep-out discs that cover most of its 10 x 10 m map) on
    the fake mission."""
    viser_app = ViserApp(load_scenario("tiny"), host="127.0.0.1", port=free_port(),
                         mission_factory=fm.make_mission, steps_per_s=30.0, save_dir=tmp_path)
    viser_app.start()
    try:
        yield viser_app
    finally:
        viser_app.stop()


def keep_out_nodes(app: ViserApp) -> dict[str, object]:
    return {n: h for n, h in app.server.scene._handle_from_node_name.items()
            if n.startswith("/edit/keepout/")}


def world_xy(handle) -> np.ndarray:
    """A line-segments node's points (K * 2, 2) in map coordinates."""
    return np.asarray(handle.points, dtype=np.float64).reshape(-1, 3)[:, :2] + \
        np.asarray(handle.position, dtype=np.float64)[:2]


def test_keep_out_discs_are_drawn_at_every_start_only_while_editing(tiny_app: ViserApp) -> None:
    app, ed = tiny_app, tiny_app.editor
    sc = app.mission.scenario
    assert sc.belief.min_start_distance_m == 8.0
    assert keep_out_nodes(app) == {}, "not drawn unless editing"
    enter_edit(app)

    def check_discs(starts: list[tuple[str, tuple[float, float]]]) -> None:
        nodes = keep_out_nodes(app)
        circles = sorted(n for n in nodes if n.startswith("/edit/keepout/subjects_"))
        assert circles == sorted(f"/edit/keepout/subjects_{i}" for i in range(len(starts)))
        d_bipeds = sc.mpc.d_lower_m - sc.mpc.eps_m  # the loader's rule (0.7 m on tiny)
        for i, (kind, start) in enumerate(starts):
            r = np.hypot(*(world_xy(nodes[f"/edit/keepout/subjects_{i}"]) - start).T)
            assert np.allclose(r, 8.0, atol=1e-4), (i, r.min(), r.max())
            ring = nodes.get(f"/edit/keepout/bipeds_{i}")
            assert (ring is not None) == (kind == "biped")
            if ring is not None:
                assert np.allclose(np.hypot(*(world_xy(ring) - start).T), d_bipeds, atol=1e-4)
        # The shaded union: inside some disc and the map, covering their union's area there
        # (against a Monte Carlo estimate of it).
        fill = nodes["/edit/keepout/fill"]
        verts = np.asarray(fill.vertices, dtype=np.float64)
        centers = np.array([xy for _, xy in starts])
        gap = np.hypot(*(verts[:, None, :2] - centers).transpose(2, 0, 1)).min(axis=1) - 8.0
        assert gap.max() <= 1e-4 and verts[:, :2].min() >= 0.0 and verts[:, :2].max() <= 10.0
        tri = verts[np.asarray(fill.faces)][..., :2]
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
        samples = np.random.default_rng(0).uniform(0.0, 10.0, (200_000, 2))
        inside = np.hypot(*(samples[:, None, :] - centers).transpose(2, 0, 1)).min(axis=1) <= 8.0
        assert abs(area - 100.0 * inside.mean()) < 1.0, (area, 100.0 * inside.mean())

    check_discs([(r.kind, r.start[:2]) for r in sc.robots])
    # They follow the edits: a start moved, a robot deleted.
    key = next(k for k, r in ed.state.robots.items() if r.id == "quad_1")
    click_at(app, 2.0, 2.5)
    assert ed.selected == key
    ed._enqueue(ed_move(key, (3.0, 4.0), final=True))
    assert app.wait_idle()
    assert ed.state.robots[key].start[:2] == (3.0, 4.0)
    check_discs([(r.kind, r.start[:2]) for r in ed.state.robots.values()])
    biped = next(k for k, r in ed.state.robots.items() if r.id == "biped_0")
    click_at(app, 1.0, 1.0)
    assert ed.selected == biped
    set_widget(app, ed.widgets.delete, True)
    check_discs([(r.kind, r.start[:2]) for r in ed.state.robots.values()])
    assert "belief.min_start_distance_m" in ed.widgets.keep_out.content
    set_widget(app, ed.widgets.mode, False)
    assert keep_out_nodes(app) == {}, "gone with Edit mode"
    assert ed.widgets.keep_out.content == ""


def test_keep_out_hatch_and_outline_follow_the_union_inside_the_map() -> None:
    from sar_viz.app.edit.keepout import hatch_segments, keep_out_discs, union_edge

    sc = load_scenario("tiny")
    discs = [d for d in keep_out_discs(sc) if d.rule == "subjects"]
    centers = np.array([r.start[:2] for r in sc.robots])

    def gap(pts: np.ndarray) -> np.ndarray:  # how far outside every 8 m disc
        return np.hypot(*(pts[:, None, :] - centers).transpose(2, 0, 1)).min(axis=1) - 8.0

    hatch = hatch_segments(discs, sc.map.size_m, 10.0 / 32.0, 10.0 / 128.0).reshape(-1, 2)
    assert len(hatch) and gap(hatch).max() <= 1e-9
    assert hatch.min() >= 0.0 and hatch.max() <= 10.0
    edge = union_edge(discs, sc.map.size_m, 96).reshape(-1, 2)
    assert len(edge) and np.abs(gap(edge)).max() < 1e-9, "on the union's boundary"
    # The fake scenario keeps no distance: only the bipeds' rings remain.
    assert {d.rule for d in keep_out_discs(fm.fake_scenario())} == {"bipeds"}


def type_position(app: ViserApp, x: float, y: float, *, place_new: bool) -> None:
    ed = app.editor
    set_widget(app, ed.widgets.x, x)
    set_widget(app, ed.widgets.y, y)
    set_widget(app, ed.widgets.place_at if place_new else ed.widgets.move_to, True)


def test_x_y_fields_place_and_move_exactly_and_refuse_what_the_loader_refuses(
        tiny_app: ViserApp) -> None:
    app, ed = tiny_app, tiny_app.editor
    type_position(app, 9.3, 8.6, place_new=True)
    assert "Edit mode" in ed.status.problem and len(ed.state.subjects) == 2, "not editing"
    enter_edit(app)
    set_widget(app, ed.widgets.place, "subject")
    type_position(app, 9.3, 8.6, place_new=True)
    assert ed.status.problem == ""
    key = ed.selected
    assert ed.state.subjects[key].position_m == (9.3, 8.6), "exactly where typed"
    type_position(app, 8.45, 9.15, place_new=False)
    assert ed.status.problem == "" and ed.state.subjects[key].position_m == (8.45, 9.15)
    assert (ed.widgets.x.value, ed.widgets.y.value) == (8.45, 9.15)

    def refused(x: float, y: float, place_new: bool, words: str) -> None:
        before = ed.state.to_scenario()
        trial = ed.state.copy()  # what the loader says of the edits with that position
        if place_new:
            trial.place("subject", (x, y), ed.props)
        else:
            trial.move(key, (x, y))
        expected = loader_message(trial.to_scenario())
        type_position(app, x, y, place_new=place_new)
        assert ed.state.to_scenario() == before, "nothing changed"
        problem = ed.status.problem
        assert problem.endswith(expected) and "\n" not in problem, (problem, expected)
        assert problem.startswith("not placed: " if place_new else "not moved: ")
        assert words in expected

    # 4.55 m from biped_0's start (and 3.55 m from quad_0's): inside the keep-out discs
    refused(5.55, 1.0, False, "min_start_distance_m = 8 m")
    refused(5.55, 1.0, True, "min_start_distance_m = 8 m")
    refused(12.0, 9.0, False, "inside the map")
    # a biped start closer to another than mpc.d_lower_m - mpc.eps_m
    biped = next(k for k, r in ed.state.robots.items() if r.id == "biped_1")
    click_at(app, 1.0, 2.5)
    assert ed.selected == biped
    key = biped
    refused(1.3, 1.2, False, "apart")
    type_position(app, 0.5, 3.6, place_new=False)  # a legal start
    assert ed.status.problem == "" and ed.state.robots[biped].start[:2] == (0.5, 3.6)
    # Not a number: one line, nothing changed.
    type_position(app, float("nan"), 1.0, place_new=True)
    assert "not a point" in ed.status.problem and len(ed.state.subjects) == 3
    # Nothing selected: nothing to move.
    set_widget(app, ed.widgets.discard, True)
    type_position(app, 9.0, 9.0, place_new=False)
    assert "nothing selected" in ed.status.problem


def test_x_y_fields_leave_an_earlier_problem_to_apply(tiny_app: ViserApp) -> None:
    """A position is refused for a problem it brings, not for one the edits already had."""
    app, ed = tiny_app, tiny_app.editor
    enter_edit(app)
    set_widget(app, ed.widgets.place, "subject")
    click_at(app, 5.0, 5.0)  # a click places it, inside the keep-out discs
    placed = ed.selected
    had = loader_message(ed.state.to_scenario())
    assert "min_start_distance_m" in had and ed.status.problem == ""
    set_widget(app, ed.widgets.place, "wind zone")
    type_position(app, 4.0, 6.0, place_new=True)  # a wind zone may go anywhere on the map
    assert ed.status.problem == "" and len(ed.state.wind_zones) == 1
    ed._select(placed)
    type_position(app, 9.2, 8.9, place_new=False)  # and the typed fix is taken
    assert ed.status.problem == "" and ed.state.subjects[placed].position_m == (9.2, 8.9)
    assert validated(ed.state.to_scenario())


def test_edit_labels_hang_below_their_items_and_never_overlap(tiny_app: ViserApp) -> None:
    app, ed = tiny_app, tiny_app.editor
    enter_edit(app)
    handles = app.server.scene._handle_from_node_name
    labels = {n: h for n, h in handles.items() if n.startswith("/edit/labels/")}
    items = {i.key: i for i in ed.state.items()}
    assert labels
    shown = []
    for name, label in labels.items():
        # below the item (top-anchored at its ground point); the mission's own labels stand
        # above theirs (bottom-anchored, higher up)
        item = next(i for k, i in items.items() if name == f"/edit/labels/{k.replace(':', '_')}")
        ground = handles[f"/edit/items/{item.key.replace(':', '_')}"].position[2]
        assert label.anchor == "top-center" and np.allclose(label.position[:2], item.xy)
        assert label.position[2] < ground, name
        shown.append(item.xy)
        assert label.text.endswith(" (edit)") and item.label in label.text
    for name in ("/robots/biped_0/label", "/subjects/S1/label", "/rescue/label"):
        assert handles[name].anchor == "bottom-center" and handles[name].position[2] > 0.0
    # every item is named by one label, and no two labels are closer than the scene merges at
    texts = " · ".join(h.text for h in labels.values())
    assert all(i.label in texts for i in items.values())
    xy = np.array(shown)
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) + np.eye(len(xy)) * 1e9
    assert d.min() > 0.07 * 10.0


# -- invalid edits: the loader's message, the mission kept -------------------------------------


def loader_message(scenario) -> str:
    """What `sar-viz check` says about the file the browser would save."""
    with pytest.raises(ScenarioError) as info:
        validated(scenario, "edited scenario")
    return str(info.value)


@pytest.mark.parametrize("case", ["outside", "bipeds_too_close", "no_capable_robots",
                                  "duplicate_id"])
def test_invalid_edits_show_the_loaders_message_and_keep_the_mission(app: ViserApp,
                                                                     case: str) -> None:
    ed = app.editor
    mission = app.mission
    enter_edit(app)
    if case == "outside":
        set_widget(app, ed.widgets.place, "wind zone")
        click_at(app, 10.0, 10.0)
        ed._enqueue(ed_move(ed.selected, (25.0, 10.0), final=True))  # dragged off the map
        assert app.wait_idle()
    elif case == "bipeds_too_close":
        set_widget(app, ed.widgets.place, "robot start")
        set_widget(app, ed.widgets.robot_kind, "biped")
        click_at(app, 8.0, 8.0)
        assert ed.selected is not None and ed.state.robots[ed.selected].id == "biped_2"
        # dragged to 0.41 m from biped_0 (2, 2): closer than d_l - eps = 0.7 m (a click there
        # would pick biped_0)
        ed._enqueue(ed_move(ed.selected, (2.4, 2.1), final=True))
        assert app.wait_idle()
    elif case == "no_capable_robots":
        for rid in ("biped_0", "biped_1"):  # S2 needs two bipeds (RESCUE_BIPED)
            key = next(k for k, r in ed.state.robots.items() if r.id == rid)
            x, y, _ = ed.state.robots[key].start
            click_at(app, x, y)
            assert ed.selected == key
            set_widget(app, ed.widgets.delete, True)
    else:
        set_widget(app, ed.widgets.place, "subject")
        set_widget(app, ed.widgets.subject_id, "S9")
        click_at(app, 10.0, 16.0)
        set_widget(app, ed.widgets.subject_id, "S1")  # renames the selected subject to a taken id
    expected = loader_message(ed.state.to_scenario())
    set_widget(app, ed.widgets.apply, True)
    assert app.mission is mission, "the running mission is kept"
    assert ed.status.problem == expected
    assert expected in ed.widgets.status.content.replace("&lt;", "<").replace("&gt;", ">")
    assert "\n" not in expected and expected.startswith("edited scenario: ")
    words = {"outside": "inside the map", "bipeds_too_close": "apart",
             "no_capable_robots": "n_min", "duplicate_id": "unique"}
    assert words[case] in expected, expected


# -- save and open: files that round-trip -------------------------------------------------------


def test_save_downloads_to_the_asker_and_writes_only_when_asked(app: ViserApp,
                                                                tmp_path: Path) -> None:
    ed = app.editor
    sent: list[tuple[int, str, bytes]] = []

    class Client:
        def __init__(self, cid: int) -> None:
            self.cid = cid

        def send_file_download(self, name: str, data: bytes, save_immediately: bool) -> None:
            sent.append((self.cid, name, data))

        def add_notification(self, *args, **kwargs) -> None:
            pass

    app.server.get_clients = lambda: {4: Client(4), 5: Client(5)}  # type: ignore[method-assign]
    enter_edit(app)
    set_widget(app, ed.widgets.place, "subject")
    click_at(app, 11.0, 14.0, client_id=4)
    set_widget(app, ed.widgets.file_name, "planned.toml")
    ed._enqueue(save_command(4, "planned.toml", write=False))
    assert app.wait_idle()
    assert [(c, n) for c, n, _ in sent] == [(4, "planned.toml")], "only to the client who asked"
    assert not (tmp_path / "planned.toml").exists(), "nothing written unless asked"
    ed._enqueue(save_command(4, "planned.toml", write=True))
    assert app.wait_idle()
    written = (tmp_path / "planned.toml").read_text()
    assert written == sent[-1][2].decode()
    loaded = load_scenario(tmp_path / "planned.toml")
    assert dataclasses.replace(loaded, source="x") == dataclasses.replace(
        validated(ed.state.to_scenario()), source="x")
    ed._enqueue(save_command(4, "planned.toml", write=True))  # exists: refused without confirm
    assert app.wait_idle()
    assert "exists" in ed.status.problem


def save_command(cid: int, name: str, *, write: bool, overwrite: bool = False):
    from sar_viz.app.commands import SaveScenario

    return SaveScenario(cid, name, write, overwrite)


@pytest.mark.parametrize("name", ["../x.toml", "/etc/x.toml", "a/b.toml", "..toml", "x.txt",
                                  ".hidden.toml", "", "x" * 200 + ".toml", "a\\b.toml",
                                  "nul\0.toml", "sp ace.toml"])
def test_hostile_save_names_are_refused_with_one_line(name: str) -> None:
    problem = save_name_problem(name)
    assert problem is not None and "\n" not in problem


def test_write_never_follows_a_symlink_out(tmp_path: Path) -> None:
    inside, outside = tmp_path / "wd", tmp_path / "elsewhere"
    inside.mkdir()
    outside.mkdir()
    (inside / "link.toml").symlink_to(outside / "target.toml")
    for overwrite in (True, False):
        with pytest.raises(RefusedWrite, match="symbolic link"):
            write_text_in(inside, "link.toml", "x", overwrite=overwrite)
    assert not (outside / "target.toml").exists()
    assert (inside / "link.toml").is_symlink(), "the link itself is left alone"
    os.mkfifo(inside / "fifo.toml")
    with pytest.raises(RefusedWrite, match="not a regular file"):  # at once, not blocked on
        write_text_in(inside, "fifo.toml", "x", overwrite=True)
    for bad in ("../x.toml", "a/b.toml", ".."):
        with pytest.raises(ValueError):
            write_text_in(inside, bad, "x")
    assert write_text_in(inside, "ok.toml", "é").read_text(encoding="utf-8") == "é"
    assert sorted(p.name for p in inside.iterdir()) == ["fifo.toml", "link.toml", "ok.toml"], \
        "no temporary file left behind"


def test_write_never_writes_through_a_hard_link(tmp_path: Path, monkeypatch) -> None:
    folder, outside = tmp_path / "saves", tmp_path / "outside.toml"
    folder.mkdir()
    outside.write_text("precious")
    os.link(outside, folder / "linked.toml")
    for overwrite in (True, False):
        with pytest.raises(RefusedWrite, match="2 hard links"):
            write_text_in(folder, "linked.toml", "x", overwrite=overwrite)
    assert outside.read_text() == "precious"
    # A link made after the check (a race): the new file is renamed into place, so the name
    # gets new contents and the other name keeps its own.
    (folder / "linked.toml").unlink()
    (folder / "raced.toml").write_text("old")

    def check_then_swap(dir_fd: int, name: str):
        seen = os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
        os.unlink(folder / name)
        os.link(outside, folder / name)
        return seen

    monkeypatch.setattr("sar_viz.runs.files._existing", check_then_swap)
    write_text_in(folder, "raced.toml", "new", overwrite=True)
    assert (folder / "raced.toml").read_text() == "new" and outside.read_text() == "precious"


def test_write_without_overwrite_never_replaces_a_file_made_after_the_check(
        tmp_path: Path, monkeypatch) -> None:
    def absent_then_created(dir_fd: int, name: str):
        (tmp_path / name).write_text("someone else's")
        return None  # the check saw no file

    monkeypatch.setattr("sar_viz.runs.files._existing", absent_then_created)
    with pytest.raises(FileExistsError):
        write_text_in(tmp_path, "new.toml", "mine", overwrite=False)
    assert (tmp_path / "new.toml").read_text() == "someone else's"
    assert [p.name for p in tmp_path.iterdir()] == ["new.toml"]


def test_save_folder_is_made_on_first_save_and_refused_once_replaced(tmp_path: Path) -> None:
    folder = SaveFolder(tmp_path / "scenarios")
    assert not (tmp_path / "scenarios").exists(), "nothing is made before a save"
    assert folder.write_file("a.toml", "1") == (tmp_path / "scenarios" / "a.toml").resolve()
    assert (tmp_path / "scenarios" / "a.toml").read_text() == "1"
    # The folder swapped for a symbolic link to another one: refused, nothing written there.
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "scenarios").rename(tmp_path / "moved")
    (tmp_path / "scenarios").symlink_to(elsewhere)
    with pytest.raises(RefusedWrite, match="not a folder"):
        folder.write_file("b.toml", "2")
    # ... or for another folder: refused too.
    (tmp_path / "scenarios").unlink()
    (tmp_path / "scenarios").mkdir()
    with pytest.raises(RefusedWrite, match="replaced"):
        folder.write_file("b.toml", "2")
    assert list(elsewhere.iterdir()) == [] and list((tmp_path / "scenarios").iterdir()) == []
    # Removed while the server ran: made anew on the next save.
    (tmp_path / "scenarios").rmdir()
    folder.write_file("c.toml", "3")
    assert (tmp_path / "scenarios" / "c.toml").read_text() == "3"
    (tmp_path / "file").write_text("")
    with pytest.raises(NotADirectoryError):
        SaveFolder(tmp_path / "file")


def test_serve_saves_into_its_save_dir_scenarios_by_default(tmp_path: Path,
                                                             monkeypatch) -> None:
    from sar_viz.app import server
    from sar_viz.arguments import add_serve_arguments

    served: list[Path | None] = []
    monkeypatch.setattr(server, "run_until_stopped",
                        lambda app, stop, what: served.append(app.save_dir))
    monkeypatch.chdir(tmp_path)
    parser = argparse.ArgumentParser()
    add_serve_arguments(parser)
    fake = {"mission_factory": fm.make_mission, "load_scenario": fm.load_scenario,
            "list_scenarios": fm.list_scenarios}
    for argv, folder in (([], "scenarios"), (["--save-dir", "plans/mine"], "plans/mine")):
        assert server.run_serve(parser.parse_args(["--scenario", "fake_tiny", *argv]),
                                **fake) == 0
        assert served[-1] == tmp_path / folder
    assert list(tmp_path.iterdir()) == [], "the folder is made on the first save, not before"
    (tmp_path / "taken").write_text("")
    with pytest.raises(server.ServeError, match="expected a folder"):
        server.run_serve(parser.parse_args(["--scenario", "fake_tiny", "--save-dir", "taken"]),
                         **fake)


def test_open_scenario_runs_an_uploaded_file_and_refuses_garbage(app: ViserApp) -> None:
    ed = app.editor
    text = scenario_to_toml(dataclasses.replace(
        fm.fake_scenario(), name="uploaded",
        subjects=(SubjectConfig("S1", "S1", (5.0, 5.0)), SubjectConfig("S2", "S2", (9.0, 9.0)))))
    mission = app.mission
    for content, word in [(b"\xff\xfe not utf-8", "UTF-8"), (b"name = [", "TOML syntax"),
                          (b"x" * (300 * 1024), "KiB"), (b"robots = 3", "robots"),
                          (b"", "robot")]:
        ed._enqueue(open_command("../../etc/evil.toml", content))
        assert app.wait_idle()
        assert app.mission is mission
        assert word in ed.status.problem and "\n" not in ed.status.problem, ed.status.problem
        assert ed.status.problem.startswith("evil.toml: ")  # only the name's last part
    ed._enqueue(open_command("planned.toml", text.encode()))
    assert app.wait_idle()
    assert app.mission is not mission and app.mission.scenario.name == "uploaded"
    assert app.mission.scenario.subjects[1].position_m == (9.0, 9.0)
    assert app.scenario_label == "upload: planned.toml"


def open_command(name: str, content: bytes):
    from sar_viz.app.commands import OpenScenario

    return OpenScenario(0, name, content)


def test_upload_is_checked_like_a_file_on_disk(tmp_path: Path) -> None:
    bad = 'description = "x"\n[[robots]]\nid = "b"\nkind = "bipod"\nstart = [1.0, 1.0, 0.0]\n'
    path = tmp_path / "bad.toml"
    path.write_text(bad)
    with pytest.raises(ScenarioError) as from_disk:
        load_scenario(path)
    with pytest.raises(ScenarioError) as from_upload:
        scenario_from_upload("bad.toml", bad.encode())
    assert str(from_upload.value) == str(from_disk.value).replace(str(path), "bad.toml")


# -- several browsers -----------------------------------------------------------------------------


def test_two_browsers_share_one_edit_state_and_the_last_apply_wins(app: ViserApp) -> None:
    ed = app.editor
    enter_edit(app)
    set_widget(app, ed.widgets.place, "subject")
    click_at(app, 10.0, 15.0, client_id=1)
    set_widget(app, ed.widgets.apply, True)  # by "client 1" (widgets have no client in-process)
    first = app.mission.scenario
    enter_edit(app)
    set_widget(app, ed.widgets.place, "wind zone")
    click_at(app, 5.0, 15.0, client_id=2)  # client 2 sees client 1's subject...
    assert any(s.id == "S3" for s in ed.state.subjects.values())
    ed._enqueue(apply_command(2))
    assert app.wait_idle()
    second = app.mission.scenario
    assert second is not first and len(second.environment.wind_zones) == 1
    assert [s.id for s in second.subjects] == ["S1", "S2", "S3"]  # ...and keeps it
    assert "applied by client 2" in ed.widgets.status.content


def apply_command(cid: int):
    from sar_viz.app.commands import ApplyEdits

    return ApplyEdits(cid)


def test_play_waits_while_editing(app: ViserApp) -> None:
    enter_edit(app)
    set_widget(app, app.panels.play, True)
    assert not app.playing and "Edit mode is on" in (app.error or "")
    set_widget(app, app.editor.widgets.mode, False)
    set_widget(app, app.panels.play, True)
    assert app.playing


def test_hostile_edit_input_gives_one_message_and_no_traceback(app: ViserApp, capfd) -> None:
    ed = app.editor
    enter_edit(app)
    n_items = len(ed.state.items())
    for origin, direction in [((-50, -50, 1e15), (0, 0, -1e15)), ((math.nan, 0, 1), (0, 0, -1)),
                              ((5, 5, 10), (0, 0, 0)), ((5, 5, 10), (0, 0, 1)),
                              ((1e300, 1e300, 1e300), (1, 1, 1))]:
        click(app, origin, direction)
    assert len(ed.state.items()) == n_items
    assert "not a ray" in ed.status.problem
    from sar_viz.app.commands import EditProps

    ed._enqueue(EditProps(0, "dragon", PlaceProps()))  # an unknown kind: ignored
    ed._enqueue(ed_move("robot:999", (1.0, 1.0), final=True))
    assert app.wait_idle()
    with pytest.raises(ValueError):
        ed.state.place("dragon", (1.0, 1.0), PlaceProps())
    # Typed positions a client could send, straight to the queue (the guard already refuses
    # a field's non-finite value): one line each, nothing placed.
    from sar_viz.app.commands import PositionTyped

    for xy, words in (((1e308, 5.0), "expected numbers in"), ((-1e-9, 5.0), "inside the map"),
                      ((math.inf, 1.0), "not a point"), ((math.nan, math.nan), "not a point")):
        ed._enqueue(PositionTyped(0, xy, True))
        assert app.wait_idle()
        assert words in ed.status.problem and "\n" not in ed.status.problem, ed.status.problem
    assert len(ed.state.items()) == n_items
    assert "Traceback" not in capfd.readouterr().err


# -- live wind: the same command path as the Wind checkbox ----------------------------------------


def found_at_step_one():
    """tiny with S1 next to quad_0's start: found in the first step, without wind."""
    sc = load_scenario("tiny")
    subjects = (SubjectConfig("S1", "S1", (3.0, 1.0)), *sc.subjects[1:])
    return dataclasses.replace(sc, subjects=subjects)


def test_a_wind_zone_dropped_on_a_found_subject_is_observed_like_the_checkbox() -> None:
    sc = found_at_step_one()
    by_zone, by_checkbox = Mission(sc, seed=0), Mission(sc, seed=0)
    for m in (by_zone, by_checkbox):
        s1 = next(s for s in m.step().subjects if s.id == "S1")
        assert s1.status == "found" and not s1.wind
    by_zone.apply(AddWindZone((3.0, 1.0), 1.0))
    by_checkbox.apply(SetEnvironment(wind=True, subject="S1"))
    a, b = by_zone.step(), by_checkbox.step()
    za, zb = (next(s for s in r.subjects if s.id == "S1") for r in (a, b))
    assert za.wind and zb.wind
    assert (za.automaton_state, za.automaton_waiting_for) == \
           (zb.automaton_state, zb.automaton_waiting_for)
    assert {r.id: r.task for r in a.robots} == {r.id: r.task for r in b.robots}
    assert by_zone.world.wind_zones[-1].center_m == (3.0, 1.0)
    by_zone.apply(RemoveWindZone(len(by_zone.world.wind_zones) - 1))
    by_zone.step()
    assert by_zone.world.wind_zones == sc.environment.wind_zones
    for bad in (AddWindZone((30.0, 1.0), 1.0), AddWindZone((3.0, math.nan), 1.0),
                AddWindZone((3.0, 1.0), 0.0), AddWindZone((3.0, 1.0), math.inf),
                RemoveWindZone(0), RemoveWindZone(-1), RemoveWindZone(True)):  # type: ignore
        with pytest.raises(ValueError) as info:
            by_zone.apply(bad)
        assert "\n" not in str(info.value) and type(bad).__name__ in str(info.value)


def test_live_wind_click_goes_through_mission_apply() -> None:
    sc = found_at_step_one()
    viser_app = ViserApp(sc, seed=0, host="127.0.0.1", port=free_port(), steps_per_s=30.0)
    viser_app.start()
    try:
        ed = viser_app.editor
        set_widget(viser_app, viser_app.panels.step, True)
        assert viser_app.record.step == 1
        set_widget(viser_app, ed.widgets.wind_radius, 1.0)
        set_widget(viser_app, ed.widgets.live, True)
        click_at(viser_app, 3.0, 1.0)
        assert len(ed.live.zones) == 1 and "dropped" in ed.status.note
        set_widget(viser_app, viser_app.panels.step, True)
        s1 = next(s for s in viser_app.record.subjects if s.id == "S1")
        assert s1.wind, "O_E1 observed at the found subject the step after the drop"
        assert "/edit/live/wind_0" in ed.node_names()
        click_at(viser_app, *ed.live.zones[0].center_m)  # inside it: lifted
        assert not ed.live.zones
        set_widget(viser_app, viser_app.panels.step, True)
        assert viser_app.mission.world.wind_zones == sc.environment.wind_zones
    finally:
        viser_app.stop()


# -- round trip: the saved file runs the mission the browser showed --------------------------------


def test_saved_file_round_trips_through_check_and_run(tmp_path: Path) -> None:
    sc = load_scenario("tiny")
    state = EditState(sc, seed=4)
    state.place("subject", (9.3, 8.3), PlaceProps(formula="S2"))
    state.place("belief point", (8.5, 8.5), PlaceProps(confidence_m=1.2))
    state.place("wind zone", (3.0, 5.0), PlaceProps(wind_radius_m=1.5))
    state.place("robot start", (3.0, 1.0), PlaceProps(robot_kind="quadrotor",
                                                      heading_deg=30.0))
    state.place("R", (8.5, 9.0), PlaceProps())
    key = next(k for k, r in state.robots.items() if r.id == "biped_1")
    state.move(key, (1.0, 3.0))
    shown = validated(state.to_scenario())
    path = tmp_path / "saved.toml"
    path.write_text(scenario_to_toml(shown))
    check = subprocess.run([sys.executable, "-m", "sar_viz", "check", str(path)],
                           capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert check.returncode == 0, check.stderr
    out = tmp_path / "run"
    run = subprocess.run([sys.executable, "-m", "sar_viz", "run", "--scenario", str(path),
                          "--steps", "2", "--out", str(out)],
                         capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    # The browser's mission (the app starts Mission(scenario, scenario.seed)) and the run's.
    browser = Mission(shown, seed=shown.seed)
    first = browser.initial_record
    assert shown.seed == 4
    assert [(r.id, r.kind) for r in first.robots] == [(r.id, r.kind) for r in state.robots.values()]
    for r, cfg in zip(first.robots, state.robots.values(), strict=True):
        assert np.allclose(r.position_m[:2], cfg.start[:2])
    assert first.subjects[-1].true_position_m == (9.3, 8.3)
    assert browser.world.wind_zones == shown.environment.wind_zones
    assert browser.scenario.map.rescue_xy_m == (8.5, 9.0)
    ran = Mission(load_scenario(path), seed=None)
    assert ran.seed == 4
    again = ran.initial_record
    assert [(r.id, r.position_m) for r in again.robots] == [(r.id, r.position_m)
                                                             for r in first.robots]
    assert [(s.id, s.true_position_m) for s in again.subjects] == [
        (s.id, s.true_position_m) for s in first.subjects]
    assert ran.world.belief_points == browser.world.belief_points
    assert ran.world.wind_zones == browser.world.wind_zones
    saved_run = load_scenario(out / "scenario.toml")
    assert dataclasses.replace(saved_run, source="") == dataclasses.replace(shown, source="")
    first_step = [browser.step(), ran.step()]
    assert [(r.id, r.position_m) for r in first_step[0].robots] == \
           [(r.id, r.position_m) for r in first_step[1].robots]


def test_edit_state_keeps_what_it_does_not_edit() -> None:
    sc = load_scenario("paper_default")
    state = EditState(sc, seed=sc.seed)
    assert not state.changed and state.to_scenario() == sc
    # paper_default draws its belief points and the subjects near them: the edit view shows
    # them where Mission.reset puts them.
    m = Mission(sc, seed=sc.seed)
    drawn = {i.label.split(" ")[0]: i.xy for i in state.items() if i.kind == "subject"}
    for s in m.initial_record.subjects:
        assert np.allclose(drawn[s.id], s.true_position_m)
    belief = [i.xy for i in state.items() if i.kind == "belief point"]
    assert np.allclose(belief, [p.position_m for p in m.world.belief_points])
    state.place("robot start", (5.0, 5.0), PlaceProps(robot_id="biped_0"))
    assert list(state.robots.values())[-1].id == "biped_2", "a taken id gets the next free one"
    assert isinstance(list(state.robots.values())[-1], RobotConfig)


def test_dragging_a_drawn_belief_point_makes_the_points_explicit(app: ViserApp) -> None:
    ed = app.editor
    enter_edit(app)
    drawn = [i for i in ed.state.items() if i.kind == "belief point"]
    assert drawn and all(i.drawn for i in drawn)  # the fake scenario draws its belief points
    target = drawn[1]
    click_at(app, *target.xy)
    assert ed.selected == target.key
    for xy, final in (((9.0, 9.0), False), ((9.5, 9.5), False), ((10.0, 10.5), True)):
        ed._enqueue(ed_move(target.key, xy, final))  # the whole drag under the old key
        assert app.wait_idle()
    points = list(ed.state.belief_points.values())
    assert not ed.state.belief_drawn and len(points) == len(drawn)
    assert points[1].position_m == (10.0, 10.5)
    assert [p.position_m for k, p in enumerate(points) if k != 1] == \
           [i.xy for k, i in enumerate(drawn) if k != 1], "the others stay where they were drawn"
