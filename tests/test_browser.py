"""The real server in a real headless Chromium (Playwright, sync API).

A `sar-viz serve` subprocess on 127.0.0.1 and a free port; the page is checked through what a
user sees (GUI text, the Status panel) and through the viewer's own scene state, which viser's
client exposes for end-to-end tests (`window.__viserSceneTree`, `window.__viserMutable`).

By default the server is `python -m sar_viz serve --scenario tiny` (the real mission). With
SAR_VIZ_BROWSER_BACKEND=fake it is `python -m sar_viz.app --backend fake_mission` instead (the
app's fake mission, e.g. while the real one is broken).
"""

from __future__ import annotations

import http.server
import os
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import msgspec
import pytest
from processes import alive, children_running

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "test-artifacts"
CHROMIUM = next((p for p in ("/usr/bin/chromium", shutil.which("chromium"),
                             shutil.which("chromium-browser")) if p and os.path.exists(p)), None)
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run"]
STARTUP_TIMEOUT_S = 120.0

# CI (.ci/run) installs Debian's chromium and sets SAR_VIZ_REQUIRE_BROWSER=1: there a missing
# browser or Playwright is a failure, never a silent skip.
REQUIRED = os.environ.get("SAR_VIZ_REQUIRE_BROWSER") == "1"
if CHROMIUM is None:
    reason = "no chromium executable (looked for /usr/bin/chromium and chromium on PATH)"
    if REQUIRED:
        raise RuntimeError(f"SAR_VIZ_REQUIRE_BROWSER=1 but {reason}")
    pytest.skip(reason, allow_module_level=True)

if REQUIRED:
    from playwright import sync_api
else:
    sync_api = pytest.importorskip("playwright.sync_api")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def server_command(port: int, backend: str | None = None, scenario: str | None = None,
                   python: str = sys.executable) -> tuple[list[str], dict[str, str]]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if (backend or os.environ.get("SAR_VIZ_BROWSER_BACKEND")) == "fake":
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "tests"), env.get("PYTHONPATH", "")])
        return ([sys.executable, "-m", "sar_viz.app", "--backend", "fake_mission",
                 "--scenario", scenario or "fake_tiny", "--host", "127.0.0.1",
                 "--port", str(port)], env)
    if python != sys.executable:  # another environment (the plugin's): its own packages only
        env = {k: v for k, v in env.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return ([python, "-m", "sar_viz", "serve", "--scenario", scenario or "tiny",
             "--host", "127.0.0.1", "--port", str(port)], env)


class ServerProcess:
    def __init__(self, extra_args: tuple[str, ...] = (), backend: str | None = None,
                 scenario: str | None = None, python: str = sys.executable) -> None:
        self.port = free_port()
        cmd, env = server_command(self.port, backend, scenario, python)
        cmd += list(extra_args)
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.output: list[str] = []
        self.url: str | None = None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line)
            match = re.search(r"serving .* at (http://\S+)", line)
            if match:
                self.url = match.group(1)

    def log(self) -> str:
        return "".join(self.output)[-4000:]

    def wait_ready(self) -> str:
        """The printed URL, once it answers HTTP (viser may move to another port if taken)."""
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                pytest.fail(f"server exited with {self.proc.returncode}:\n{self.log()}")
            if self.url is not None:
                try:
                    with urllib.request.urlopen(self.url, timeout=2) as response:
                        if response.status == 200:
                            return self.url
                except OSError:
                    pass
            time.sleep(0.1)
        pytest.fail(f"server did not come up in {STARTUP_TIMEOUT_S} s:\n{self.log()}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


@pytest.fixture(scope="class")
def server() -> Iterator[ServerProcess]:
    proc = ServerProcess()
    try:
        proc.wait_ready()
        yield proc
    finally:
        proc.kill()


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with sync_api.sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture(autouse=True)
def close_what_the_test_opened(browser) -> Iterator[None]:
    """Close every browser context (and so page) a test opened, passed or failed.

    A page left open after its server stopped keeps trying to reconnect and redraws in software
    all the while: one such page takes a whole core of a headless Chromium (measured: 1.07
    cores, against 0.15 for an open page of a live, paused server). A CI run on a 2-core host
    had three of them, and the last tests' pages then took over 60 s to draw their panels.
    Pages of class-scoped fixtures are older than the test and stay open."""
    before = set(map(id, browser.contexts))
    yield
    for context in browser.contexts:
        if id(context) not in before:
            context.close()


class SentButtons:
    """The GUI buttons a page's clicks reached the server with: the uuid of every
    `GuiUpdateMessage` the page sent over viser's websocket (msgpack frames).

    It tells a click the browser never delivered from one the app received and ignored: on a
    loaded machine the panel may reflow between Playwright's stability check and its pointer
    events (the Status folder grows while a mission plays), and the click then lands beside
    the button and sends nothing."""

    def __init__(self, page) -> None:
        self.uuids: list[str] = []
        page.on("websocket", lambda ws: ws.on("framesent", self._on_frame))

    def _on_frame(self, payload: object) -> None:
        if not isinstance(payload, bytes):
            return
        try:
            message = msgspec.msgpack.decode(payload)
        except msgspec.DecodeError:
            return
        for m in message if isinstance(message, list) else [message]:
            if isinstance(m, dict) and m.get("type") == "GuiUpdateMessage":
                self.uuids.append(str(m.get("uuid")))


_SENT_BUTTONS: dict[int, SentButtons] = {}


def click_button(page, label: str, attempts: int = 3) -> None:
    """Click the GUI button `label` as a user does, until its message has left the browser.

    Only a click that sent nothing is repeated (a user whose click missed clicks again): once
    the message is on its way, what the server does with it is what the calling test checks,
    so a Pause the app drops still fails the test."""
    target = page.get_by_text(label, exact=True)
    uuid = target.locator("xpath=ancestor-or-self::button").get_attribute("id")
    sent = _SENT_BUTTONS[id(page)]
    for _ in range(attempts):
        before = sent.uuids.count(uuid)
        target.click()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if sent.uuids.count(uuid) > before:
                return
            page.wait_for_timeout(100)  # (Playwright delivers the page's events meanwhile)
    pytest.fail(f"{attempts} clicks on {label!r} sent nothing to the server")


def serve_html(body: bytes, seen: list[tuple[str, str, str]] | None = None
               ) -> http.server.ThreadingHTTPServer:
    """Another local web server, on 127.0.0.1 and a free port, answering every GET with the
    page `body`; each request's (path, Cookie, Referer) is appended to `seen`. The caller
    shuts it down."""

    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            if seen is not None:
                seen.append((self.path, self.headers.get("Cookie", ""),
                             self.headers.get("Referer", "")))
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    html = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=html.serve_forever, daemon=True).start()
    return html


def open_page(browser, url: str, context=None, viewport: tuple[int, int] = (960, 640)):
    """A new page of `browser` (in its own context unless `context` is given) showing `url`,
    once the server has registered it."""
    page = (context.new_page() if context is not None
            else browser.new_page(viewport={"width": viewport[0], "height": viewport[1]}))
    _SENT_BUTTONS[id(page)] = SentButtons(page)
    page.goto(url)
    page.get_by_text("Play", exact=True).wait_for(timeout=60_000)
    # viser runs a browser's GUI callbacks only once it has registered the client (after its
    # first camera message); the Status panel's client count says when that happened.
    page.wait_for_function(
        "() => /[1-9]\\d* browsers? connected/.test(document.body.innerText)",
        timeout=60_000, polling=250)
    return page


@pytest.fixture(scope="class")
def page(server: ServerProcess, browser) -> Iterator[object]:
    page = open_page(browser, server.wait_ready())
    yield page
    page.close()


def slider_box(page, label: str):
    """The number box of the slider labelled `label` (typing there moves the slider)."""
    return page.locator(f"xpath=//label[normalize-space()='{label}']"
                        "/ancestor::div[contains(@class,'mantine-Flex-root')][1]"
                        "//input[@inputmode='decimal']")


def status_step(page) -> int:
    text = page.locator("text=/Step \\d+/").first.inner_text()
    return int(re.search(r"Step (\d+)", text).group(1))


def node_position(page, name: str) -> list[float] | None:
    return page.evaluate(
        "(name) => { const p = window.__viserMutable.nodePoseData[name];"
        " return p ? p.position : null; }", name)


