"""`sar-viz export RUN_DIR --out DIR`: a recorded run as a static folder any browser plays.

The folder holds `index.html` (viser's own client, the single page shipped in the package at
`viser/client/build/index.html`, with a two-line script that points it at the recording when
the URL names none) and `mission.viser`, a recording made with viser's scene serializer
(`ViserServer.get_scene_serializer()`, `insert_sleep`, `serialize()`, the "Static HTML export"
of viser's docs). Served by any static file host (`python -m http.server --bind 127.0.0.1 -d
DIR`), it plays the mission with no Python running: viser's player draws the scene messages at
their times, with its own play / pause, time box and slider, and speed (0.5x - 8x). Its clock
is the recording's time, (step - first step) / fps: at the default fps of 1 it counts steps, as
the corner label does (which gives the mission time beside); at another fps, or a recording
that starts mid-mission, the label also gives the player's time of the frame.

The frames are drawn by the very same `MissionScene` as `serve` and `replay` (from the state log
through `sar_viz.runs.replay.ReplayMission`), on a scratch viser server bound to loopback on a free
port for the duration of the export. What bounds the size:
- a frame every `every` steps (poses, plans, targets, labels: a few kB a frame before zstd);
- the terrain mesh (a ~250 kB GLB at the scene's 80 x 80 vertices) at most every `grid_every`
  steps, and only when its grid changed; the last frame always has the current mesh;
- viser deduplicates identical buffers and compresses the whole file with zstd level 12.
The GUI panels are not part of a viser recording; a label over the map's far corner says the
step, the mission time and each subject's status.

Every frame's data (record, scores, grids) is decoded before it is drawn: a damaged frame (a
flipped byte, a blob past its bound) ends the export at the step before it, with one warning line.

Why viser's serializer and not `viser4d` (0.20.0, tried outside the project's venv on the same
1000-step paper_default log, with this `MissionScene` drawing on its `timeline.scene`): its
export fails on our scene (`TypeError: Cannot encode timeline value: bytes`: it JSON-encodes
every prop and has no case for the GLB bytes of the terrain and robot meshes); patched to encode
them, its .viser is 1.81 MB against 1.48 MB here (it base64-encodes arrays inside one JSON
string), at about the same export time. It would also take changes to the one scene code path
(its own `Viser4dServer` subclass and a separate `timeline.scene`) and to the guard (which builds
the `ViserServer` itself), adds `viser-audio`, pins viser < 1.2 and numpy >= 2.4.1, injects its
own player through `RunJavascriptMessage` and is alpha. Its gains, a step-indexed scrub bar and
chunked streaming of long recordings, a 1000-step mission of 1.5 MB does not need: viser's
player holds it, and its time slider maps linearly to steps.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import viser

from sar_viz.app import guard
from sar_viz.app.scene.scene import MissionScene, SceneSettings
from sar_viz.app.server import configure_scene
from sar_viz.record import StepRecord
from sar_viz.runs.export import write_export
from sar_viz.runs.replay import ReplayMission
from sar_viz.runs.rundir import RunDirError
from sar_viz.runs.statelog import FrameError, StateLog, StateLogError, read_state_log

RECORDING_NAME = "mission.viser"
CLIENT_HTML = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
"""viser's built client: one self-contained page (scripts and styles inlined)."""
DEFAULT_PATH_SCRIPT = (
    "<script>(function(){var q=new URLSearchParams(location.search);"
    f"if(!q.has('playbackPath')){{q.set('playbackPath','{RECORDING_NAME}');"
    "history.replaceState(null,'','?'+q.toString()+location.hash);}})();</script>")
"""Run before the client reads its URL: without `?playbackPath=...` the page would try to
reach a live server; with it (relative to the page) viser plays the file."""


class ExportError(ValueError):
    """An export that cannot be made: one line."""


@dataclass(frozen=True)
class ExportResult:
    """What `export_run` wrote."""

    out_dir: Path
    frames: int
    """Frames recorded (one every `every` steps, and the last step)."""
    first_step: int
    last_step: int
    duration_s: float
    """Playback length at the chosen fps [s]."""
    sizes: dict[str, int]
    """Bytes of each file written."""
    seconds: float
    """Wall time of the export [s]."""
    warning: str | None = None
    """One line when the export ends before the run did (a damaged frame, a log cut short)."""

    @property
    def size_bytes(self) -> int:
        return sum(self.sizes.values())


def status_text(record: StepRecord, player_s: float | None = None) -> str:
    """The corner label: step, mission time and each subject's status; `player_s`, the
    player's clock at this frame, when it does not read the step number."""
    subjects = ", ".join(f"{s.id} {s.status}" for s in record.subjects)
    player = "" if player_s is None else f" (player {player_s:.1f} s)"
    return f"step {record.step}{player} · t = {record.t_s:.1f} s · {subjects}"


