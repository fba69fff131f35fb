"""The server under hostile input: what a page, a script or a signal can send it.

Clients here are `sar_viz.app.bench.probe.ViserProbe`: they speak viser's websocket protocol as the
browser does (msgpack frames, `GuiUpdateMessage {"uuid", "updates": {"value"}}`) but send what
no honest browser would. Servers are an in-process `ViserApp` on the fake mission (fast), or a
real `sar-viz serve` subprocess where the process itself is the subject (signals); all listen on
127.0.0.1 on a free port and are stopped by the test.
"""

from __future__ import annotations

import http.client
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import fake_mission as fm
import msgspec
import pytest
import websockets.exceptions

from sar_viz.app import ViserApp
from sar_viz.app import gui as gui_mod
from sar_viz.app.bench.probe import BAD_VALUES, ViserProbe
from sar_viz.app.commands import (
    LoadScenario,
    Pause,
    Play,
    Reset,
    SetDisplay,
    SetSpeed,
    StepOnce,
    merge_batch,
)
from sar_viz.app.guard import MAX_FRAME_BYTES, OriginPolicy, check_gui_value, parse_authority
from sar_viz.record import SetAblation, SetEnvironment, SetWeights

ROOT = Path(__file__).resolve().parents[1]
SEED_MAX = gui_mod.SEED_RANGE[1]
INPUT_KINDS = {"GuiButtonMessage", "GuiSliderMessage", "GuiNumberMessage", "GuiCheckboxMessage",
               "GuiDropdownMessage", "GuiTextMessage", "GuiMultiSliderMessage",
               "GuiVector2Message", "GuiVector3Message", "GuiRgbMessage", "GuiRgbaMessage",
               "GuiButtonGroupMessage"}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def start_app(**kwargs: Any) -> ViserApp:
    calls: list[str] = []
    load = kwargs.pop("load_scenario", fm.load_scenario)

    def recording_load(name: str):
        calls.append(name)
        return load(name)

    app = ViserApp(kwargs.pop("scenario", fm.fake_scenario()), seed=1, host="127.0.0.1",
                   port=free_port(), mission_factory=fm.make_mission,
                   load_scenario=recording_load, list_scenarios=fm.list_scenarios,
                   steps_per_s=30.0, **kwargs)
    app.load_calls = calls  # type: ignore[attr-defined]
    return app.start()


@pytest.fixture
def app() -> Iterator[ViserApp]:
    viser_app = start_app()
    try:
        yield viser_app
    finally:
        viser_app.stop()


def server_value(app: ViserApp, uuid: str) -> Any:
    return app.server.gui._gui_input_handle_from_uuid[uuid].value


def settle(app: ViserApp, *probes: ViserProbe) -> None:
    """Let every frame sent so far be handled and its answers arrive: the first probe sets a
    marker; once the server has it, a helper client sets a second one, which reaches each
    probe after everything the server queued before it."""
    assert app.wait_idle()  # the tick thread may still be setting widgets (a scenario load)
    current = app.panels.alpha_t.value
    marker = 7.3 if abs(current - 7.3) > 0.05 and abs(current - 7.4) > 0.05 else 6.3
    probes[0].set_value("alpha_t", marker)
    assert wait_until(lambda: app.panels.alpha_t.value == marker), "the server stopped"
    with ViserProbe(app.url).connect() as helper:
        helper.set_value("alpha_t", marker + 0.1)
        for p in probes:
            assert p.wait_value("alpha_t", lambda v: v == marker + 0.1), "not answered"
    assert app.wait_idle()


def assert_no_traceback(err: str) -> None:
    assert "Traceback" not in err and "Exception in" not in err, err[-3000:]


def same_value(a: Any, b: Any) -> bool:
    """Equal, and of one kind (viser sends a number widget's first value as a float)."""
    return a == b and isinstance(a, bool) == isinstance(b, bool) and isinstance(
        a, str) == isinstance(b, str)


def assert_well_formed(widget) -> None:
    """A value of the widget's own type and range, as the widget promises."""
    v, props = widget.value, widget.props
    if widget.kind in ("GuiNumberMessage", "GuiSliderMessage"):
        assert isinstance(v, (int, float)) and not isinstance(v, bool), widget
        assert math.isfinite(v), widget
        if props.get("min") is not None:
            assert props["min"] <= v <= props["max"], widget
    elif widget.kind == "GuiCheckboxMessage":
        assert isinstance(v, bool), widget
    elif widget.kind == "GuiDropdownMessage":
        assert v in props["options"], widget


# -- 1. every bad value into every widget --------------------------------------------------------