def subject_row(page, subject_id: str) -> list[str] | None:
    rows = page.evaluate(
        "() => [...document.querySelectorAll('table tr')]"
        ".map(tr => [...tr.cells].map(c => c.innerText.trim()))")
    return next((r for r in rows if r and r[0] == subject_id), None)


ROBOT_NODES = ("/robots/biped_0", "/robots/biped_1", "/robots/quad_0", "/robots/quad_1")


def step_until(page, target: int) -> None:
    """Click Step until the Status panel shows step `target` (one step per click)."""
    while (now := status_step(page)) < target:
        page.get_by_text("Step", exact=True).click()
        page.wait_for_function(
            "(n) => { const m = /Step (\\d+)/.exec(document.body.innerText);"
            " return m !== null && Number(m[1]) > n; }", arg=now, timeout=30_000, polling=100)


# -- the scene a person reads at a glance --------------------------------------------------------

SCREEN_JS = """
(args) => {
  // Where a point (viser world coordinates, in the frame of node `args.name`) is drawn.
  const m = window.__viserMutable;
  const o = m.nodeRefFromName[args.name];
  if (!o || !m.camera || !m.canvas) return null;
  o.updateWorldMatrix(true, false);
  const v = new o.position.constructor(args.x || 0, args.y || 0, args.z || 0);
  o.localToWorld(v);
  v.project(m.camera);
  const r = m.canvas.getBoundingClientRect();
  return {px: r.left + (v.x + 1) / 2 * r.width, py: r.top + (1 - v.y) / 2 * r.height,
          x: v.x, y: v.y, z: v.z, width: r.width, height: r.height};
}
"""


def screen_point(page, name: str, x: float = 0.0, y: float = 0.0, z: float = 0.0):
    return page.evaluate(SCREEN_JS, {"name": name, "x": x, "y": y, "z": z})


def automaton_marks(page) -> dict[str, dict[str, object]]:
    """Per subject drawn in the Automata panel: its state nodes and the marked one."""
    return page.evaluate(
        "() => Object.fromEntries([...document.querySelectorAll("
        "'.automaton-block > svg.automaton')].map(svg => [svg.dataset.subject, {"
        " states: [...svg.querySelectorAll('g.state')].map(g => Number(g.dataset.state)),"
        " current: [...svg.querySelectorAll('g.state.current')]"
        ".map(g => Number(g.dataset.state))}]))")


def expected_states() -> dict[str, int]:
    """Number of states of each subject's minimal automaton, compiled here from the formulas."""
    from sar_viz.config import DEFAULT_FORMULAS
    from sar_viz.supervisor.scltl import compile_scltl

    return {sid: len(compile_scltl(DEFAULT_FORMULAS[sid]).states) for sid in ("S1", "S2")}


def status_state(page, subject_id: str) -> int | None:
    row = subject_row(page, subject_id)
    return int(row[2].lstrip("q")) if row else None


def _map_corners_on_screen(page, size_m: tuple[float, float]) -> list[dict[str, float]]:
    return [screen_point(page, "/map/boundary", x, y, 0.0)
            for x in (0.0, size_m[0]) for y in (0.0, size_m[1])]


def _assert_framed(page, size_m: tuple[float, float]) -> None:
    # The left edge of viser's control panel (the scroll area holding the Play button).
    panel = page.evaluate(
        "() => { const b = [...document.querySelectorAll('button')]"
        ".find(b => b.innerText.trim() === 'Play');"
        " const e = b && b.closest('.mantine-ScrollArea-root');"
        " return e ? e.getBoundingClientRect().left : window.innerWidth; }")
    corners = _map_corners_on_screen(page, size_m)
    assert all(c is not None for c in corners), corners
    xs = [c["px"] for c in corners]
    ys = [c["py"] for c in corners]
    width, height = corners[0]["width"], corners[0]["height"]
    assert min(xs) >= 0 and max(xs) <= min(width, panel), (xs, panel)
    assert min(ys) >= 0 and max(ys) <= height, ys
    # Readable: the map covers a good part of the free view, not a speck in the distance.
    assert (max(xs) - min(xs)) > 0.5 * panel or (max(ys) - min(ys)) > 0.5 * height, (xs, ys)


