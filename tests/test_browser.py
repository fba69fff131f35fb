"""The real server in a real headless Chromium (Playwright, sync API).

A `sar-viz serve` subprocess on 127.0.0.1 and a free port; the page is checked through what a
user sees (GUI text, the Status panel) and through the viewer's own scene state, which viser's
client exposes for end-to-end tests (`window.__viserSceneTree`, `window.__viserMutable`).

By default the server is `python -m sar_viz serve --scenario tiny` (the real mission). With
SAR_VIZ_BROWSER_BACKEND=fake it is `python -m sar_viz.app --backend fake_mission` instead (the
app's fake mission, e.g. while the real one is broken).
"""

from __future__ import annotations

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

import pytest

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


def server_command(port: int, backend: str | None = None) -> tuple[list[str], dict[str, str]]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    if (backend or os.environ.get("SAR_VIZ_BROWSER_BACKEND")) == "fake":
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "tests"), env.get("PYTHONPATH", "")])
        return ([sys.executable, "-m", "sar_viz.app", "--backend", "fake_mission",
                 "--scenario", "fake_tiny", "--host", "127.0.0.1", "--port", str(port)], env)
    return ([sys.executable, "-m", "sar_viz", "serve", "--scenario", "tiny",
             "--host", "127.0.0.1", "--port", str(port)], env)


class ServerProcess:
    def __init__(self, extra_args: tuple[str, ...] = (), backend: str | None = None) -> None:
        self.port = free_port()
        cmd, env = server_command(self.port, backend)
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


@pytest.fixture(scope="module")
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


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 960, "height": 640})
    page.goto(url)
    page.get_by_text("Play", exact=True).wait_for(timeout=60_000)
    # viser runs a browser's GUI callbacks only once it has registered the client (after its
    # first camera message); the Status panel's client count says when that happened.
    page.wait_for_function(
        "() => /[1-9]\\d* browsers? connected/.test(document.body.innerText)",
        timeout=60_000, polling=250)
    return page


@pytest.fixture(scope="module")
def page(server: ServerProcess, browser) -> Iterator[object]:
    page = open_page(browser, server.wait_ready())
    yield page
    page.close()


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


def test_gui_and_robot_nodes_render(page) -> None:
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
    assert {"/terrain/estimate", "/terrain/truth", "/belief/heatmap", "/subjects/S1"} <= nodes
    assert node_position(page, "/robots/biped_0") is not None


def test_play_moves_robots_and_counts_steps(page) -> None:
    start_step = status_step(page)
    start_pos = node_position(page, "/robots/quad_0")
    page.get_by_text("Play", exact=True).click()
    page.wait_for_function(
        f"() => {{ const m = document.body.innerText.match(/Step (\\d+)/);"
        f" return m && Number(m[1]) >= {start_step + 5}; }}", timeout=60_000, polling=250)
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


def test_wind_toggle_shows_in_status(page) -> None:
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
    page.get_by_text("Pause", exact=True).click()


def test_second_browser_sees_the_same_mission(server: ServerProcess, browser, page) -> None:
    other = open_page(browser, server.wait_ready())
    try:
        other.wait_for_function("() => /2 browsers connected/.test(document.body.innerText)",
                                timeout=30_000, polling=250)
        other.wait_for_function(
            "() => window.__viserSceneTree &&"
            " '/robots/quad_1' in window.__viserSceneTree.getState()", timeout=30_000, polling=250)
        assert node_position(other, "/robots/quad_1") is not None
    finally:
        other.close()


def test_a_page_from_another_origin_cannot_connect(server: ServerProcess, browser) -> None:
    # A page from another local origin opens a websocket to our server, as a malicious page
    # (or one of the researcher's other local tools) would. It is served from loopback: Chromium
    # itself keeps public pages from reaching loopback, so only a local page tests our check.
    import http.server

    import viser

    class EvilPage(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = b"<html><body>another origin</body></html>"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    evil_server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), EvilPage)
    threading.Thread(target=evil_server.serve_forever, daemon=True).start()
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
    # ...refused by the server (403), not by the browser.
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and f"Origin '{evil}'" not in server.log():
        time.sleep(0.1)
    assert re.search(f"refused a request .*Origin '{evil}'", server.log()), server.log()


def test_token_url_works_and_is_needed(browser) -> None:
    proc = ServerProcess(("--token",), backend="fake")
    try:
        url = proc.wait_ready()
        assert "?token=" in url
        page = open_page(browser, url)  # the page, then its websocket via the cookie
        page.close()
        stranger = browser.new_context()  # no cookie, no token
        try:
            response = stranger.new_page().goto(url.split("?")[0])
            assert response is not None and response.status == 403
        finally:
            stranger.close()
    finally:
        proc.kill()
