"""Frames per second of the page in headless Chromium's software renderer (what CI's browser sees).

`python -m sar_viz.app.bench.browser_fps [--scenario paper_default] [--seconds 4] [--repeats 3]`

Starts the app in-process on a free loopback port, opens it in Chromium with the browser tests'
flags (SwiftShader: WebGL on the CPU), and counts `requestAnimationFrame` callbacks while asking
viser's viewer to render every frame (it renders on demand, so an idle page would otherwise show
the 1 Hz heartbeat, not what orbiting the camera costs). Variants: the whole scene paused, the
scene with one layer hidden at a time (what each layer costs), and the mission playing (scene
updates arriving over the websocket).

Two kinds of figures per variant (medians over the repeats):
- FPS and frame-gap p50 / p99: what the page shows, wall clock; on a shared machine these
  depend on what else runs.
- CPU milliseconds per frame of Chromium's GPU process (SwiftShader rasterises there) and of its
  renderer processes (JavaScript, three.js, React), from DevTools' SystemInfo.getProcessInfo:
  much less sensitive to other load. `bound` = 1000 / max(GPU, renderer) is the frame rate the
  page would reach with a core for each.

Needs Playwright (the test extra) and a Chromium (`/usr/bin/chromium` or `--chromium`).
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import statistics
import sys
import time
from typing import Any

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run"]
"""The browser tests' flags (tests/test_browser.py)."""
FIGURES = ("fps", "p50_ms", "p99_ms", "gpu_ms", "renderer_ms", "bound_fps")

LAYERS: dict[str, tuple[str, ...]] = {
    "true terrain wireframe": ("/terrain/truth",),
    "terrain estimate mesh": ("/terrain/estimate",),
    "belief layer": ("/belief",),
    "candidates": ("/candidates",),
    "robots (meshes, labels)": ("/robots",),
    "plans, footprints, lines": ("/plans", "/footprints", "/assignments"),
    "labels": ("label",),
}
"""Layer name -> node-name prefixes (or, for `label`, a last path component) it hides."""

_MEASURE_JS = """
async (seconds) => {
  const m = window.__viserMutable;
  const info = window.__viserTestpoints && window.__viserTestpoints.rendererInfo;
  const frame0 = info ? info.render.frame : 0;
  const stamps = [];
  await new Promise((resolve) => {
    const t0 = performance.now();
    function tick(t) {
      stamps.push(t);
      if (m && m.requestRender) m.requestRender();
      if (t - t0 < seconds * 1000) requestAnimationFrame(tick); else resolve();
    }
    requestAnimationFrame(tick);
  });
  const gaps = [];
  for (let i = 1; i < stamps.length; i++) gaps.push(stamps[i] - stamps[i - 1]);
  gaps.sort((a, b) => a - b);
  const span = (stamps[stamps.length - 1] - stamps[0]) / 1000;
  return {
    fps: (stamps.length - 1) / span,
    frames: stamps.length - 1,
    p50_ms: gaps[Math.floor(0.5 * (gaps.length - 1))],
    p99_ms: gaps[Math.floor(0.99 * (gaps.length - 1))],
    rendered: info ? info.render.frame - frame0 : null,
    triangles: info ? info.render.triangles : null,
    calls: info ? info.render.calls : null,
  };
}
"""


def free_port() -> int:
    """A free TCP port on 127.0.0.1 (for a server this module or a benchmark starts)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _chromium(path: str | None) -> str:
    for candidate in (path, "/usr/bin/chromium", shutil.which("chromium"),
                      shutil.which("chromium-browser")):
        if candidate and os.path.exists(candidate):
            return candidate
    raise SystemExit("error: no chromium found (pass --chromium PATH)")


def _cpu_s(cdp: Any) -> dict[str, float]:
    """CPU seconds so far of Chromium's processes, summed by process type."""
    totals: dict[str, float] = {}
    for proc in cdp.send("SystemInfo.getProcessInfo")["processInfo"]:
        kind = "renderer" if proc["type"] == "renderer" else str(proc["type"])
        totals[kind] = totals.get(kind, 0.0) + float(proc["cpuTime"])
    return totals


def _measure(page: Any, cdp: Any, seconds: float) -> dict[str, float]:
    before = _cpu_s(cdp)
    figures: dict[str, float] = page.evaluate(_MEASURE_JS, seconds)
    after = _cpu_s(cdp)
    frames = max(float(figures["frames"]), 1.0)
    gpu = 1e3 * (after.get("GPU", 0.0) - before.get("GPU", 0.0)) / frames
    renderer = 1e3 * (after.get("renderer", 0.0) - before.get("renderer", 0.0)) / frames
    return figures | {"gpu_ms": gpu, "renderer_ms": renderer,
                      "bound_fps": 1e3 / max(gpu, renderer, 1e-3)}


