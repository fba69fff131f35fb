"""The viser app in-process, without a browser.

GUI widgets are driven the way viser does it for a programmatic change: assigning `handle.value`
runs the widget's on_update / on_click callbacks synchronously (viser 1.1.1,
`_GuiInputHandle.value` setter); a browser's message ends in the same callbacks.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable, Iterator

import fake_mission as fm
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator
from scipy.spatial.transform import Rotation

from sar_viz.app import ViserApp
from sar_viz.app import gui as gui_mod
from sar_viz.app import scene as scene_mod
from sar_viz.app.meshes import biped_mesh, quadrotor_mesh
from sar_viz.app.server import serve
from sar_viz.record import SetAblation, SetAlphas, SetEnvironment, SetWeights


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(predicate: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@pytest.fixture
def app() -> Iterator[ViserApp]:
    viser_app = ViserApp(fm.fake_scenario(), seed=1, host="127.0.0.1", port=free_port(),
                         mission_factory=fm.make_mission, load_scenario=fm.load_scenario,
                         list_scenarios=fm.list_scenarios, steps_per_s=30.0)
    viser_app.start()
    try:
        yield viser_app
    finally:
        viser_app.stop()


def node_handles(app: ViserApp) -> dict[str, object]:
    assert app.server is not None
    return dict(app.server.scene._handle_from_node_name)


# -- the mission loop ----------------------------------------------------------------------------


def test_server_listens_on_loopback(app: ViserApp) -> None:
    assert app.server is not None and app.server.get_host() == "127.0.0.1"
    with socket.create_connection(("127.0.0.1", app.port), timeout=5):
        pass
    assert app.url == f"http://127.0.0.1:{app.port}"


def test_play_runs_and_pause_stops(app: ViserApp) -> None:
    assert app.record is not None and app.record.step == 0
    start_xy = np.array(app.scene.robot_frames["biped_0"].position)
    app.panels.play.value = True
    assert wait_until(lambda: app.ticks >= 5)
    app.panels.pause.value = True
    assert app.wait_idle()
    frozen = app.ticks
    time.sleep(0.3)
    assert app.ticks == frozen and not app.playing
    # The robot node followed the mission's robot.
    robot = next(r for r in app.record.robots if r.id == "biped_0")
    moved = np.array(app.scene.robot_frames["biped_0"].position)
    np.testing.assert_allclose(moved, robot.position_m)
    assert np.linalg.norm(moved - start_xy) > 0.1
    assert wait_until(lambda: f"**Step {app.record.step}**" in app.panels.status.content, 2.0)


def test_step_button_steps_exactly_once(app: ViserApp) -> None:
    app.panels.step.value = True
    assert wait_until(lambda: app.ticks == 1)
    time.sleep(0.2)
    assert app.ticks == 1 and app.mission.n_steps == 1 and not app.playing


def test_ticks_reuse_nodes(app: ViserApp) -> None:
    before = node_handles(app)
    assert {"/robots/biped_0", "/robots/quad_0", "/plans/biped_0", "/terrain/estimate",
            "/terrain/truth", "/belief/heatmap", "/candidates/scores", "/subjects/S1",
            "/footprints/quad_1", "/assignments"} <= set(before)
    glb_before = app.scene.terrain_mesh.glb_data
    app.panels.play.value = True
    assert wait_until(lambda: app.ticks >= 20)
    app.panels.pause.value = True
    assert app.wait_idle()
    after = node_handles(app)
    assert after.keys() == before.keys()
    # Same handle objects: nothing was re-created under an old name either.
    assert all(after[name] is before[name] for name in before)
    # ...while their contents did change: the terrain estimate mesh was refreshed.
    assert app.scene.terrain_mesh.glb_data != glb_before


def test_mission_exception_pauses_and_is_shown(app: ViserApp) -> None:
    app.mission.fail_next_step = True
    app.panels.play.value = True
    assert wait_until(lambda: app.error is not None)
    assert wait_until(lambda: not app.playing)
    assert "fake MPC exploded" in app.error
    # app.error is set just before the panel is (the tick thread may be between the two)
    assert wait_until(lambda: app.panels.error.visible)
    assert "fake MPC exploded" in app.panels.error.content
    # The loop survived: Play resumes.
    app.panels.play.value = True
    assert wait_until(lambda: app.ticks >= 3)
    assert not app.panels.error.visible


# -- commands reach the mission ------------------------------------------------------------------


def test_wind_and_untraversable_checkboxes_send_set_environment(app: ViserApp) -> None:
    app.panels.wind.value = True
    assert app.wait_idle()
    assert app.mission.applied[-1] == SetEnvironment(wind=True, untraversable=None)
    app.panels.untraversable.value = True
    app.panels.wind.value = False
    assert app.wait_idle()
    assert app.mission.applied[-1] == SetEnvironment(wind=None, untraversable=True)


def test_wind_hands_s1_to_the_bipeds(app: ViserApp) -> None:
    app.panels.wind.value = True
    app.panels.play.value = True
    assert wait_until(lambda: any(r.subject == "S1" for r in app.record.robots), 10.0)
    app.panels.pause.value = True
    assert app.wait_idle()
    carriers = {r.id for r in app.record.robots if r.subject == "S1"}
    assert carriers == {"biped_0", "biped_1"}


def test_weight_alpha_and_ablation_widgets(app: ViserApp) -> None:
    app.panels.weights["quadrotor"]["w_d"].value = 2.5
    app.panels.alpha_b.value = 4.0
    app.panels.conflict.value = False
    assert app.wait_idle()
    applied = app.mission.applied
    assert SetWeights("quadrotor", 3.0, 0.0, 2.5) in applied
    assert SetAlphas(4.0, 1.0) in applied
    assert applied[-1] == SetAblation(conflict_resolution=False, traversability=True,
                                      slope_cost=True)


def test_out_of_range_and_garbage_values_are_clamped(app: ViserApp) -> None:
    sliders = app.panels.weights["biped"]
    sliders["w_b"].value = 1e9
    sliders["w_t"].value = -50.0
    sliders["w_d"].value = float("nan")
    app.panels.speed.value = 1e6
    app.panels.seed.value = -7
    assert app.wait_idle()
    last = [c for c in app.mission.applied if isinstance(c, SetWeights)][-1]
    assert last == SetWeights("biped", gui_mod.WEIGHT_RANGE[1], 0.0, 0.0)
    assert app.steps_per_s == gui_mod.SPEED_RANGE[1]
    app.panels.reset.value = True
    assert app.wait_idle()
    assert app.seed == 0 and app.error is None


def test_rapid_input_from_many_threads_never_crashes(app: ViserApp) -> None:
    app.panels.play.value = True
    rng = np.random.default_rng(0)
    values = rng.uniform(-20, 20, size=(4, 150))

    def hammer(k: int) -> None:
        for i, v in enumerate(values[k]):
            app.panels.weights["biped"]["w_b"].value = float(v)
            app.panels.alpha_t.value = float(-v)
            app.panels.wind.value = bool(i % 2)
            app.panels.speed.value = float(abs(v))
            if i % 50 == 0:
                app.panels.pause.value = True
                app.panels.step.value = True
                app.panels.play.value = True

    threads = [threading.Thread(target=hammer, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert app.wait_idle(20.0)
    assert app.error is None
    ticks = app.ticks
    app.panels.speed.value = 30.0
    app.panels.play.value = True
    assert wait_until(lambda: app.ticks > ticks + 3)
    for c in app.mission.applied:
        if isinstance(c, SetWeights):
            assert 0.0 <= c.w_b <= gui_mod.WEIGHT_RANGE[1]


# -- reset and scenarios -------------------------------------------------------------------------


def test_reset_keeps_gui_settings_in_effect(app: ViserApp) -> None:
    app.panels.weights["biped"]["w_t"].value = 5.0
    app.panels.seed.value = 42
    app.panels.step.value = True
    assert wait_until(lambda: app.ticks == 1)
    n_before = len(node_handles(app))
    app.panels.reset.value = True
    assert app.wait_idle()
    assert app.record.step == 0 and app.seed == 42 and app.mission.seed == 42
    applied_after_reset = app.mission.applied[-5:]
    assert SetWeights("biped", 3.0, 5.0, 1.0) in applied_after_reset
    assert len(node_handles(app)) == n_before


def test_scenario_switch_and_failed_load_keep_running(app: ViserApp, capfd) -> None:
    old_mission = app.mission
    app.panels.scenario_dropdown.value = "fake_broken"
    assert app.wait_idle()
    assert app.mission is old_mission and app.scenario_label == "fake_tiny"
    # Browsers get a short message; the loader's own text (which may quote the file) goes only
    # to the server's console.
    assert "fake_broken" in app.error and "[robots]" not in app.error
    assert "[robots] expected at least one robot" in capfd.readouterr().err
    assert app.panels.error.visible
    assert app.panels.scenario_dropdown.value == "fake_tiny"

    app.panels.scenario_dropdown.value = "fake_windy"
    assert app.wait_idle()
    assert app.scenario_label == "fake_windy" and app.mission is not old_mission
    assert app.error is None and not app.panels.error.visible
    assert "/wind/zone_0" in node_handles(app)
    # The new mission runs.
    app.panels.play.value = True
    assert wait_until(lambda: app.ticks >= 3)


def test_display_settings_recolour_terrain(app: ViserApp) -> None:
    glb_std = app.scene.terrain_mesh.glb_data
    app.panels.terrain_colour.value = "slope"
    assert app.wait_idle()
    assert app.settings.terrain_colour == "slope"
    assert app.scene.terrain_mesh.glb_data != glb_std
    app.panels.show_truth.value = False
    assert app.wait_idle()
    assert app.scene.truth_mesh.visible is False


# -- pieces --------------------------------------------------------------------------------------


def test_grid_refresh_is_version_gated_and_rate_bounded() -> None:
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        mission = fm.make_mission(fm.fake_scenario(), 0)
        scene = scene_mod.MissionScene(server, mission, scene_mod.SceneSettings(
            grid_refresh_hz=2.0))
        record = mission.step()
        # Within 0.5 s of the last refresh nothing is re-sent, even though the version changed.
        assert scene.refresh_grids(mission, record, now_s=100.0)
        assert not scene.refresh_grids(mission, mission.step(), now_s=100.3)
        assert scene.refresh_grids(mission, record, now_s=100.6)
        # Unchanged versions: nothing to send however long we wait.
        assert not scene.refresh_grids(mission, record, now_s=200.0)
    finally:
        server.stop()


def test_sample_grid_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    xs, ys = np.linspace(0, 20, 17), np.linspace(-2, 9, 11)
    values = rng.normal(size=(len(ys), len(xs)))
    pts = np.column_stack([rng.uniform(0, 20, 200), rng.uniform(-2, 9, 200)])
    reference = RegularGridInterpolator((ys, xs), values)(pts[:, ::-1])
    np.testing.assert_allclose(scene_mod.sample_grid(xs, ys, values, pts), reference,
                               atol=1e-12)


def test_yaw_quaternion_matches_scipy() -> None:
    for heading in (-2.0, 0.0, 0.7, math.pi):
        w, x, y, z = scene_mod.yaw_wxyz(heading)
        reference = Rotation.from_euler("z", heading).as_quat()  # (x, y, z, w)
        np.testing.assert_allclose([x, y, z, w], reference, atol=1e-12)


def test_robot_meshes_have_their_parts() -> None:
    biped = biped_mesh(com_height_m=1.02)
    lo, hi = biped.bounds
    assert lo[2] == pytest.approx(-1.02, abs=1e-6)  # feet on the ground below the CoM
    assert hi[2] > 0.6  # head above the torso
    assert len(biped.split(only_watertight=False)) >= 6  # 2 legs, 2 feet, torso, head, visor
    quad = quadrotor_mesh(arm_length_m=0.35)
    lo, hi = quad.bounds
    assert hi[0] - lo[0] == pytest.approx(2 * (0.35 * math.cos(math.pi / 4) + 0.14), rel=1e-3)
    assert len(quad.split(only_watertight=False)) >= 5


def test_status_markdown_lists_automata_tasks_and_timings() -> None:
    mission = fm.make_mission(fm.fake_scenario(), 0)
    record = mission.step()
    text = gui_mod.status_markdown(record, playing=True, steps_per_s=5, scenario_label="x",
                                   seed=0, fallbacks=2, last_fallback_step=7, done=False,
                                   recent_events=["step 1: hello"])
    for s in record.subjects:
        assert f"| {s.id} | {s.status} | q{s.automaton_state} | {s.automaton_waiting_for}" in text
    for r in record.robots:
        assert f"| {r.id} | {r.task}" in text
    assert "sense 0.1" in text and "fallbacks so far: 2, last at step 7" in text


@pytest.mark.parametrize("host", ["0.0.0.0", "0", "::", "::0", "", "0:0::0"])
def test_serve_warns_for_every_spelling_of_all_interfaces(monkeypatch, capsys, host) -> None:
    # Nothing binds: the app is a stand-in (tests listen on 127.0.0.1 only).
    class StandIn:
        def __init__(self, *args, host: str, **kwargs) -> None:
            self.host, self.scenario_label, self.seed, self.port = host, "x", 0, 4321

        def start(self) -> None:
            pass

        def stop(self) -> None:
            seen["stopped"] = True

        @property
        def url(self) -> str:
            from sar_viz.app.guard import browse_url

            return browse_url(self.host, self.port)

    seen: dict[str, object] = {}
    monkeypatch.setattr("sar_viz.app.server.ViserApp", StandIn)
    monkeypatch.setattr("sar_viz.app.server._wait_for_stop", lambda stop: None)
    serve(fm.fake_scenario(), seed=0, host=host, port=0)
    out, err = capsys.readouterr()
    assert "warning: listening on all interfaces" in err
    url = out.split(" at ")[1].split()[0]
    assert url in ("http://127.0.0.1:4321", "http://[::1]:4321"), url
    assert seen["stopped"]


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "::1"])
def test_no_warning_for_loopback(host) -> None:
    from sar_viz.app.guard import browse_url, is_all_interfaces

    assert not is_all_interfaces(host)
    assert browse_url(host, 80) in ("http://127.0.0.1:80", "http://localhost:80",
                                    "http://[::1]:80")


def test_ctrl_c_stops_the_server(monkeypatch, capsys) -> None:
    seen: dict[str, object] = {}

    def interrupt(stop) -> None:
        captured = capsys.readouterr()
        seen["port"] = int(captured.out.split("http://127.0.0.1:")[1].split()[0])
        with socket.create_connection(("127.0.0.1", seen["port"]), timeout=5):
            pass
        raise KeyboardInterrupt

    monkeypatch.setattr("sar_viz.app.server._wait_for_stop", interrupt)
    serve(fm.fake_scenario(), seed=0, host="127.0.0.1", port=free_port(),
          mission_factory=fm.make_mission, load_scenario=fm.load_scenario,
          list_scenarios=fm.list_scenarios)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", seen["port"]), timeout=2).close()


# -- with the real mission -----------------------------------------------------------------------


@pytest.fixture
def real_app() -> Iterator[ViserApp]:
    viser_app = ViserApp("tiny", seed=0, host="127.0.0.1", port=free_port(), steps_per_s=30.0)
    viser_app.start()
    try:
        yield viser_app
    finally:
        viser_app.stop()


def test_real_mission_wind_toggle_hands_s1_to_the_bipeds(real_app: ViserApp) -> None:
    app = real_app
    assert type(app.mission).__module__ == "sar_viz.mission"
    before = node_handles(app)
    app.panels.wind.value = True
    app.panels.play.value = True
    def rescuers() -> set[tuple[str, str, str]]:
        return {(r.id, r.kind, r.task) for r in app.record.robots
                if r.subject == "S1" and r.task.startswith("RESCUE")}

    assert wait_until(lambda: bool(rescuers()), 60.0), (
        app.error, [(s.id, s.status) for s in app.record.subjects])
    app.panels.pause.value = True
    assert app.wait_idle(30.0)
    assert app.error is None
    # RESCUE_BIPED by both bipeds (a quadrotor may be MAPPING around them, never rescuing).
    on_s1 = rescuers()
    assert {(kind, task) for _, kind, task in on_s1} == {("biped", "RESCUE_BIPED")}, on_s1
    assert len(on_s1) == 2, on_s1
    s1 = next(s for s in app.record.subjects if s.id == "S1")
    assert s1.wind
    after = node_handles(app)
    assert after.keys() == before.keys() and all(after[k] is before[k] for k in before)


def test_the_mission_and_its_fake_offer_what_viewers_use():
    from sar_viz.mission import Mission
    from sar_viz.record import MissionView, SteerableMission
    from sar_viz.scenario import load_scenario

    real = Mission(load_scenario("tiny"), seed=0)
    fake = fm.make_mission(fm.fake_scenario(), 0)
    for m in (real, fake):
        assert isinstance(m, MissionView) and isinstance(m, SteerableMission)
        automata = m.automata()
        assert set(automata) == {s.id for s in m.scenario.subjects}
        for view in automata.values():
            assert view.initial in view.states and set(view.accepting) <= set(view.states)
            # a complete DFA: every state has outgoing edges whose guards cover every letter
            assert {src for src, _, _ in view.edges} == set(view.states)