def test_every_bad_value_into_every_widget_leaves_a_working_consistent_gui(app, capfd) -> None:
    bystander = ViserProbe(app.url).connect()
    attacker = ViserProbe(app.url).connect()
    inputs = [w for w in attacker.widgets.values() if w.kind in INPUT_KINDS]
    assert len(inputs) >= 20, sorted(w.label for w in inputs)
    for widget in inputs:
        for value in BAD_VALUES:
            attacker.set_widget(widget, value)
    settle(app, attacker, bystander)

    late = ViserProbe(app.url).connect()  # receives the full state: no encoding failure
    settle(app, late, attacker, bystander)
    for widget in inputs:
        if widget.kind == "GuiButtonMessage":
            continue
        truth = server_value(app, widget.uuid)
        for client in (late, attacker, bystander):
            shown = client.widgets[widget.uuid]
            assert_well_formed(shown)
            assert same_value(shown.value, truth), (widget.label, shown.value, truth)

    # ...and shown is what is in effect.
    panels, mission = app.panels, app.mission
    assert app.steps_per_s == late.widget("Steps per second").value
    for kind in ("biped", "quadrotor"):
        w = mission.weights[kind]
        assert (w.w_b, w.w_t, w.w_d) == tuple(late.widget(f"{n} {kind}").value
                                              for n in ("w_b", "w_t", "w_d"))
    assert mission.forced_wind == (True if late.widget("Wind (O_E1)").value else None)
    assert mission.ablation == SetAblation(late.widget("Conflict resolution").value,
                                           late.widget("Traversability score").value,
                                           late.widget("Slope cost (MPC)").value)
    assert app.settings.show_truth == late.widget("Show true terrain").value
    assert mission.policies == (late.widget("Search policy").value,
                                late.widget("Motion policy").value)
    assert app.scenario_label == late.widget("Scenario").value == "fake_tiny"
    late.click("Reset")
    assert wait_until(lambda: app.seed == late.widget("Seed").value)
    assert isinstance(panels.seed.value, int)

    # Everyone is still served, the mission still runs, and nothing printed a traceback.
    ticks = app.ticks
    late.click("Play")
    assert wait_until(lambda: app.ticks > ticks + 3)
    late.click("Pause")
    assert not (bystander.closed or attacker.closed or late.closed)
    assert attacker.read_until(lambda: bool(attacker.notifications), 5.0), \
        "a refused input shows a message to its sender"
    assert not bystander.notifications, "...and only to its sender"
    assert_no_traceback(capfd.readouterr().err)
    for p in (late, attacker, bystander):
        p.close()


@pytest.mark.parametrize(("label", "sent", "shown"), [
    ("Seed", 1e300, SEED_MAX),
    ("Seed", float(2**70), SEED_MAX),
    ("Seed", 2**63, SEED_MAX),
    ("Seed", -1e308, 0),
    ("Seed", SEED_MAX, SEED_MAX),
    ("Seed", "abc", "unchanged"),
    ("Seed", None, "unchanged"),
    ("Seed", 2.5, "unchanged"),
    ("Steps per second", math.nan, "unchanged"),
    ("Steps per second", "fast", "unchanged"),
    ("Steps per second", 1e9, gui_mod.SPEED_RANGE[1]),
    ("w_b biped", math.inf, "unchanged"),
    ("w_b biped", -math.inf, "unchanged"),
    ("w_b biped", None, "unchanged"),
    ("Wind (O_E1)", "no", "unchanged"),
    ("Wind (O_E1)", 1, "unchanged"),
    ("Terrain colour", "rainbow", "unchanged"),
])
def test_probe_cases_show_the_value_in_effect(app, capfd, label, sent, shown) -> None:
    with ViserProbe(app.url).connect() as sender, ViserProbe(app.url).connect() as other:
        before = sender.widget(label).value
        n_commands = app.commands_applied
        sender.set_value(label, sent)
        settle(app, sender, other)
        expected = before if shown == "unchanged" else shown
        for client in (sender, other):
            value = client.widget(label).value
            assert same_value(value, expected), (client, value)
        assert server_value(app, sender.widget(label).uuid) == expected
        if not same_value(sent, expected):
            # (a notification travels in the sender's own buffer, not ordered with the rest)
            assert sender.read_until(lambda: bool(sender.notifications), 5.0)
            assert label in sender.notifications[-1]["title"]
        else:
            assert not sender.notifications
        if shown == "unchanged":
            # only the settle markers' SetAlphas reached the tick thread
            assert app.commands_applied <= n_commands + 2
        if label == "Seed":
            sender.click("Reset")
            assert wait_until(lambda: app.seed == expected)
        if label == "w_b biped":
            assert app.mission.weights["biped"].w_b == expected
        if label == "Wind (O_E1)":
            assert app.mission.forced_wind is None
        with ViserProbe(app.url).connect() as late:  # a new connection gets the full state
            assert late.widget(label).value == expected
    assert_no_traceback(capfd.readouterr().err)


# -- 2. frames viser must never see ---------------------------------------------------------------