def _hide(app: Any, prefixes: tuple[str, ...]) -> list[Any]:
    """Hide the scene's visible nodes under `prefixes`; returns them (to show them again)."""
    hidden = []
    for handle in app.scene.handles_under(""):
        name: str = handle.name
        if handle.visible and any(name.startswith(p) or name.rsplit("/", 1)[-1] == p
                                  for p in prefixes):
            handle.visible = False
            hidden.append(handle)
    return hidden


def _show(handles: list[Any]) -> None:
    for handle in handles:
        handle.visible = True


def run(scenario: str = "paper_default", seconds: float = 4.0, repeats: int = 3,
        chromium: str | None = None, width: int = 960, height: int = 640) -> dict[str, Any]:
    """Median FPS (and frame-gap p50 / p99 in ms) per variant; see the module docstring."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise SystemExit("error: the browser benchmark needs Playwright "
                         "(pip install -e '.[test]')") from exc

    from sar_viz.app.commands import Pause, Play
    from sar_viz.app.server import ViserApp

    app = ViserApp(scenario, host="127.0.0.1", port=free_port(), steps_per_s=5.0)
    app.start()
    results: dict[str, list[dict[str, float]]] = {}
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=_chromium(chromium), args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": width, "height": height})
            cdp = browser.new_browser_cdp_session()
            page.goto(app.url)
            page.get_by_text("Play", exact=True).wait_for(timeout=120_000)
            page.wait_for_function("() => window.__viserMutable && window.__viserSceneTree",
                                   timeout=120_000)
            time.sleep(3.0)  # meshes parsed, first frames drawn
            page.evaluate(_MEASURE_JS, 1.0)  # warm-up (shader compilation)
            for _ in range(repeats):
                results.setdefault("whole scene, paused", []).append(
                    _measure(page, cdp, seconds))
                for layer, prefixes in LAYERS.items():
                    hidden = _hide(app, prefixes)
                    if not hidden:
                        continue  # not shown by this version of the scene (or by default)
                    time.sleep(0.3)
                    results.setdefault(f"without {layer}", []).append(
                        _measure(page, cdp, seconds))
                    _show(hidden)
                    time.sleep(0.3)
                everything = tuple(p for ps in LAYERS.values() for p in ps) + (
                    "/map", "/rescue", "/subjects", "/wind", "/selection")
                hidden = _hide(app, everything)
                time.sleep(0.3)
                results.setdefault("nothing drawn (every layer hidden)", []).append(
                    _measure(page, cdp, seconds))
                _show(hidden)
                time.sleep(0.3)
                # Once more, last: the first figure of a pass must not be an ordering artefact.
                results.setdefault("whole scene, paused (again, after the others)", []).append(
                    _measure(page, cdp, seconds))
                app.enqueue(Play())
                time.sleep(0.5)
                results.setdefault("whole scene, playing at 5 steps/s", []).append(
                    _measure(page, cdp, seconds))
                app.enqueue(Pause())
                app.wait_idle()
            browser.close()
    finally:
        app.stop()
    return {
        name: {key: statistics.median(float(r[key]) for r in runs) for key in FIGURES}
        | {"triangles": runs[-1].get("triangles"), "calls": runs[-1].get("calls")}
        for name, runs in results.items()
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sar_viz.app.bench.browser_fps",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="paper_default")
    parser.add_argument("--seconds", type=float, default=4.0, help="per measurement (4)")
    parser.add_argument("--repeats", type=int, default=3, help="medians over this many (3)")
    parser.add_argument("--chromium", default=None, help="path of the chromium executable")
    parser.add_argument("--size", default="960x640",
                        help="viewport WIDTHxHEIGHT in CSS pixels (960x640, the browser tests')")
    args = parser.parse_args(argv)
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        parser.error(f"--size: expected WIDTHxHEIGHT such as 960x640, got {args.size!r}")
    figures = run(args.scenario, args.seconds, args.repeats, args.chromium, width, height)
    print(f"{'variant':40s} {'FPS':>6s} {'gap p50':>8s} {'gap p99':>8s} {'GPU ms':>7s} "
          f"{'rend ms':>7s} {'bound':>6s} {'tris':>7s} {'calls':>5s}")
    for name, f in figures.items():
        print(f"{name:40s} {f['fps']:6.1f} {f['p50_ms']:6.1f}ms {f['p99_ms']:6.1f}ms "
              f"{f['gpu_ms']:7.1f} {f['renderer_ms']:7.1f} {f['bound_fps']:6.1f} "
              f"{f['triangles'] if f['triangles'] is not None else '-':>7} "
              f"{f['calls'] if f['calls'] is not None else '-':>5}")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