class TestOneLiveServer:
    """The tests that share one `sar-viz serve` and one page of it. The fixtures are
    class-scoped, so that page is closed once these tests are done: an open page of a paused
    server still takes ~0.15 of a core in a headless Chromium, which the later tests need."""

    def test_gui_and_robot_nodes_render(self, page) -> None:
        for label in ("Play", "Pause", "Step", "Reset"):
            assert page.get_by_text(label, exact=True).first.is_visible()
        page.wait_for_function(
            "() => window.__viserSceneTree &&"
            " '/robots/biped_0' in window.__viserSceneTree.getState()", timeout=30_000, polling=250)
        nodes = set(page.evaluate("() => Object.keys(window.__viserSceneTree.getState())"))
        robots = {n for n in nodes if re.fullmatch(r"/robots/[^/]+", n)}
        assert {"/robots/biped_0", "/robots/biped_1", "/robots/quad_0", "/robots/quad_1"} <= robots
        for child in ("body", "label"):
            assert f"/robots/biped_0/{child}" in nodes
        assert {"/terrain/estimate", "/terrain/truth", "/candidates/scores", "/subjects/S1",
                "/candidates/chosen/quad_0"} <= nodes
        assert node_position(page, "/robots/biped_0") is not None


    def test_play_moves_robots_and_counts_steps(self, page) -> None:
        start_step = status_step(page)
        start_pos = node_position(page, "/robots/quad_0")
        click_button(page, "Play")
        _wait_step(page, start_step + 5, timeout_ms=60_000)
        moved = node_position(page, "/robots/quad_0")
        assert moved is not None and start_pos is not None
        assert max(abs(a - b) for a, b in zip(moved, start_pos, strict=True)) > 0.05

        ARTIFACTS.mkdir(exist_ok=True)
        shot = ARTIFACTS / "browser_scene.png"
        page.screenshot(path=str(shot))
        # The 3D view really rendered: its pixels are far from uniform (a blank or failed WebGL
        # canvas is one colour).
        from PIL import Image

        image = Image.open(shot).convert("RGB").crop((0, 0, 850, 800)).resize((250, 225))
        assert len(set(image.get_flattened_data())) > 200


    def test_wind_toggle_shows_in_status(self, page) -> None:
        row = subject_row(page, "S1")
        assert row is not None and row[4] == "no", row
        page.get_by_text("Wind (O_E1)", exact=True).click()
        # Applied between steps; a subject already being carried keeps its last environment, so
        # accept either wind at S1 or S1 already on its way / delivered.
        page.wait_for_function(
            "() => { const r = [...document.querySelectorAll('table tr')]"
            ".map(tr => [...tr.cells].map(c => c.innerText.trim())).find(r => r[0] === 'S1');"
            " return r && (r[4] === 'yes' || /carried|rescued/.test(r[1])); }",
            timeout=60_000, polling=250)
        click_button(page, "Pause")


    def test_second_browser_sees_the_same_mission(self, server: ServerProcess, browser,
                                                  page) -> None:
        """A second browser shows the mission the first one drives: the same step and every robot
        at the same place."""
        click_button(page, "Pause")
        other = open_page(browser, server.wait_ready())
        try:
            other.wait_for_function("() => /2 browsers connected/.test(document.body.innerText)",
                                    timeout=30_000, polling=250)
            step = status_step(page) + 1
            page.get_by_text("Step", exact=True).click()  # one more step, seen by both
            robots = ("/robots/biped_0", "/robots/biped_1", "/robots/quad_0", "/robots/quad_1")
            for view in (page, other):
                view.wait_for_function(
                    "(n) => { const m = /Step (\\d+)/.exec(document.body.innerText);"
                    " return m !== null && Number(m[1]) === n; }",
                    arg=step, timeout=30_000, polling=250)
            for name in robots:
                other.wait_for_function("(name) => !!window.__viserMutable.nodePoseData[name]",
                                        arg=name, timeout=30_000, polling=250)
            first = {name: node_position(page, name) for name in robots}
            second = {name: node_position(other, name) for name in robots}
            assert all(p is not None for p in first.values()), first
            assert first == second
        finally:
            other.close()


    def test_a_page_from_another_origin_cannot_connect(self, server: ServerProcess,
                                                       browser) -> None:
        # A page from another local origin opens a websocket to our server, as a malicious page
        # (or one of the researcher's other local tools) would. It is served from loopback: Chromium
        # itself keeps public pages from reaching loopback, so only a local page tests our check.
        import viser

        evil_server = serve_html(b"<html><body>another origin</body></html>")
        evil = f"http://localhost:{evil_server.server_address[1]}"
        ws_url = server.wait_ready().replace("http://", "ws://")
        page = browser.new_page()
        try:
            page.goto(f"{evil}/")
            outcome = page.evaluate(
                """([wsUrl, protocol]) => new Promise((resolve) => {
                     const ws = new WebSocket(wsUrl, [protocol]);
                     ws.onopen = () => { ws.close(); resolve("open"); };
                     ws.onerror = () => resolve("refused");
                     setTimeout(() => resolve("timeout"), 10000);
                   })""", [ws_url, f"viser-v{viser.__version__}"])
            assert outcome == "refused"
        finally:
            page.close()
            evil_server.shutdown()
            evil_server.server_close()
        # ...refused by the server (403), not by the browser.
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and f"Origin '{evil}'" not in server.log():
            time.sleep(0.1)
        assert re.search(f"refused a request .*Origin '{evil}'", server.log()), server.log()


    def test_plot_axes_count_steps_not_dates(self, page) -> None:
        page.wait_for_function(
            "() => window.__viserTestpoints && window.__viserTestpoints.uplots &&"
            " Object.keys(window.__viserTestpoints.uplots).length >= 2", timeout=30_000)
        charts = page.evaluate(
            "() => Object.values(window.__viserTestpoints.uplots).map(({chart}) => ({"
            " time: chart.scales.x.time, xlabel: chart.axes[0].label,"
            " ticks: chart.axes[0]._values || [], n: chart.data[0].length,"
            " labels: chart.series.map(s => s.label)}))")
        assert charts
        for c in charts:
            assert c["time"] is False and c["xlabel"] == "step", c
            assert c["ticks"], c
            for tick in c["ticks"]:
                assert re.fullmatch(r"-?[\d,.]+", str(tick)), c  # no "1/1/70", no "12:00am"
            assert "t [s]" in c["labels"], c
        # Hovering shows the step and the time in seconds in the plot's legend.
        text = page.evaluate(
            "() => { const {chart} = Object.values(window.__viserTestpoints.uplots)[0];"
            " chart.setCursor({left: chart.bbox.width / devicePixelRatio * 0.8, top: 10});"
            " return chart.root.querySelector('.u-legend').innerText; }")
        assert re.search(r"step\s*:?\s*\d+", text), text
        assert re.search(r"t \[s\]\s*:?\s*[\d.]+", text), text
        assert not re.search(r"\d+/\d+/\d+|am|pm", text), text


    def test_legend_shows_colour_bars_with_units(self, page) -> None:
        def bars():
            return page.evaluate(
                "() => [...document.querySelectorAll('.scene-legend .colour-bar')].map(b => ({"
                " layer: b.dataset.layer, title: b.querySelector('.title').innerText,"
                " lo: b.querySelector('.lo').innerText, hi: b.querySelector('.hi').innerText}))")

        page.wait_for_function("() => document.querySelector('.scene-legend .colour-bar')",
                               timeout=30_000)
        first = {b["layer"]: b for b in bars()}
        assert "Belief" in first["belief"]["title"] and "[-]" in first["belief"]["title"], first
        assert (first["belief"]["lo"], first["belief"]["hi"]) == ("0", "1")
        assert "Candidate scores" in first["candidate_scores"]["title"]
        choose(page, "Terrain colour", "std")
        page.wait_for_function(
            "() => document.querySelector('.scene-legend .colour-bar[data-layer=terrain_std]')",
            timeout=30_000)
        std = {b["layer"]: b for b in bars()}["terrain_std"]
        assert "Terrain std" in std["title"] and "[m]" in std["title"], std
        choose(page, "Terrain colour", "belief")
        page.wait_for_function(
            "() => document.querySelector('.scene-legend .colour-bar[data-layer=belief]')",
            timeout=30_000)


    def test_automaton_drawings_follow_the_automata(self, page) -> None:
        expected = expected_states()
        click_button(page, "Pause")
        page.get_by_text("Reset", exact=True).click()
        page.wait_for_function("() => /Step 0\\b/.test(document.body.innerText)", timeout=60_000)
        page.wait_for_function(
            "() => document.querySelectorAll('.automaton-block > svg.automaton').length >= 2",
            timeout=30_000)
        marks = automaton_marks(page)
        for sid, n in expected.items():
            assert sorted(marks[sid]["states"]) == list(range(n)), marks
            assert marks[sid]["current"] == [0], marks  # the initial state, after the reset

        # Reset gave the scenario's own settings back (the wind unchecked): check it, so a found S1
        # goes to q2 (bipeds rescue); unchecking the wind before the bipeds pick it up steps it to
        # q1 (the quadrotor's turn), and the drawing follows each step.
        wind = page.get_by_role("checkbox", name="Wind (O_E1)")
        assert not wind.is_checked()
        page.get_by_text("Wind (O_E1)", exact=True).click()
        click_button(page, "Play")
        page.wait_for_function(
            "() => { const svg = document.querySelector("
            "'.automaton-block > svg.automaton[data-subject=S1]');"
            " return svg && svg.dataset.current !== '0'; }", timeout=120_000, polling=200)
        marks = automaton_marks(page)
        assert marks["S1"]["current"] == [2], marks  # found & wind & !untraversable
        page.get_by_text("Wind (O_E1)", exact=True).click()
        page.wait_for_function(
            "() => { const svg = document.querySelector("
            "'.automaton-block > svg.automaton[data-subject=S1]');"
            " return svg && svg.dataset.current === '1'; }", timeout=60_000, polling=200)
        # ...and the edge it took is the highlighted one.
        taken = page.evaluate(
            "() => [...document.querySelectorAll("
            "'.automaton-block > svg.automaton[data-subject=S1] g.edge.taken')]"
            ".map(g => [g.dataset.src, g.dataset.dst])")
        assert taken == [["2", "1"]], taken
        click_button(page, "Pause")
        # Drawing and Status table agree once the table catches up (it refreshes at 4 Hz).
        page.wait_for_function(
            "() => { const svg = document.querySelector("
            "'.automaton-block > svg.automaton[data-subject=S1]');"
            " const r = [...document.querySelectorAll('table tr')].map(tr => [...tr.cells]"
            ".map(c => c.innerText.trim())).find(r => r[0] === 'S1');"
            " return svg && r && r[2] === 'q' + svg.dataset.current; }", timeout=30_000)
        for sid in expected:
            assert automaton_marks(page)[sid]["current"] == [status_state(page, sid)]


    def test_click_robot_and_subject_show_details(self, page) -> None:
        click_button(page, "Pause")
        time.sleep(1.0)
        where = screen_point(page, "/robots/quad_0/body")
        assert where is not None and abs(where["x"]) < 1 and abs(where["y"]) < 1, where
        page.mouse.click(where["px"], where["py"])
        page.wait_for_function(
            "() => document.querySelector('.selection[data-kind=robot][data-id=quad_0]')",
            timeout=30_000)
        text = page.locator(".selection").first.inner_text()
        for word in ("task", "target", "score of target", "MPC plan cost"):
            assert word in text, text
        # A subject being carried hangs between its bipeds, which may hide it: click one that is
        # not, trying each in turn.
        for sid in sorted(expected_states(), key=lambda k: subject_row(page, k)[1] == "carried"):
            where = screen_point(page, f"/subjects/{sid}")
            page.mouse.click(where["px"], where["py"])
            try:
                page.wait_for_function(
                    f"() => document.querySelector('.selection[data-kind=subject][data-id={sid}]"
                    " svg.automaton')", timeout=10_000)
                break
            except sync_api.TimeoutError:
                continue
        else:
            page.screenshot(path=str(ARTIFACTS / "browser_click_failed.png"))
            pytest.fail("clicking a subject did not select it")
        text = page.locator(".selection").first.inner_text()
        assert "status" in text and "automaton" in text, text
        page.get_by_text("Clear selection", exact=True).click()
        page.wait_for_function("() => !document.querySelector('.selection')", timeout=30_000)


    def test_follow_keeps_the_robot_in_view(self, page) -> None:
        # From a fresh start: the module's earlier tests may have run tiny's mission to its end
        # (81 steps), and a complete mission does not play.
        page.get_by_text("Reset", exact=True).click()
        page.wait_for_function("() => /Step 0\\b/.test(document.body.innerText)", timeout=60_000,
                               polling=250)
        page.get_by_label("Follow").first.click()
        page.get_by_role("option", name="quad_0", exact=True).click()
        click_button(page, "Play")
        start = status_step(page)
        page.wait_for_function(
            f"() => {{ const m = document.body.innerText.match(/Step (\\d+)/);"
            f" return m && Number(m[1]) >= {start + 4}; }}", timeout=60_000, polling=250)
        # The camera keeps quad_0 at the middle of the view while it flies.
        for _ in range(3):
            time.sleep(0.7)
            p = screen_point(page, "/robots/quad_0")
            assert p is not None and abs(p["x"]) < 0.2 and abs(p["y"]) < 0.2, p
        click_button(page, "Pause")
        page.get_by_label("Follow").first.click()
        page.get_by_role("option", name="none", exact=True).click()

        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "browser_scene_follow.png"))


    def test_opening_view_frames_the_whole_map(self, server: ServerProcess, browser) -> None:
        other = browser.new_page(viewport={"width": 1280, "height": 800})
        try:
            other.goto(server.wait_ready())
            other.get_by_text("Play", exact=True).wait_for(timeout=60_000)
            other.wait_for_function("() => window.__viserMutable && window.__viserMutable.camera &&"
                                    " window.__viserMutable.nodeRefFromName['/map/boundary']",
                                    timeout=60_000)
            time.sleep(1.5)
            size = (20.0, 20.0) if os.environ.get("SAR_VIZ_BROWSER_BACKEND") == "fake" else (
                10.0, 10.0)
            _assert_framed(other, size)
        finally:
            other.close()