def _junk_frames(uuid: str) -> list[bytes | str]:
    enc = msgspec.msgpack.encode
    return [
        "a text frame",
        b"\xc1\xc1 not msgpack",
        enc(42),
        enc({"no": "type"}),
        enc({"type": 7}),
        enc({"type": "ShareUrlRequest"}),  # would open a public tunnel to the server
        enc({"type": "FileTransferStartUpload", "source_component_uuid": uuid,
             "transfer_uuid": "t", "filename": "x", "mime_type": "x", "part_count": 10**9,
             "size_bytes": 10**15}),
        enc({"type": "NoSuchMessage"}),
        enc({"type": "GuiUpdateMessage", "uuid": uuid}),
        enc({"type": "GuiUpdateMessage", "uuid": 5, "updates": {"value": 1}}),
        enc({"type": "GuiUpdateMessage", "uuid": uuid, "updates": [1, 2]}),
        enc({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": 1}, "extra": 1}),
        enc({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"visible": False}}),
        enc({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"update_cb": []}}),
        enc({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"label": "pwned"}}),
        enc({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"nonexistent": 1}}),
        enc({"type": "GuiUpdateMessage", "uuid": "no-such-uuid", "updates": {"value": 1}}),
        enc({"type": "ViewerCameraMessage", "wxyz": "abc", "position": None}),
        enc({"type": "ViewerCameraMessage", "wxyz": [1, 0, 0], "position": [0, 0, 0],
             "fov": math.nan, "near": 0, "far": 1, "image_height": -1, "image_width": 1e20,
             "look_at": [0, 0, 0], "up_direction": [0, 0, 1]}),
        b"\x91" * 100_000 + b"\x00",  # 100000 nested one-element arrays
    ]


def test_malformed_and_unused_messages_never_reach_viser(app, capfd) -> None:
    bystander = ViserProbe(app.url).connect()
    attacker = ViserProbe(app.url).connect()
    play = attacker.widget("Play")
    for frame in _junk_frames(play.uuid):
        attacker.send_raw(frame)
    settle(app, attacker, bystander)
    assert sum(app.guard.dropped.values()) >= 15
    assert app.server._share_tunnel is None
    assert app.panels.play.visible and app.panels.play.label == "Play"
    assert app.panels.play._impl.update_cb, "callbacks still wired"
    assert attacker.widget("Play").props["label"] == "Play"
    # A frame above the limit closes only the sender's connection.
    with pytest.raises(websockets.exceptions.ConnectionClosed):
        attacker.send_raw(b"\x00" * (MAX_FRAME_BYTES + 1))
        attacker.read_for(2.0)
    late = ViserProbe(app.url).connect()
    settle(app, late, bystander)
    err = capfd.readouterr().err
    assert_no_traceback(err)
    # One line per kind of problem, not one per frame.
    assert err.count("ShareUrlRequest") == 1, err
    late.close()
    bystander.close()


def test_garbage_http_is_answered_without_a_traceback(app, capfd) -> None:
    for payload in (b"\x16\x03\x01\x02\x00garbage\r\n\r\n",
                    b"GET / HTTP/1.1\r\nHost: \xff\xfe\r\n\r\n",
                    b"GET /" + b"a" * 10_000 + b" HTTP/1.1\r\n\r\n", b""):
        with socket.create_connection(("127.0.0.1", app.port), timeout=5) as s:
            s.sendall(payload)
            s.shutdown(socket.SHUT_WR)
            try:
                s.recv(4096)
            except OSError:
                pass
    with ViserProbe(app.url).connect() as probe:
        assert probe.widget("Seed")
    assert_no_traceback(capfd.readouterr().err)


def test_a_disabled_widget_takes_no_input(app) -> None:
    app.panels.seed.disabled = True
    with ViserProbe(app.url).connect() as probe:
        probe.set_value("Seed", 42)
        settle(app, probe)
        assert app.panels.seed.value == 1 and probe.widget("Seed").value == 1


def test_gui_value_checks_follow_the_widget() -> None:
    class Number:  # stands in for a handle: only isinstance is viser's
        pass

    import viser

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        seed = server.gui.add_number("Seed", 3, min=0, max=SEED_MAX, step=1)
        free_int = server.gui.add_number("n", 3)
        speed = server.gui.add_slider("s", 0.5, 30.0, 0.5, 5.0)
        text = server.gui.add_text("t", "a")
        assert check_gui_value(seed, 1e300).value == SEED_MAX
        assert check_gui_value(seed, 7).value == 7 and check_gui_value(seed, 7.0).value == 7
        assert not check_gui_value(seed, True).accepted
        assert check_gui_value(free_int, 2**70).value == 2**53 - 1
        assert check_gui_value(speed, 3).value == 3.0 and isinstance(
            check_gui_value(speed, 3).value, float)
        assert check_gui_value(speed, -1.0).value == 0.5
        assert not check_gui_value(text, "a\nb").accepted
        assert not check_gui_value(text, "x" * 1001).accepted
        assert check_gui_value(text, "ok").value == "ok"
        assert not check_gui_value(Number(), 1).accepted
    finally:
        server.stop()


# -- 3. the scenario dropdown ---------------------------------------------------------------------


SECRET_KEY = "zq_marker_first_key_4711"


def test_dropdown_loads_only_listed_scenarios_and_never_echoes_files(app, capfd,
                                                                    tmp_path) -> None:
    secret = tmp_path / "elsewhere" / "secret.toml"
    secret.parent.mkdir()
    secret.write_text(f'{SECRET_KEY} = "x"\n[map]\nsize_m = [20, 20]\n')
    bystander = ViserProbe(app.url).connect()
    attacker = ViserProbe(app.url).connect()
    for path in (str(secret), "/etc/hostname", "/etc/shadow", "/proc/self/environ",
                 "../../etc/hostname", "fake_tiny/../../x.toml", "FAKE_WINDY", ""):
        attacker.set_value("Scenario", path)
    settle(app, attacker, bystander)
    assert app.load_calls == []  # refused before any loader (or the filesystem) saw it
    assert app.scenario_label == "fake_tiny"
    options = attacker.widget("Scenario").props["options"]
    assert str(secret) not in options and "/etc/hostname" not in options
    # The tick thread refuses it too, should a command get past the widget.
    app.enqueue(LoadScenario(str(secret), 1))
    assert app.wait_idle()
    assert app.load_calls == [] and "not one of the listed scenarios" in app.error
    settle(app, attacker, bystander)
    for p in (attacker, bystander):
        assert not p.seen(SECRET_KEY.encode())
        assert not p.seen(b"root:")
    assert_no_traceback(capfd.readouterr().err)
    attacker.close()
    bystander.close()