def export_run(run_dir: Path | str | StateLog, out_dir: Path, *, every: int = 1,
               fps: float = 1.0, grid_every: int = 5,
               steps: tuple[int, int] | None = None) -> ExportResult:
    """Write the static folder for a recorded run (see the module docstring).

    `every`: a frame every this many steps; `fps`: recorded steps per second of the player's
    1x (1: its clock counts steps);
    `grid_every`: the terrain mesh at most every this many steps; `steps`: (first, last) to
    export (default: all). StateLogError for a run without a readable log, ExportError for bad
    settings, RunDirError for an --out that holds other files."""
    if every < 1 or grid_every < 1:
        raise ExportError(f"--every and --grid-every must be >= 1, got {every}, {grid_every}")
    if not fps > 0.0 or fps != fps or fps == float("inf"):
        raise ExportError(f"--fps must be a positive number, got {fps}")
    t0 = time.perf_counter()
    log = run_dir if isinstance(run_dir, StateLog) else read_state_log(run_dir)
    first, last = steps if steps is not None else (log.first_step, log.last_step)
    first, last = max(first, log.first_step), min(last, log.last_step)
    if first > last:
        raise ExportError(f"no recorded step in {steps} (the log holds "
                          f"{log.first_step}..{log.last_step})")
    try:
        log.decode_step(first)
    except FrameError as exc:
        log.cut_at(first, exc.damage)  # raises: nothing before it to export
    frames = list(range(first, last + 1, every))
    if frames[-1] != last:
        frames.append(last)
    replay = ReplayMission(log, first)

    def player(k: int) -> float | None:
        """The player's clock at frame k, for the label when the clock does not count steps."""
        return None if fps == 1.0 and first == 0 else (k - first) / fps
    # A scratch server: the serializer records what the scene sends through it. Loopback, a
    # free port, every guard in place, gone when the export is done.
    policy = guard.OriginPolicy("127.0.0.1", (), guard.new_token())
    with contextlib.redirect_stdout(io.StringIO()):  # viser's own "server stopped" banner
        server, _ = guard.start_guarded_server("127.0.0.1", 0, policy, label="sar_viz export")
    try:
        configure_scene(server)
        # The mesh refreshes when its grid changed and at least grid_every steps went by; the
        # scene's clock is the step number.
        settings = SceneSettings(grid_refresh_hz=1.0 / grid_every)
        scene = MissionScene(server, replay, settings)
        record = replay.seek(first)
        x, y = scene.scenario.map.size_m
        label = server.scene.add_label("/export/status", status_text(record, player(first)),
                                       position=(0.0, float(y), 2.5), anchor="bottom-left",
                                       font_screen_scale=0.9)
        with server.atomic():
            scene.update(record, replay, now_s=float(first))
        serializer = server.get_scene_serializer()
        previous = first
        for k in frames[1:]:
            try:  # before anything of the frame is drawn
                log.decode_step(k)
            except FrameError as exc:
                step = k if exc.damage.step is None else min(k, exc.damage.step)
                damaged = max(previous + 1, step)  # frames drawn so far decoded whole
                log.cut_at(damaged, exc.damage)
                replay.seek(previous)
                with server.atomic():  # the last frame has its current mesh
                    scene.refresh_grids(replay, None, force=True)
                break
            serializer.insert_sleep((k - previous) / fps)
            record = replay.seek(k)
            with server.atomic():
                if k == frames[-1]:
                    scene.refresh_grids(replay, None, force=True)
                scene.update(record, replay, now_s=float(k))
                label.text = status_text(record, player(k))
            previous = k
        serializer.insert_sleep(1.0)  # the last frame stays up a second before the loop
        data = serializer.serialize()
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
    sizes = write_export(out_dir, CLIENT_HTML, DEFAULT_PATH_SCRIPT, data)
    drawn = sum(1 for k in frames if k <= previous)
    return ExportResult(Path(out_dir), drawn, first, previous, (previous - first) / fps + 1.0,
                        sizes, time.perf_counter() - t0, log.warning("exporting"))


def run_export(args: argparse.Namespace) -> int:
    """`sar-viz export`: 0 and a summary line; 1 and one error line otherwise."""
    path = Path(args.run_dir)
    try:
        if not path.exists():
            raise StateLogError(f"{path}: no such run directory")
        result = export_run(read_state_log(path), args.out, every=args.every, fps=args.fps,
                            grid_every=args.grid_every)
    except (StateLogError, ExportError, RunDirError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if result.warning is not None:
        print(f"warning: {result.warning}", file=sys.stderr, flush=True)
    mb = result.size_bytes / 1e6
    print(f"wrote {result.out_dir}: {result.frames} frames (steps {result.first_step}.."
          f"{result.last_step}), {result.duration_s:.1f} s of playback, {mb:.2f} MB "
          f"({result.sizes[RECORDING_NAME] / 1e6:.2f} MB recording) in {result.seconds:.1f} s")
    print(f"open it: python -m http.server --bind 127.0.0.1 --directory {result.out_dir} 8000, "
          f"then http://127.0.0.1:8000/?playbackPath={RECORDING_NAME}")
    return 0