def test_reset_gives_the_mission_a_fresh_server_gives(browser) -> None:
    """Reset after 30 steps, then 30 steps, puts every robot where a fresh server's first 30
    steps put it, to the bit (a Reset is a fresh start: docs/gui.md). The defect this guards
    against (the GUI re-sending its defaults at step 1 after a Reset) showed from step 2 on."""
    steered, fresh = ServerProcess(), ServerProcess()
    try:
        a = open_page(browser, steered.wait_ready())
        b = open_page(browser, fresh.wait_ready())
        click_button(a, "Pause")
        step_until(a, 30)
        a.get_by_text("Reset", exact=True).click()
        a.wait_for_function("() => /Step 0\\b/.test(document.body.innerText)",
                            timeout=30_000, polling=100)
        step_until(a, 30)
        step_until(b, 30)
        assert status_step(a) == status_step(b) == 30
        after_reset = {n: node_position(a, n) for n in ROBOT_NODES}
        assert after_reset == {n: node_position(b, n) for n in ROBOT_NODES}
        assert all(p is not None for p in after_reset.values())
    finally:
        steered.kill()
        fresh.kill()


def test_token_url_works_and_is_needed(browser) -> None:
    proc = ServerProcess(("--token",), backend="fake")
    try:
        url = proc.wait_ready()
        token = url.split("/")[3]
        assert url.endswith(f"/{token}/") and len(token) >= 20
        page = open_page(browser, url)  # the page, then its websocket, both under the token
        page.close()
        stranger = browser.new_context()  # no token
        try:
            response = stranger.new_page().goto(url.replace(f"/{token}/", "/"))
            assert response is not None and response.status == 403
        finally:
            stranger.close()
    finally:
        proc.kill()


def test_the_token_reaches_no_other_port(browser) -> None:
    """Cookies are per host, not per port: a token kept in one would reach every other server
    on 127.0.0.1 (another user's, too) with each request this browser makes to it."""
    seen: list[tuple[str, str, str]] = []  # (path, Cookie, Referer) of each request
    other = serve_html(b"<html><body>another local server</body></html>", seen)
    other_url = f"http://127.0.0.1:{other.server_address[1]}"
    proc = ServerProcess(("--token",), backend="fake")
    try:
        url = proc.wait_ready()
        token = url.split("/")[3]
        context = browser.new_context(viewport={"width": 960, "height": 640})
        page = open_page(browser, url, context)
        try:
            # The page works: a step is taken and shown.
            step_until(page, status_step(page) + 1)
            # The page itself asks the other port (credentials included, as a link or an image
            # would), and a new tab of the same browser opens it.
            page.evaluate("(u) => fetch(u + '/from-page', {credentials: 'include',"
                          " mode: 'no-cors'})", other_url)
            tab = context.new_page()
            tab.goto(f"{other_url}/new-tab")
            tab.close()
            assert {path for path, _, _ in seen} >= {"/from-page", "/new-tab"}, seen
            for path, cookie, referer in seen:
                assert "sar_viz" not in cookie and token not in cookie, (path, cookie)
                assert token not in referer, (path, referer)
            assert not [c for c in context.cookies() if token in c["value"]]
            # ...and the page still steers the mission.
            step_until(page, status_step(page) + 1)
        finally:
            context.close()
    finally:
        proc.kill()
        other.shutdown()
        other.server_close()


def test_opening_view_frames_a_100_m_map(browser) -> None:
    big = ServerProcess(backend="fake", scenario="fake_large")
    try:
        url = big.wait_ready()
        other = browser.new_page(viewport={"width": 1280, "height": 800})
        try:
            other.goto(url)
            other.get_by_text("Play", exact=True).wait_for(timeout=60_000)
            other.wait_for_function(
                "() => window.__viserMutable && window.__viserMutable.camera &&"
                " window.__viserMutable.nodeRefFromName['/map/boundary']", timeout=60_000)
            time.sleep(1.5)
            _assert_framed(other, (100.0, 100.0))
            ARTIFACTS.mkdir(exist_ok=True)
            other.screenshot(path=str(ARTIFACTS / "browser_scene_100m.png"))
        finally:
            other.close()
    finally:
        big.kill()


# -- a first-time user's window: 1600 x 1000 ---------------------------------------------------

WIDE = (1600, 1000)
"""The window a first-time user tried the GUI in."""


def _wait_step(page, target: int, timeout_ms: int = 120_000) -> None:
    page.wait_for_function(
        f"() => {{ const m = document.body.innerText.match(/Step (\\d+)/);"
        f" return m && Number(m[1]) >= {target}; }}", timeout=timeout_ms, polling=250)


TABLES_JS = """() => [...document.querySelectorAll('.status-table')].map(box => {
  const panel = box.closest('.mantine-ScrollArea-root').getBoundingClientRect();
  const rows = [...box.querySelectorAll('tr')];
  const last = () => rows.map(r => r.cells[r.cells.length - 1].getBoundingClientRect());
  const inBox = () => { const b = box.getBoundingClientRect();
    return last().every(c => c.left >= b.left - 1 && c.right <= b.right + 1); };
  const visible = inBox();
  const overflow = getComputedStyle(box).overflowX;
  box.scrollLeft = box.scrollWidth;  // what a user's sideways scroll reaches
  const reached = inBox();
  box.scrollLeft = 0;
  const b = box.getBoundingClientRect();
  return {name: box.dataset.table, visible, reached, overflow,
          scrolls: box.scrollWidth > box.clientWidth,
          inPanel: b.left >= panel.left && b.right <= panel.right,
          lineHeights: [...box.querySelectorAll('td')].map(td => td.getBoundingClientRect().height),
          lastHeader: rows[0].cells[rows[0].cells.length - 1].innerText.trim()};
})"""