def test_scenarios_dir_files_load_and_errors_stay_on_the_console(capfd, tmp_path) -> None:
    from sar_viz.app.catalog import scenario_files
    from sar_viz.scenario import load_scenario

    folder = tmp_path / "scenarios"
    folder.mkdir()
    shutil.copy(ROOT / "sar_viz" / "scenarios" / "tiny.toml", folder / "mine.toml")
    (folder / "broken.toml").write_text(f'name = "broken"\n{SECRET_KEY} = 1\n')
    (folder / "notes.txt").write_text("not a scenario")
    files = scenario_files(["fake_tiny"], str(folder))
    assert files == [str(folder / "broken.toml"), str(folder / "mine.toml")]

    def load(name: str):
        return fm.load_scenario(name) if name.startswith("fake_") else load_scenario(name)

    app = start_app(load_scenario=load, extra_scenarios=files)
    try:
        with ViserProbe(app.url).connect() as probe:
            options = probe.widget("Scenario").props["options"]
            assert {"fake_tiny", "fake_windy", *files} <= set(options)
            probe.set_value("Scenario", str(folder / "broken.toml"))
            assert wait_until(lambda: app.error is not None)
            settle(app, probe)
            assert "broken.toml" in app.error and SECRET_KEY not in app.error
            assert not probe.seen(SECRET_KEY.encode())
            probe.set_value("Scenario", str(folder / "mine.toml"))
            assert wait_until(lambda: app.scenario_label == str(folder / "mine.toml"))
            settle(app, probe)
            assert app.error is None and probe.widget("Scenario").value == str(
                folder / "mine.toml")
    finally:
        app.stop()
    err = capfd.readouterr().err
    assert SECRET_KEY in err  # the full message went to the server's console
    assert_no_traceback(err)


# -- 4. same origin only -------------------------------------------------------------------------


def http_get(port: int, path: str = "/", headers: dict[str, str] | None = None
             ) -> tuple[int, dict[str, str], bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.putrequest("GET", path, skip_host=True)
        for k, v in {"Host": f"127.0.0.1:{port}", **(headers or {})}.items():
            conn.putheader(k, v)
        conn.endheaders()
        r = conn.getresponse()
        return r.status, dict(r.getheaders()), r.read()
    finally:
        conn.close()


def refused(url: str, **kwargs: Any) -> bool:
    try:
        ViserProbe(url, **kwargs).connect().close()
    except websockets.exceptions.InvalidStatus as exc:
        assert exc.response.status_code == 403
        return True
    return False


def test_foreign_origins_and_hosts_are_refused(app, capfd) -> None:
    port = app.port
    for origin in ("http://evil.example", f"http://evil.example:{port}",
                   f"http://localhost:{port + 1}", f"https://127.0.0.1:{port}", "null",
                   "file://", f"http://127.0.0.1:{port}.evil.example"):
        assert refused(app.url, origin=origin), origin
    for host in (f"evil.example:{port}", "127.0.0.1", f"127.0.0.1:{port + 1}",
                 f"127.0.0.1.evil.example:{port}"):
        assert refused(app.url, host_header=host), host
    # DNS rebinding: a foreign name that resolves to 127.0.0.1.
    assert refused(app.url, origin=f"http://rebind.example:{port}",
                   host_header=f"rebind.example:{port}")
    # The page itself, too.
    assert http_get(port, headers={"Host": f"evil.example:{port}"})[0] == 403
    assert http_get(port, headers={"Origin": "http://evil.example"})[0] == 403
    for host in (f"user@127.0.0.1:{port}", f"127.0.0.1:{port}/x", "", f"[::1:{port}"):
        assert http_get(port, headers={"Host": host})[0] == 403, host
    # This server's own names work.
    for origin in (None, f"http://127.0.0.1:{port}", f"http://localhost:{port}"):
        assert not refused(app.url, origin=origin)
    assert not refused(app.url, host_header=f"localhost:{port}",
                       origin=f"http://localhost:{port}")
    status, _, body = http_get(port)
    assert status == 200 and b"<html" in body.lower()
    err = capfd.readouterr().err
    assert "refused a request" in err
    assert_no_traceback(err)
    assert sum(app.guard.refused.values()) >= 15


def test_allow_origin_admits_a_tunnel(capfd) -> None:
    app = start_app(allow_origins=["http://localhost:9000"])
    try:
        assert not refused(app.url, origin="http://localhost:9000", host_header="localhost:9000")
        assert refused(app.url, origin="http://localhost:9001")
        assert http_get(app.port, headers={"Host": "localhost:9000"})[0] == 200
    finally:
        app.stop()
    with pytest.raises(ValueError, match="allow-origin"):
        start_app(allow_origins=["localhost:9000"])


def test_token_is_the_first_segment_of_every_path_and_never_a_cookie() -> None:
    app = start_app(token="s3cret-token")
    port = app.port
    try:
        assert app.url == f"http://127.0.0.1:{port}/s3cret-token/"
        # The page under the token's path, as the printed URL, bare, or reloaded with the
        # query viser's client adds; no cookie, and no Referer naming the path.
        for path in ("/s3cret-token/", "/s3cret-token",
                     f"/s3cret-token/?websocket=ws://127.0.0.1:{port}/s3cret-token"):
            status, headers, body = http_get(port, path)
            assert status == 200 and b"<!doctype html" in body[:200].lower(), path
            assert "Set-Cookie" not in headers and headers["Referrer-Policy"] == "no-referrer"
        # viser's own file serving goes on behind the prefix.
        assert http_get(port, "/s3cret-token/missing.js")[0] == 404
        assert http_get(port, "/s3cret-token/../index.html")[0] == 404
        # The websocket URL viser's client derives from the page (no query, no final slash).
        with ViserProbe(f"ws://127.0.0.1:{port}/s3cret-token").connect() as probe:
            assert probe.widget("Seed")
        # No token, a wrong, partial or differently cased one, the token anywhere but the
        # first segment, the earlier query and cookie forms: refused.
        for path in ("/", "/index.html", "/s3cret-tokenX/", "/s3cret-toke/", "/S3CRET-TOKEN/",
                     "/x/s3cret-token/", "//s3cret-token/", "/s3cret-token%2F",
                     "/?token=s3cret-token", "/?websocket=/s3cret-token"):
            assert http_get(port, path)[0] == 403, path
        assert http_get(port, "/", {"Cookie": f"sar_viz_token_{port}=s3cret-token"})[0] == 403
        base = f"http://127.0.0.1:{port}"
        assert refused(base) and refused(base + "/wrong") and refused(base + "/?token=s3cret-token")
        assert refused(base, extra_headers={"Cookie": f"sar_viz_token_{port}=s3cret-token"})
    finally:
        app.stop()
    with pytest.raises(ValueError, match="token must be"):
        OriginPolicy("127.0.0.1", (), "a/b")


def test_origin_parsing() -> None:
    assert parse_authority("[::1]:8080") == ("::1", 8080)
    assert parse_authority("LOCALHOST:80") == ("localhost", 80)
    assert parse_authority("127.0.0.1") == ("127.0.0.1", None)
    for junk in ("", "a:b", "::1:80", "[::1", "a:99999", "x/y:1", "a b:1"):
        assert parse_authority(junk) is None, junk
    with pytest.raises(ValueError):
        OriginPolicy("127.0.0.1", ("ftp://x",))


# -- 5. merged commands, idle clients ----------------------------------------------------------


def test_merge_batch_keeps_the_last_of_each_kind_in_order() -> None:
    batch = [Reset(1), Play(), SetWeights("biped", 1, 1, 1), Reset(2), StepOnce(),
             SetWeights("quadrotor", 2, 2, 2), SetWeights("biped", 3, 3, 3), Pause(),
             SetDisplay("show_truth", False), SetDisplay("terrain_colour", "slope"),
             SetDisplay("show_truth", True), SetSpeed(3), SetSpeed(4), Reset(5),
             SetEnvironment(wind=True), SetEnvironment(wind=None),
             LoadScenario("a"), LoadScenario("b")]
    assert merge_batch(batch) == [
        Play(), StepOnce(), SetWeights("quadrotor", 2, 2, 2), SetWeights("biped", 3, 3, 3),
        Pause(), SetDisplay("terrain_colour", "slope"), SetDisplay("show_truth", True),
        SetSpeed(4), Reset(5), SetEnvironment(wind=None), LoadScenario("b")]
    assert merge_batch([]) == []


def test_two_hundred_resets_cost_a_few(app, capfd) -> None:
    resets: list[int | None] = []
    original = app.mission.reset

    def counting_reset(seed=None):
        resets.append(seed)
        return original(seed)

    app.mission.reset = counting_reset
    with ViserProbe(app.url).connect() as probe:
        probe.click("Step")
        assert wait_until(lambda: app.ticks == 1)
        for _ in range(200):
            probe.click("Reset")
        settle(app, probe)
        # viser runs callbacks on a thread pool: wait until no Reset is still on its way.
        seen = -1
        while seen != len(resets):
            seen = len(resets)
            time.sleep(0.3)
            assert app.wait_idle()
        assert app.record.step == 0
        probe.click("Step")
        assert wait_until(lambda: app.ticks == 1 and app.record.step == 1)
    assert 1 <= len(resets) <= 20, len(resets)
    assert app.record.step == 1
    assert_no_traceback(capfd.readouterr().err)


def test_a_paused_server_sends_idle_clients_nothing(app) -> None:
    with ViserProbe(app.url).connect() as probe:
        probe.click("Play")
        assert wait_until(lambda: app.ticks >= 40)
        probe.click("Pause")
        assert app.wait_idle()
        probe.read_for(1.5)  # the last status / plot refresh after the pause
        frames, n_bytes = probe.frames_received, probe.bytes_received
        probe.read_for(2.0)
        assert probe.frames_received == frames, probe.bytes_received - n_bytes
        # ...while a playing one does send the plots.
        probe.click("Play")
        probe.read_for(1.0)
        assert probe.message_types.get("GuiUpdateMessage", 0) > 0
        probe.click("Pause")


# -- 6. the process: signals, bad arguments -------------------------------------------------------


class ServeProcess:
    def __init__(self, args: list[str], *, real: bool = False) -> None:
        self.port = free_port()
        env = dict(os.environ, PYTHONUNBUFFERED="1", OPENBLAS_NUM_THREADS="1")
        if real:
            cmd = [sys.executable, "-m", "sar_viz", "serve", "--scenario", "tiny"]
        else:
            env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "tests"), env.get("PYTHONPATH", "")])
            cmd = [sys.executable, "-m", "sar_viz.app", "--backend", "fake_mission",
                   "--scenario", "fake_tiny"]
        self.proc = subprocess.Popen(
            [*cmd, "--host", "127.0.0.1", "--port", str(self.port), *args], cwd=ROOT, env=env,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.out: list[str] = []
        self.err: list[str] = []
        self.url: str | None = None
        for stream, sink in ((self.proc.stdout, self.out), (self.proc.stderr, self.err)):
            threading.Thread(target=self._read, args=(stream, sink), daemon=True).start()

    def _read(self, stream, sink: list[str]) -> None:
        for line in stream:
            sink.append(line)
            match = re.search(r"serving .* at (http://\S+)", line)
            if match:
                self.url = match.group(1)

    def wait_url(self, timeout_s: float = 120.0) -> str:
        assert wait_until(lambda: self.url is not None or self.proc.poll() is not None,
                          timeout_s), "".join(self.err)
        assert self.url is not None, "".join(self.out + self.err)
        return self.url

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


@pytest.mark.parametrize(("sig", "real"), [(signal.SIGTERM, True), (signal.SIGHUP, False)])
def test_signal_stops_serve_cleanly(sig, real) -> None:
    server = ServeProcess([], real=real)
    try:
        url = server.wait_url()
        with ViserProbe(url).connect() as probe:
            probe.click("Play")
            probe.read_for(1.0)
            server.proc.send_signal(sig)
            assert server.proc.wait(30) == 0
        err = "".join(server.err)
        assert_no_traceback(err)
        assert "server stopped" in "".join(server.out)
    finally:
        server.stop()


@pytest.mark.parametrize(("args", "message"), [
    (["--seed", str(SEED_MAX + 1)], "seed must be in"),
    (["--host", "nonexistent.invalid"], "cannot resolve"),
    (["--allow-origin", "localhost:9000"], "expected scheme://host"),
    (["--scenarios-dir", "/nonexistent/dir"], "not a directory"),
])
def test_bad_serve_arguments_are_one_line(args, message) -> None:
    cmd = [sys.executable, "-m", "sar_viz", "serve", "--scenario", "tiny", "--port", "0", *args]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode in (1, 2)
    assert message in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_both_serve_entry_points_take_the_same_options() -> None:
    """`sar-viz serve` and `python -m sar_viz.app` parse the same options with the same checks
    (one builder, `sar_viz.arguments.add_serve_arguments`)."""
    import argparse

    from sar_viz.app.__main__ import main as app_main
    from sar_viz.arguments import add_serve_arguments
    from sar_viz.cli import _parser

    argv = ["--scenario", "a", "--scenario", "b.toml", "--scenarios-dir", "d", "--seed", "5",
            "--host", "::1", "--port", "0", "--allow-origin", "http://x:1", "--token"]
    app_parser = argparse.ArgumentParser()
    add_serve_arguments(app_parser)
    ours = vars(app_parser.parse_args(argv))
    cli = vars(_parser().parse_args(["serve", *argv]))
    assert all(cli[k] == v for k, v in ours.items()), (ours, cli)
    for bad in (["--port", "70000"], ["--seed", str(SEED_MAX + 1)], ["--port", "x"]):
        with pytest.raises(SystemExit) as cli_exit:
            _parser().parse_args(["serve", *bad])
        with pytest.raises(SystemExit) as app_exit:
            app_main(bad)
        assert cli_exit.value.code == app_exit.value.code == 2


# -- the Edit folder's messages ---------------------------------------------------------------


def _upload_start(button_uuid: str, transfer: str, size: int, parts: int | None = None,
                  name: str = "x.toml") -> dict[str, Any]:
    return {"type": "FileTransferStartUpload", "source_component_uuid": button_uuid,
            "transfer_uuid": transfer, "filename": name, "mime_type": "application/toml",
            "part_count": (1 if size else 0) if parts is None else parts, "size_bytes": size}


def _upload_part(button_uuid: str, transfer: str, content: bytes) -> dict[str, Any]:
    return {"type": "FileTransferPart", "source_component_uuid": button_uuid,
            "transfer_uuid": transfer, "part_index": 0, "content": content}


def test_edit_messages_are_checked_field_by_field() -> None:
    from sar_viz.app.guard import frame_problem

    enc = msgspec.msgpack.encode
    click = {"type": "ScenePointerMessage", "event_type": "click", "ray_origin": [1.0, 2.0, 3.0],
             "ray_direction": [0.0, 0.0, -1.0], "screen_pos": [[0.5, 0.5]], "modifier": None}
    gizmo = {"type": "TransformControlsUpdateMessage", "name": "/edit/gizmo",
             "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [1.0, 2.0, 0.0], "owner": ""}
    drag = {"type": "TransformControlsDragEndMessage", "name": "/edit/gizmo", "owner": ""}
    start = _upload_start("u", "t", 10)
    part = _upload_part("u", "t", b"0123456789")
    for good in (click, gizmo, drag, start, part):
        assert frame_problem(enc(good)) is None, good["type"]
    bad_fields = [
        (click, "event_type", "rect-select"), (click, "ray_origin", [math.nan, 0, 0]),
        (click, "ray_direction", [1e300, 0, 0]), (click, "ray_origin", None),
        (click, "screen_pos", [[0.5, 0.5], [0.6, 0.6]]), (click, "screen_pos", [0.5, 0.5]),
        (click, "modifier", "meta"), (gizmo, "name", ""), (gizmo, "position", [1.0, 2.0]),
        (gizmo, "position", [math.inf, 0, 0]), (gizmo, "wxyz", "abc"), (gizmo, "owner", 7),
        (drag, "name", "x" * 300), (start, "size_bytes", 10**15), (start, "size_bytes", -1),
        (start, "part_count", 10**9), (start, "filename", "x" * 300), (start, "transfer_uuid", ""),
        (part, "part_index", 1), (part, "content", "text"), (part, "content", b"x" * 300_000),
    ]
    for message, field, value in bad_fields:
        assert frame_problem(enc(message | {field: value})) is not None, (field, value)
    assert frame_problem(enc({**click, "extra": 1})) is not None


def upload_button_uuid(probe: ViserProbe) -> str:
    return next(w.uuid for w in probe.widgets.values() if w.kind == "GuiUploadButtonMessage")


def test_uploads_are_bounded_per_connection_and_garbage_is_one_message(app, capfd) -> None:
    with ViserProbe(app.url).connect() as attacker:
        button = upload_button_uuid(attacker)
        play = attacker.widget("Play").uuid
        attacker.send(_upload_start(button, "big", 300 * 1024))  # over the limit...
        attacker.send(_upload_part(button, "big", b"x" * (300 * 1024)))
        settle(app, attacker)  # ...refused with a message, the connection kept
        assert wait_until(lambda: "at most 256 KiB" in app.editor.widgets.status.content)
        frames = [
            _upload_start(play, "t1", 10),  # a start naming another widget (Play)
            _upload_part(button, "never-started", b"0123456789"),
            _upload_start(button, "t2", 10, parts=0),  # parts do not match the size
        ]
        for frame in frames:
            attacker.send(frame)
        # Uploads left open: at most MAX_OPEN_UPLOADS per connection.
        for k in range(5):
            attacker.send(_upload_start(button, f"open{k}", 10))
        settle(app, attacker)
        gui = app.server.gui
        assert len(gui._current_file_upload_states) <= 2
        assert app.panels.play._impl.value is not None and \
            not hasattr(app.panels.play.value, "content"), "Play's value left alone"
        # A file that passes the guard is still only a scenario if the loader says so.
        mission = app.mission
        for i, content in enumerate([b"\xff\xfe\x00 not UTF-8", b"[[robots]\n"]):
            attacker.close()
            attacker.connect()
            transfer = f"garbage{i}"
            attacker.send(_upload_start(button, transfer, len(content), name="../../g.toml"))
            attacker.send(_upload_part(button, transfer, content))
            settle(app, attacker)
            assert wait_until(lambda: "g.toml:" in app.editor.status.problem)
            assert app.mission is mission
            problem = app.editor.status.problem
            assert "\n" not in problem and ("UTF-8" in problem or "TOML syntax" in problem)
            app.editor.status.problem = ""
        assert not attacker.closed
    assert_no_traceback(capfd.readouterr().err)


def test_an_uploaded_dotted_key_bomb_is_one_line_and_every_client_is_served(app, capfd) -> None:
    """`a.a. ... = 1` of 100 000 parts is 200 kB, under the upload limit; tomllib alone spent
    minutes and 9.7 GB on it in the tick thread. Bounded before tomllib sees it, it is one line
    in the Edit folder, at once, while another client's slider is answered as usual."""
    import resource

    bombs = [("bomb.toml", ".".join(["a"] * 100_000) + " = 1\n",
              "bomb.toml: line 1: expected a line of at most 100000 characters, got 200003"),
             ("short_lines.toml", "x = 1\n" + ".".join(["a"] * 40_000) + " = 1\n",
              "short_lines.toml: line 2: expected a key of at most 4 dotted parts, got 40000")]
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    mission = app.mission
    with ViserProbe(app.url).connect() as attacker, ViserProbe(app.url).connect() as other:
        button = upload_button_uuid(attacker)
        for i, (name, text, message) in enumerate(bombs):
            content = text.encode()
            assert len(content) <= 256 * 1024
            t0 = time.monotonic()
            attacker.send(_upload_start(button, f"bomb{i}", len(content), name=name))
            attacker.send(_upload_part(button, f"bomb{i}", content))
            other.set_value("alpha_t", 2.5 + i)  # another client, served meanwhile
            assert other.wait_value("alpha_t", lambda v, i=i: v == 2.5 + i, timeout_s=10.0)
            assert wait_until(lambda name=name: app.editor.status.problem.startswith(name),
                              timeout_s=10.0), app.editor.status.problem
            assert time.monotonic() - t0 < 10.0
            assert app.editor.status.problem == message
            settle(app, attacker, other)
        assert app.mission is mission and not attacker.closed and not other.closed
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before) / 1024
    assert grown_mb < 200, f"the server grew by {grown_mb:.0f} MB"
    assert_no_traceback(capfd.readouterr().err)


def test_save_typed_by_a_browser_lands_in_the_save_folder_only(tmp_path, capfd) -> None:
    """`sar-viz serve` in a project (its pyproject.toml in the working directory): a browser's
    `Save scenario` writes into the save folder only, never through a link planted there, never
    over the project's files, whatever name it types and whether it confirms overwriting."""
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "precious.toml").write_text("precious = true\n")
    project = tmp_path / "project"
    project.mkdir()
    pyproject = "[project]\nname = 'x'\n"
    (project / "pyproject.toml").write_text(pyproject)
    saves = project / "scenarios"
    saves.mkdir()
    (saves / "link.toml").symlink_to(outside / "stolen.toml")
    os.link(outside / "precious.toml", saves / "linked.toml")
    viser_app = start_app(save_dir=saves)
    refusals = {
        "../escape.toml": "'..'", str(outside / "abs.toml"): "no folders",
        "../pyproject.toml": "'..'", "pyproject.toml": "configuration file",
        "PyProject.toml": "configuration file", "link.toml": "symbolic link",
        "linked.toml": "2 hard links", "a/../../b.toml": "'..'", "x.sh": "expected a name",
        "..": "'..'"}
    try:
        with ViserProbe(viser_app.url).connect() as attacker:
            attacker.set_value("Also write on the server", True)
            for overwrite in (False, True):  # confirming changes none of the refusals
                attacker.set_value("Overwrite an existing file", overwrite)
                for name, words in refusals.items():
                    if overwrite and name not in ("pyproject.toml", "link.toml", "linked.toml"):
                        continue  # names refused before any file is looked at
                    # (one connection's messages are handled in order: the name is set
                    # before the click's callback reads it)
                    attacker.set_value("File name", name)
                    attacker.click("Save scenario")
                    settle(viser_app, attacker)
                    problem = viser_app.editor.status.problem
                    assert words in problem and "\n" not in problem, (name, problem)
                    viser_app.editor.status.problem = ""
            attacker.set_value("Overwrite an existing file", False)
            attacker.set_value("File name", "ok.toml")
            settle(viser_app, attacker)
            attacker.click("Save scenario")
            settle(viser_app, attacker)
            assert viser_app.editor.status.problem == ""
            assert "wrote ok.toml in the server's save folder scenarios/" in \
                viser_app.editor.status.note
            attacker.click("Save scenario")  # ok.toml again: exists, not confirmed
            settle(viser_app, attacker)
            assert "exists" in viser_app.editor.status.problem
        assert sorted(p.name for p in saves.iterdir()) == ["link.toml", "linked.toml", "ok.toml"]
        assert sorted(p.name for p in project.iterdir()) == ["pyproject.toml", "scenarios"]
        assert (project / "pyproject.toml").read_text() == pyproject
        assert (outside / "precious.toml").read_text() == "precious = true\n"
        assert sorted(p.name for p in outside.iterdir()) == ["precious.toml"]
        assert not (tmp_path / "escape.toml").exists()
        from sar_viz.cli import main as sar_viz_main

        assert sar_viz_main(["check", str(saves / "ok.toml")]) == 0, "sar-viz check accepts it"
    finally:
        viser_app.stop()
    assert_no_traceback(capfd.readouterr().err)


def test_racing_callbacks_enqueue_the_widgets_last_value() -> None:
    """viser runs callbacks on 32 threads: the callback of an older update (wind True) may be
    slow, and the callback of a newer one (False) may run meanwhile. The command enqueued last
    must be built from the newest value (the flake this caught: the GUI showed the wind off while
    the mission had it on)."""
    from sar_viz.app.commands import send_current

    widget = {"wind": True}
    queue: list[bool] = []
    reading = threading.Event()
    release = threading.Event()

    def slow_read() -> bool:  # the older callback, descheduled while it reads
        value = widget["wind"]
        reading.set()
        release.wait(5.0)
        return value

    older = threading.Thread(target=send_current, args=(queue.append, slow_read))
    older.start()
    assert reading.wait(5.0)
    widget["wind"] = False  # the newer update lands, and its callback runs
    newer = threading.Thread(target=send_current,
                             args=(queue.append, lambda: widget["wind"]))
    newer.start()
    time.sleep(0.05)
    release.set()
    older.join(5.0)
    newer.join(5.0)
    assert queue == [True, False]