def test_status_panel_fits_a_1600_px_window(browser) -> None:
    """paper_default after some steps in a 1600 x 1000 window: every Status table's last
    column is in view or a sideways scroll away, no cell wraps, the achieved steps per second
    is shown while playing, the slope plot's axis label is not cut off, and a click on a robot
    opens the Selected folder in view."""
    srv = ServerProcess(scenario="paper_default")
    try:
        page = open_page(browser, srv.wait_ready(), viewport=WIDE)
        # 2 steps/s: paper_default completes at step 188, and at the default 5 steps/s a
        # starved host's page (slow to draw, slow to click) let it finish before the Pause
        # (the status then says "complete", never "paused": CI saw it twice).
        box = slider_box(page, "Steps per second")
        box.fill("2")
        box.press("Enter")
        click_button(page, "Play")
        start = status_step(page)
        _wait_step(page, start + 6)
        page.wait_for_function(
            "() => /playing at [\\d.]+ steps\\/s achieved \\(2 chosen\\)/"
            ".test(document.body.innerText)", timeout=60_000, polling=250)
        ARTIFACTS.mkdir(exist_ok=True)
        _close_notifications(page)
        _folder_screenshot(page, "Status", ARTIFACTS / "browser_status_1600.png")
        click_button(page, "Pause")
        # The server's own word first (a second client, as another tab would see it): the
        # Pause was applied. A starved software renderer may still be drawing older steps,
        # so the page gets longer to show it; it must, all the same.
        from sar_viz.app.bench.probe import ViserProbe

        with ViserProbe(srv.url).connect() as probe:
            said = probe.read_until(
                lambda: probe.markdown_containing("paused (2 steps/s chosen)") is not None,
                timeout_s=60)
            assert said, ("the mission completed before the Pause"
                          if probe.markdown_containing("complete") else "the server never paused")
        page.wait_for_function("() => /paused \\(2 steps\\/s chosen\\)/"
                               ".test(document.body.innerText)", timeout=120_000)
        tables = page.evaluate(TABLES_JS)
        assert {t["name"] for t in tables} >= {"subjects", "tasks"}, tables
        for t in tables:
            assert t["inPanel"], t
            assert t["visible"] or (t["overflow"] in ("auto", "scroll") and t["scrolls"]
                                    and t["reached"]), t
            assert max(t["lineHeights"]) < 2 * 12 + 4, t  # one line per cell: nothing wraps
        assert {t["name"]: t["lastHeader"] for t in tables}.get("subjects") == "waits for"
        # The slope plot's y label fits its plot (uPlot clips what does not).
        fits = page.evaluate(
            "() => Object.values(window.__viserTestpoints.uplots).map(({chart}) => {"
            " const root = chart.root.getBoundingClientRect();"
            " return [...chart.root.querySelectorAll('.u-axis .u-label')].map(l => {"
            " const r = l.getBoundingClientRect(); const a = l.closest('.u-axis')"
            ".getBoundingClientRect(); return r.top >= a.top - 1 && r.bottom <= a.bottom + 1; });"
            " })")
        assert fits and all(all(f) for f in fits), fits
        # A click on a robot opens the Selected folder where the user looks: in the window.
        # (Another object may stand in front of a robot: try each in turn.)
        for rid in ("quad_0", "quad_1", "biped_0", "biped_1"):
            where = screen_point(page, f"/robots/{rid}/body")
            page.mouse.click(where["px"], where["py"])
            try:
                page.wait_for_function(
                    "() => document.querySelector('.selection[data-kind=robot]')",
                    timeout=10_000)
                break
            except sync_api.TimeoutError:
                continue
        else:
            pytest.fail("clicking a robot did not select it")
        box = page.evaluate("() => { const r = document.querySelector('.selection')"
                            ".getBoundingClientRect(); return [r.top, r.bottom]; }")
        assert 0 <= box[0] and box[1] <= WIDE[1], box
        page.get_by_text("Clear selection", exact=True).click()
        page.wait_for_function("() => !document.querySelector('.selection')", timeout=30_000)
        page.close()
    finally:
        srv.kill()


def _close_notifications(page) -> None:
    """Close viser's notices (a software renderer gets one) so a screenshot shows the scene."""
    for button in page.locator(".mantine-Notification-closeButton").all():
        button.click()


def _folder_screenshot(page, title: str, path: Path) -> None:
    """The GUI folder titled `title`, scrolled to the top of the panel, as a PNG."""
    page.evaluate(  # the folder's title sits above its frame: scroll a little past it
        "(title) => { const label = [...document.querySelectorAll('.mantine-Paper-root')]"
        ".find(p => p.innerText.trim() === title); label.parentElement.scrollIntoView();"
        " const view = label.closest('.mantine-ScrollArea-viewport');"
        " if (view) view.scrollTop = Math.max(view.scrollTop - 16, 0); }", title)
    time.sleep(0.5)
    rect = page.evaluate(
        "(title) => { const label = [...document.querySelectorAll('.mantine-Paper-root')]"
        ".find(p => p.innerText.trim() === title); const r = label.parentElement"
        ".getBoundingClientRect(); const top = Math.max(r.top - 12, 0);"  # its title too
        " return {x: r.left, y: top, width: r.width,"
        " height: Math.min(r.bottom, window.innerHeight) - top}; }", title)
    page.screenshot(path=str(path), clip=rect)


LABELS_ON_SCREEN_JS = """() => {
  // Each visible label: its text and where its anchor is drawn (as viser's label renderer
  // places it: the node's pose in its parent's frame).
  const m = window.__viserMutable, tree = window.__viserSceneTree.getState();
  const r = m.canvas.getBoundingClientRect();
  const out = [];
  for (const [name, node] of Object.entries(tree)) {
    if (!name.endsWith('/label') || node.visibility === false) continue;
    const parent = m.nodeRefFromName[name.slice(0, name.lastIndexOf('/'))];
    const pose = m.nodePoseData[name];
    if (!parent || !pose) continue;
    parent.updateWorldMatrix(true, false);
    const v = new parent.position.constructor(...pose.position);
    parent.localToWorld(v);
    v.project(m.camera);
    out.push({name, text: node.message.props.text, px: r.left + (v.x + 1) / 2 * r.width,
              py: r.top + (1 - v.y) / 2 * r.height});
  }
  return out;
}"""


def test_large_area_opening_view_at_1600_px(browser) -> None:
    """large_area (100 x 100 m, 12 robots) as it opens: the team's labels are one short
    label, every label is in the free view left of the panel, and none covers another."""
    from sar_viz.app.scene.labels import LABEL_EM_PX, LINE_HEIGHT_EM, label_half_width_px

    srv = ServerProcess(scenario="large_area")
    try:
        page = open_page(browser, srv.wait_ready(), viewport=WIDE)
        page.wait_for_function(
            "() => window.__viserMutable && window.__viserMutable.camera &&"
            " window.__viserMutable.nodeRefFromName['/map/boundary']", timeout=60_000)
        # the layout for this browser's view arrives after its first camera message
        page.wait_for_function(
            "() => { const t = window.__viserSceneTree.getState()['/robots/biped_0/label'];"
            " return t && t.message.props.text.includes('–'); }", timeout=60_000)
        time.sleep(1.0)
        labels = page.evaluate(LABELS_ON_SCREEN_JS)
        assert {"/rescue/label", *(f"/subjects/S{k}/label" for k in range(1, 7))} <= {
            lab["name"] for lab in labels}, labels
        robots = [lab for lab in labels if lab["name"].startswith("/robots/")]
        assert [lab["text"] for lab in robots] == ["biped_0–5 · quad_0–5"], robots
        panel = page.evaluate(
            "() => { const b = [...document.querySelectorAll('button')]"
            ".find(b => b.innerText.trim() === 'Play');"
            " return b.closest('.mantine-ScrollArea-root').getBoundingClientRect().left; }")
        height = LINE_HEIGHT_EM * LABEL_EM_PX
        boxes = []
        for lab in labels:
            half = label_half_width_px(lab["text"])
            assert lab["px"] - half >= 0 and lab["px"] + half <= panel, (lab, panel)
            assert lab["py"] - height >= 0 and lab["py"] <= WIDE[1], lab
            boxes.append((lab["px"] - half, lab["px"] + half, lab["py"] - height, lab["py"]))
        for i, a in enumerate(boxes):
            for b in boxes[i + 1:]:
                apart = a[1] <= b[0] or b[1] <= a[0] or a[3] <= b[2] or b[3] <= a[2]
                assert apart, (a, b, labels)
        _close_notifications(page)
        page.mouse.move(600, 500)  # a software renderer draws the labels on the next frame
        page.mouse.move(610, 505)
        time.sleep(1.5)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "browser_large_area_1600.png"))
        page.close()
    finally:
        srv.kill()


def test_large_area_plays_with_the_belief_map_in_its_helper(browser) -> None:
    """`serve --mpc-processes 2` on large_area: the belief map learns in its own helper process
    (a child running `sar_viz.estimator.belief_helper`) beside the MPC's, Play advances the
    mission and the scene follows, no helper fails, and stopping the server stops both."""
    srv = ServerProcess(("--mpc-processes", "2"), scenario="large_area")
    helpers: list[int] = []
    try:
        page = open_page(browser, srv.wait_ready(), viewport=WIDE)
        helpers = children_running(srv.proc.pid, "sar_viz.estimator.belief_helper")
        assert len(helpers) == 1, srv.log()
        assert len(children_running(srv.proc.pid, "sar_viz.planner.mpc.pool")) == 1
        start_step = status_step(page)
        start_pos = node_position(page, "/robots/quad_0")
        click_button(page, "Play")
        _wait_step(page, start_step + 10)
        click_button(page, "Pause")
        moved = node_position(page, "/robots/quad_0")
        assert moved is not None and start_pos is not None
        assert max(abs(a - b) for a, b in zip(moved, start_pos, strict=True)) > 0.05
        _close_notifications(page)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "browser_large_area_belief_helper.png"))
        page.close()
        log = "".join(srv.output)
        assert "stopped being used" not in log and "Traceback" not in log, srv.log()
    finally:
        srv.kill()
    deadline = time.monotonic() + 10.0
    while any(alive(pid) for pid in helpers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(pid) for pid in helpers)


# -- planning the mission in the browser --------------------------------------------------------


def scene_nodes(page) -> set[str]:
    return set(page.evaluate("() => Object.keys(window.__viserSceneTree.getState())"))


def click_terrain(page, x: float, y: float, z: float = 0.3) -> None:
    """Click where the world point (x, y, z) is drawn (`/map/boundary` is at the origin)."""
    where = screen_point(page, "/map/boundary", x, y, z)
    assert where is not None and abs(where["x"]) < 1 and abs(where["y"]) < 1, where
    page.mouse.click(where["px"], where["py"])


def choose(page, label: str, option: str) -> None:
    """Pick `option` in the dropdown labelled `label` (a Mantine select)."""
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def test_edit_place_apply_save_and_check(browser, tmp_path: Path) -> None:
    proc = ServerProcess()
    try:
        url = proc.wait_ready()
        page = browser.new_page(viewport={"width": 1280, "height": 800}, accept_downloads=True)
        page.goto(url)
        page.get_by_text("Play", exact=True).wait_for(timeout=60_000)
        page.wait_for_function(
            "() => /[1-9]\\d* browsers? connected/.test(document.body.innerText)",
            timeout=60_000, polling=250)
        page.get_by_text("Edit", exact=True).click()  # open the folder
        page.get_by_text("Edit mode", exact=True).click()
        page.wait_for_function("() => /Editing/.test(document.body.innerText) && "
                               "Object.keys(window.__viserSceneTree.getState())"
                               ".some(n => n.startsWith('/edit/items/'))",
                               timeout=30_000, polling=250)
        before = {n for n in scene_nodes(page) if n.startswith("/edit/items/subject_")}
        time.sleep(1.0)  # the edit items and the camera settle
        click_terrain(page, 8.2, 8.0)  # Place is `subject` by default (8 m clear of the starts)
        page.wait_for_function("() => /placed subject at/.test(document.body.innerText)",
                               timeout=30_000, polling=250)
        after = {n for n in scene_nodes(page) if n.startswith("/edit/items/subject_")}
        assert after > before
        choose(page, "Place", "wind zone")
        click_terrain(page, 7.5, 3.0)
        page.wait_for_function("() => /placed wind zone at/.test(document.body.innerText)",
                               timeout=30_000, polling=250)
        choose(page, "Place", "robot start")
        choose(page, "Robot kind", "quadrotor")
        click_terrain(page, 3.2, 1.0, 0.1)
        page.wait_for_function("() => /placed robot start at/.test(document.body.innerText)",
                               timeout=30_000, polling=250)
        time.sleep(1.0)
        ARTIFACTS.mkdir(exist_ok=True)
        # (viser's "software WebGL" notice would cover the map's corner)
        page.add_style_tag(content=".mantine-Notifications-root { display: none; }")
        page.screenshot(path=str(ARTIFACTS / "browser_editing.png"))

        with page.expect_download(timeout=30_000) as download:
            page.get_by_text("Save scenario", exact=True).click()
        saved = tmp_path / "saved.toml"
        download.value.save_as(saved)
        check = subprocess.run([sys.executable, "-m", "sar_viz", "check", str(saved)],
                               capture_output=True, text=True, timeout=120)
        assert check.returncode == 0, check.stdout + check.stderr
        from sar_viz.scenario import load_scenario

        loaded = load_scenario(saved)
        assert [s.id for s in loaded.subjects] == ["S1", "S2", "S3"]
        assert len(loaded.environment.wind_zones) == 1 and loaded.robots[-1].id == "quad_2"
        sx, sy = loaded.subjects[-1].position_m
        assert abs(sx - 8.2) < 0.6 and abs(sy - 8.0) < 0.6, (sx, sy)  # where the click was

        page.get_by_text("Apply edits", exact=True).click()
        page.wait_for_function(
            "() => '/subjects/S3' in window.__viserSceneTree.getState() && "
            "'/robots/quad_2' in window.__viserSceneTree.getState()",
            timeout=60_000, polling=250)
        page.wait_for_function("() => /applied by client/.test(document.body.innerText)",
                               timeout=30_000, polling=250)
        page.close()
    finally:
        proc.kill()


def test_edit_mode_shows_where_things_may_go(browser, tmp_path: Path) -> None:
    """Edit mode on `tiny`: the keep-out discs drawn at every start, the x / y fields placing
    exactly and refusing a position inside them with the loader's message (the screenshot is
    docs/editing.png's source)."""
    proc = ServerProcess(("--save-dir", str(tmp_path / "saves")))
    try:
        url = proc.wait_ready()
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        page.goto(url)
        page.get_by_text("Play", exact=True).wait_for(timeout=60_000)
        page.wait_for_function(
            "() => /[1-9]\\d* browsers? connected/.test(document.body.innerText)",
            timeout=60_000, polling=250)
        assert not [n for n in scene_nodes(page) if n.startswith("/edit/keepout/")]
        page.get_by_text("Edit", exact=True).click()
        page.get_by_text("Edit mode", exact=True).click()
        page.wait_for_function(
            "() => ['fill', 'edge', 'subjects_0', 'subjects_1', 'subjects_2', 'subjects_3',"
            " 'bipeds_0', 'bipeds_1'].every(n => '/edit/keepout/' + n in"
            " window.__viserSceneTree.getState())", timeout=30_000, polling=250)
        assert "/edit/keepout/bipeds_2" not in scene_nodes(page), "quadrotors have no ring"

        def place_at(x: str, y: str) -> None:
            page.get_by_label("x [m]", exact=True).fill(x)
            page.get_by_label("y [m]", exact=True).fill(y)
            time.sleep(0.5)  # the fields' values reach the server before the click
            page.get_by_text("Place at x, y", exact=True).click()

        place_at("5.55", "1")  # 4.55 m from biped_0's start
        page.wait_for_function(
            "() => /not placed: edited scenario: subjects\\[2\\]\\.position_m: .*"
            "min_start_distance_m = 8 m/.test(document.body.innerText)",
            timeout=30_000, polling=250)
        place_at("9.3", "8.6")
        page.wait_for_function("() => /placed subject at \\(9\\.30, 8\\.60\\)/"
                               ".test(document.body.innerText)", timeout=30_000, polling=250)
        time.sleep(1.5)  # the scene settles
        ARTIFACTS.mkdir(exist_ok=True)
        page.add_style_tag(content=".mantine-Notifications-root { display: none; }")
        page.screenshot(path=str(ARTIFACTS / "browser_keep_out.png"))
        page.get_by_text("Edit mode", exact=True).click()
        page.wait_for_function(
            "() => !Object.keys(window.__viserSceneTree.getState())"
            ".some(n => n.startsWith('/edit/keepout/'))", timeout=30_000, polling=250)
        page.close()
    finally:
        proc.kill()


# -- replay and export --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A headless `sar-viz run` of the real mission on `tiny` (a state log included)."""
    out = tmp_path_factory.mktemp("recorded") / "run"
    subprocess.run([sys.executable, "-m", "sar_viz", "run", "--scenario", "tiny", "--out",
                    str(out), "--quiet"], cwd=ROOT, check=True, capture_output=True,
                   env=dict(os.environ, OPENBLAS_NUM_THREADS="1"), timeout=300)
    return out


# Slow enough that a Pause clicked at step 15 stops the replay well before the log's end on a
# starved CI host (a click there can take seconds to leave the page): 56 steps are 19 s.
REPLAY_STEPS_PER_S = 3


class ReplayProcess(ServerProcess):
    """`sar-viz replay RUN_DIR` on 127.0.0.1 and a free port."""

    def __init__(self, run_dir: Path) -> None:
        self.port = free_port()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sar_viz", "replay", str(run_dir), "--host", "127.0.0.1",
             "--port", str(self.port), "--steps-per-s", str(REPLAY_STEPS_PER_S)],
            cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True)
        self.output = []
        self.url = None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line)
            match = re.search(r"replaying .* at (http://\S+)", line)
            if match:
                self.url = match.group(1)


@pytest.fixture(scope="class")
def replay_page(recorded_run: Path, browser) -> Iterator[object]:
    proc = ReplayProcess(recorded_run)
    try:
        page = open_page(browser, proc.wait_ready())
        page.wait_for_function(
            "() => window.__viserMutable && window.__viserMutable.nodePoseData"
            " && window.__viserMutable.nodePoseData['/robots/quad_0']", timeout=60_000)
        yield page
        page.close()
    finally:
        proc.kill()


def _step_input(page):
    """The number box of the `Step` slider (typing there moves the slider)."""
    return slider_box(page, "Step")


def _go_to_step(page, step: int) -> None:
    box = _step_input(page)
    box.fill(str(step))
    box.press("Enter")
    page.wait_for_function(
        f"() => {{ const m = document.body.innerText.match(/Step (\\d+)/);"
        f" return m && Number(m[1]) === {step}; }}", timeout=30_000, polling=200)


def _recorded_position(run_dir: Path, step: int, robot_id: str) -> tuple[float, ...]:
    from sar_viz.runs.statelog import read_state_log

    with read_state_log(run_dir) as log:
        return next(r.position_m for r in log.record(step).robots if r.id == robot_id)


def _wait_for_pose(page, name: str, want: tuple[float, ...]) -> list[float]:
    """The node's pose in the browser once it equals `want` (it arrives just after the text)."""
    deadline = time.monotonic() + 20
    got = node_position(page, name)
    while time.monotonic() < deadline:
        got = node_position(page, name)
        if got is not None and max(abs(a - b) for a, b in zip(got, want, strict=True)) < 1e-9:
            return got
        time.sleep(0.1)
    raise AssertionError(f"{name} is at {got}, the log says {want}")


class TestReplay:
    """The tests that share one `sar-viz replay` of the recorded run and one page of it (closed
    after them, as `TestOneLiveServer`'s)."""

    def test_replay_step_slider_moves_the_robots(self, replay_page, recorded_run: Path) -> None:
        page = replay_page
        assert page.get_by_text("Replay", exact=False).first.is_visible()
        assert not page.get_by_text("Reset", exact=True).is_visible()  # no steering in a replay
        assert not page.get_by_text("Seed", exact=True).is_visible()  # nor a seed to reset with
        _go_to_step(page, 40)
        def quad_at(step: int) -> tuple[float, ...]:
            return _recorded_position(recorded_run, step, "quad_0")

        at_40 = _wait_for_pose(page, "/robots/quad_0", quad_at(40))
        _go_to_step(page, 10)
        at_10 = _wait_for_pose(page, "/robots/quad_0", quad_at(10))
        assert max(abs(a - b) for a, b in zip(at_40, at_10, strict=True)) > 0.1
        _wait_for_pose(page, "/robots/biped_1", _recorded_position(recorded_run, 10, "biped_1"))

        ARTIFACTS.mkdir(exist_ok=True)
        shot = ARTIFACTS / "replay.png"
        page.screenshot(path=str(shot))
        from PIL import Image

        image = Image.open(shot).convert("RGB").crop((0, 0, 600, 600)).resize((200, 200))
        assert len(set(image.get_flattened_data())) > 200  # the scene rendered


    def test_replay_play_advances_the_step(self, replay_page, recorded_run: Path) -> None:
        from sar_viz.runs.statelog import read_state_log

        with read_state_log(recorded_run) as log:
            last_step = log.last_step
        page = replay_page
        _go_to_step(page, 5)
        click_button(page, "Play")
        page.wait_for_function(
            "() => { const m = document.body.innerText.match(/Step (\\d+)/);"
            " return m && Number(m[1]) >= 15; }", timeout=60_000, polling=200)
        click_button(page, "Pause")
        # The Pause travels through the command queue; on a loaded machine a step or two may still
        # be drawn after the click. Paused means: the step stops moving, well before the log's end.
        deadline = time.monotonic() + 20
        paused_at, settled = status_step(page), False
        while time.monotonic() < deadline and not settled:
            time.sleep(1.0)
            now = status_step(page)
            settled, paused_at = now == paused_at, now
        assert settled, f"the replay kept playing after Pause (step {paused_at})"
        assert paused_at < last_step - 10  # stopped by the Pause, not by the end of the log
        time.sleep(1.5)
        assert status_step(page) == paused_at


    def test_replay_next_event_lands_on_an_event(self, replay_page, recorded_run: Path) -> None:
        from sar_viz.app.replay.replay_app import JUMP_KINDS
        from sar_viz.runs.statelog import read_state_log

        with read_state_log(recorded_run) as log:
            events = log.event_steps(JUMP_KINDS)
            first_event = {k: next(e for e in log.events_between(k, k) if e.kind in JUMP_KINDS)
                           for k in events}
        page = replay_page
        _go_to_step(page, 0)
        for expected in [s for s in events if s > 0][:3]:
            page.get_by_text("Next event", exact=True).click()
            page.wait_for_function(
                f"() => {{ const m = document.body.innerText.match(/Step (\\d+)/);"
                f" return m && Number(m[1]) === {expected}; }}", timeout=30_000, polling=200)
            _wait_for_pose(page, "/robots/quad_1",
                           _recorded_position(recorded_run, expected, "quad_1"))
            # the page says which event it landed on: its step, kind and message
            event = first_event[expected]
            page.wait_for_function(
                "([title, said]) => document.body.innerText.includes(title)"
                " && document.body.innerText.includes(said)",
                arg=[f"Step {expected}: ", f"{event.kind}: {event.message}"], timeout=30_000,
                polling=200)


def test_exported_folder_plays_from_a_plain_static_server(recorded_run: Path, browser,
                                                          tmp_path: Path) -> None:
    out = tmp_path / "export"
    done = subprocess.run([sys.executable, "-m", "sar_viz", "export", str(recorded_run),
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    # No sar_viz process from here on: the export has exited, a plain static server serves.
    port = free_port()
    static = subprocess.Popen([sys.executable, "-m", "http.server", "--bind", "127.0.0.1",
                               str(port), "--directory", str(out)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    page = browser.new_page(viewport={"width": 960, "height": 640})
    sockets: list[str] = []
    page.on("websocket", lambda ws: sockets.append(ws.url))
    try:
        deadline = time.monotonic() + 20
        while True:  # until the static server answers
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2).close()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        page.goto(f"http://127.0.0.1:{port}/")
        page.wait_for_function(
            "() => window.__viserMutable && window.__viserMutable.nodePoseData"
            " && window.__viserMutable.nodePoseData['/robots/quad_0']", timeout=60_000)
        assert "playbackPath=mission.viser" in page.url
        from sar_viz.runs.statelog import read_state_log

        with read_state_log(recorded_run) as log:
            recorded = [next(r.position_m for r in log.record(k).robots if r.id == "quad_0")
                        for k in log.steps]

        def pose_and_shot(name: str) -> tuple[list[float], Path, dict[str, float]]:
            pos = node_position(page, "/robots/quad_0")
            where = screen_point(page, "/robots/quad_0")
            path = ARTIFACTS / name
            page.screenshot(path=str(path))
            return pos, path, where

        # The player's time box counts steps, as the corner label does (one second a step).
        # The player hands messages to a queue the render loop drains, so on a slow machine the
        # label trails the clock: pause (Space), then the label must catch up with the box.
        read_box_and_label = (
            "() => [[...document.querySelectorAll('input')].map(i => i.value)"
            ".find(v => /^\\d+\\.\\d$/.test(v)), window.__viserSceneTree.getState()"
            "['/export/status']?.message?.props?.text]")
        page.wait_for_function(f"() => {{ const [box] = ({read_box_and_label})();"
                               " return box !== undefined && Number(box) >= 3; }",
                               timeout=60_000, polling=200)
        page.mouse.click(300, 300)  # the canvas has focus, not a form field
        page.keyboard.press("Space")
        time.sleep(0.5)
        box, _ = page.evaluate(read_box_and_label)
        time.sleep(0.5)
        assert page.evaluate(read_box_and_label)[0] == box, "Space did not pause the player"
        page.wait_for_function(
            f"() => {{ const [box, label] = ({read_box_and_label})();"
            " const m = label && label.match(/^step (\\d+) · t = /);"
            " return m && Math.abs(Math.floor(Number(box)) - Number(m[1])) <= 1; }",
            timeout=60_000, polling=200)
        page.keyboard.press("Space")  # playing again

        ARTIFACTS.mkdir(exist_ok=True)
        time.sleep(1.0)
        first, shot1, where1 = pose_and_shot("export_t1.png")
        time.sleep(2.5)
        second, shot2, where2 = pose_and_shot("export_t2.png")
        # The robot moved, and both poses are poses the mission recorded.
        assert max(abs(a - b) for a, b in zip(first, second, strict=True)) > 0.05
        for pos in (first, second):
            assert min(max(abs(a - b) for a, b in zip(pos, r, strict=True))
                       for r in recorded) < 1e-9, pos
        # ... and the picture changed where the robot is.
        from PIL import Image, ImageChops

        xs = [where1["px"], where2["px"]]
        ys = [where1["py"], where2["py"]]
        box = (int(max(0, min(xs) - 30)), int(max(0, min(ys) - 30)),
               int(max(xs) + 30), int(max(ys) + 30))
        a = Image.open(shot1).convert("RGB").crop(box)
        b = Image.open(shot2).convert("RGB").crop(box)
        assert ImageChops.difference(a, b).getbbox() is not None
        assert sockets == []  # it never tried to reach a server
    finally:
        page.close()
        static.terminate()
        static.wait(timeout=10)


def test_a_pip_installed_plugin_is_in_the_planner_dropdown_and_plans(browser,
                                                                     plugin_python) -> None:
    """The plugin's environment serves; its policy is offered beside the built-ins, choosing
    it switches the planner (the Status says so), and the robots' targets become its own."""
    srv = ServerProcess(python=str(plugin_python))
    try:
        page = open_page(browser, srv.wait_ready())
        page.get_by_text("Planner", exact=True).click()  # open the folder
        page.get_by_label("Search policy", exact=True).click()
        offered = page.get_by_role("option").all_inner_texts()
        assert {"auction", "lawnmower", "expanding_square"} <= set(offered), offered
        page.get_by_role("option", name="expanding_square", exact=True).click()
        page.get_by_text("Step", exact=True).click()
        page.wait_for_function(
            "() => document.body.innerText.includes('search expanding_square')",
            timeout=60_000, polling=250)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "plugin_dropdown.png"))
        assert "Error" not in page.locator("body").inner_text()
    finally:
        srv.kill()


def test_jacksboro_shows_the_real_hillside_with_north(browser) -> None:
    """The bundled real place (the USGS DEM of the Jacksboro fault, UTM 16N) in a 1600 px
    window: the map is framed, the arrow to true north is on screen with its `N` label, and the
    terrain under them is the DEM's (hundreds of metres up, not a procedural map's metres)."""
    srv = ServerProcess(scenario="jacksboro")
    try:
        page = open_page(browser, srv.wait_ready(), viewport=WIDE)
        page.wait_for_function(
            "() => window.__viserMutable && window.__viserMutable.camera &&"
            " window.__viserMutable.nodePoseData['/north/arrow']"
            " && window.__viserMutable.nodeRefFromName['/map/boundary']", timeout=60_000)
        time.sleep(1.5)
        _assert_framed(page, (300.0, 300.0))
        arrow = node_position(page, "/north/arrow")
        assert arrow is not None and arrow[2] > 300.0, arrow  # metres above sea level
        where = screen_point(page, "/north/arrow")  # its foot (the N label is HTML, no node)
        assert where is not None and 0 <= where["px"] <= WIDE[0] and 0 <= where["py"] <= WIDE[1]
        assert page.evaluate("() => window.__viserSceneTree.getState()['/north/label']"
                             ".message.props.text") == "N"
        _close_notifications(page)
        page.mouse.move(600, 500)
        page.mouse.move(610, 505)
        time.sleep(1.5)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "browser_jacksboro_1600.png"))
        page.close()
    finally:
        srv.kill()


def _proposition_rows(page) -> dict[str, str]:
    """The Status panel's propositions table: proposition -> its `holds` cell."""
    rows = page.evaluate(
        "() => [...document.querySelectorAll('.status-table[data-table=propositions] tbody tr')]"
        ".map(tr => [...tr.cells].map(c => c.innerText.trim()))")
    return {r[0]: r[1] for r in rows}


def mission_marks(page) -> dict[str, object] | None:
    """The Automata panel's mission drawing: its state nodes and the marked one."""
    return page.evaluate(
        "() => { const svg = document.querySelector("
        "'.automaton-block[data-kind=mission] > svg.automaton[data-kind=mission]');"
        " return svg ? {states: [...svg.querySelectorAll('g.state')]"
        ".map(g => Number(g.dataset.state)), current: [...svg.querySelectorAll("
        "'g.state.current')].map(g => Number(g.dataset.state))} : null; }")


def test_inspection_shows_regions_propositions_and_the_mission_automaton(browser) -> None:
    """inspection in a 1600 x 1000 window, stepped until the first checkpoint's at_a holds:
    the Status table says at_a holds and
    nothing else does, the Automata panel's mission drawing marks the state the table's
    mission line names (not the initial one), region A's label lists at_a; a screenshot for
    docs/missions.md."""
    from sar_viz.scenario import load_scenario
    from sar_viz.supervisor.scltl import compile_scltl

    sc = load_scenario("inspection")
    automaton = compile_scltl(sc.mission.formula, known_atoms=[p.name for p in sc.propositions])
    srv = ServerProcess(scenario="inspection")
    try:
        page = open_page(browser, srv.wait_ready(), viewport=WIDE)
        page.wait_for_function(
            "() => document.querySelector('.status-table[data-table=propositions]')"
            " && document.querySelector('.automaton-block[data-kind=mission]')", timeout=60_000)
        nothing = {p.name: "no" for p in sc.propositions}
        assert _proposition_rows(page) == nothing
        marks = mission_marks(page)
        assert marks is not None and marks["current"] == [automaton.initial], marks
        assert sorted(marks["states"]) == list(automaton.states), marks
        # One Step at a time: at_a holds for a few steps only, and a Pause
        # clicked while playing lands a second or two later on a loaded machine.
        for _ in range(40):
            if _proposition_rows(page).get("at_a") == "yes":
                break
            before = status_step(page)
            click_button(page, "Step")
            _wait_step(page, before + 1, timeout_ms=60_000)
            time.sleep(0.3)  # the Status panel refreshes at 4 Hz
        rows = _proposition_rows(page)
        assert rows == {**nothing, "at_a": "yes"}, rows
        line = re.search(r"Mission automaton: q(\d+) - waits for at_b", page.inner_text("body"))
        assert line, page.inner_text("body")[-2000:]
        state = int(line.group(1))
        assert state != automaton.initial
        assert state == automaton.step(automaton.initial, {"at_a"})  # F(at_a & ...) moved on
        page.wait_for_function(
            "(q) => { const svg = document.querySelector("
            "'.automaton-block[data-kind=mission] > svg.automaton');"
            " return svg && svg.dataset.current === String(q); }", arg=state, timeout=30_000)
        assert mission_marks(page)["current"] == [state]
        texts = page.evaluate(
            "() => Object.entries(window.__viserSceneTree.getState())"
            ".filter(([n, node]) => n.startsWith('/regions/') && n.endsWith('/label'))"
            ".map(([n, node]) => node.message.props.text)")
        assert any("A (at_a)" in t for t in texts), texts
        # Screenshots: the Status folder, then the scene with the regions beside the panel
        # scrolled to the Automata folder (docs/inspection_1600.png).
        _close_notifications(page)
        ARTIFACTS.mkdir(exist_ok=True)
        _folder_screenshot(page, "Status", ARTIFACTS / "browser_inspection_status_1600.png")
        page.evaluate(
            "() => document.querySelector('.automaton-block[data-kind=mission]')"
            ".scrollIntoView({block: 'center'})")
        page.mouse.move(600, 500)
        page.mouse.move(610, 505)
        time.sleep(1.5)
        page.screenshot(path=str(ARTIFACTS / "browser_inspection_1600.png"))
        page.close()
    finally:
        srv.kill()
