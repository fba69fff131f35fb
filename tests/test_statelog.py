"""The state log: a recorded run reads back as it was lived, and damaged logs fail clearly.

The references are the live mission's own records, grids and scores, captured by an observer
that runs beside the recorder, and the recorder's byte count after each frame (where a cut
file must stop reading).
"""

from __future__ import annotations

import dataclasses
import struct
import time
import zlib
from pathlib import Path
from typing import Any

import fake_mission as fm
import hostile_logs as hl
import msgspec
import numpy as np
import pytest

from sar_viz.cli import main as cli_main
from sar_viz.loop import Observer, StopRule, drive
from sar_viz.mission import Mission
from sar_viz.record import Event, GridView, MissionView, StepRecord
from sar_viz.runs.replay import ReplayMission
from sar_viz.runs.statelog import (
    EVENT_KINDS,
    FORMAT_VERSION,
    MAGIC,
    STATE_LOG_NAME,
    Damage,
    FrameError,
    StateLogError,
    StateRecorder,
    read_state_log,
)
from sar_viz.scenario import load_scenario

TINY_STEPS = 90
KEYFRAME_EVERY = 5
"""Small, so the tiny run holds many keyframes and delta chains of every length."""


@dataclasses.dataclass
class Live:
    """What the live mission offered at each step, captured beside the recorder."""

    records: list[StepRecord] = dataclasses.field(default_factory=list)
    grids: list[dict[str, GridView]] = dataclasses.field(default_factory=list)
    scores: list[dict[str, np.ndarray]] = dataclasses.field(default_factory=list)
    flags: list[tuple[bool, bool]] = dataclasses.field(default_factory=list)
    frame_end: list[int] = dataclasses.field(default_factory=list)
    """File size after each step's frame (the recorder writes before this observer runs)."""


class Capture(Observer):
    def __init__(self, recorder: StateRecorder | None = None) -> None:
        self.live = Live()
        self.recorder = recorder

    def on_start(self, mission: MissionView, record: StepRecord) -> None:
        self.on_step(mission, record)

    def on_step(self, mission: MissionView, record: StepRecord) -> None:
        live = self.live
        live.records.append(record)
        live.grids.append({name: _copy_grid(g) for name, g in
                           (("terrain", mission.terrain_grid()),
                            ("belief", mission.belief_grid()))})
        live.scores.append({k: np.array(v) for k, v in mission.candidate_scores().items()})
        live.flags.append((mission.done, mission.complete))
        if self.recorder is not None:
            live.frame_end.append(self.recorder.bytes_written)


def _copy_grid(g: GridView) -> GridView:
    return GridView(np.array(g.xs), np.array(g.ys), {k: np.array(v) for k, v in g.layers.items()},
                    g.version)


TinyRun = tuple[Path, Live, Mission]
FakeLog = tuple[Path, Live]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> TinyRun:
    out = tmp_path_factory.mktemp("tiny_run")
    mission = Mission(load_scenario("tiny"), seed=0)
    recorder = StateRecorder(out, mission.seed, mission.options.as_dict(),
                             keyframe_every=KEYFRAME_EVERY)
    capture = Capture(recorder)
    drive(mission, StopRule.fixed(TINY_STEPS), [recorder, capture])
    return out, capture.live, mission


@pytest.fixture()
def fake_log(tmp_path: Path) -> FakeLog:
    """A fast recorded run of the app tests' fake mission (no GP, no MPC)."""
    mission = fm.make_mission(fm.fake_scenario(), 0)
    recorder = StateRecorder(tmp_path, 0, {"wind_mid": False}, keyframe_every=4)
    capture = Capture(recorder)
    drive(mission, StopRule.fixed(30), [recorder, capture])
    return tmp_path / STATE_LOG_NAME, capture.live


# -- a generic, field-by-field comparison (new dataclass fields are compared too) --------------


def assert_same(a: Any, b: Any, where: str = "record") -> None:
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b, equal_nan=True), where
    elif isinstance(a, tuple | list):
        assert isinstance(b, tuple | list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), where
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, float):
        # bit for bit: the same float64 (NaN included)
        assert isinstance(b, float) and struct.pack("<d", a) == struct.pack("<d", b), (
            f"{where}: {a!r} != {b!r}")
    else:
        assert a == b and type(a) is not float, f"{where}: {a!r} != {b!r}"


# -- read back ---------------------------------------------------------------------------------


def test_every_record_reads_back_bit_for_bit(tiny_run: TinyRun) -> None:
    out, live, _ = tiny_run
    log = read_state_log(out)
    assert (log.first_step, log.last_step) == (0, TINY_STEPS)
    assert not log.truncated and log.interrupted is False
    # in a scrambled order too: random access must not depend on what was read before
    order = np.random.default_rng(1).permutation(TINY_STEPS + 1)
    for k in [*range(TINY_STEPS + 1), *order]:
        assert_same(live.records[k], log.record(int(k)), f"step {k}")
    plans = [r.plan_m for r in live.records[-1].robots]
    assert all(p.shape == (load_scenario("tiny").mpc.horizon + 1, 3) for p in plans)
    assert any(e for r in live.records for e in r.events)  # the run had events to compare


def test_grids_read_back_within_the_quantization_bound(tiny_run: TinyRun) -> None:
    out, live, _ = tiny_run
    log = read_state_log(out)
    order = np.random.default_rng(2).permutation(TINY_STEPS + 1)
    worst = 0.0
    for k in [*order, *range(TINY_STEPS + 1)]:
        for name in ("terrain", "belief"):
            want, got = live.grids[k][name], log.grid(name, int(k))
            assert got.version == want.version
            assert np.array_equal(got.xs, want.xs) and np.array_equal(got.ys, want.ys)
            assert list(got.layers) == list(want.layers)
            for layer, values in want.layers.items():
                q = log.quantum(name, layer)
                err = np.max(np.abs(got.layers[layer] - values))
                assert got.layers[layer].shape == values.shape
                assert err <= q / 2 * (1 + 1e-9) + 1e-12 * np.max(np.abs(values)), (
                    f"{name}/{layer} at step {k}: error {err} > {q / 2}")
                worst = max(worst, err / q)
    assert worst > 0.25  # the layers were really quantized (the bound is what is tested)
    # the versions changed along the run, and the log holds an update for each change
    versions = [g["terrain"].version for g in live.grids]
    changes = [0] + [k for k in range(1, len(versions)) if versions[k] != versions[k - 1]]
    assert list(log.grid_update_steps("terrain")) == changes and len(changes) > 2 * KEYFRAME_EVERY


def test_candidate_scores_read_back(tiny_run: TinyRun) -> None:
    out, live, _ = tiny_run
    log = read_state_log(out)
    changed = 0
    for k in range(TINY_STEPS + 1):
        got = log.candidate_scores(k)
        assert list(got) == list(live.scores[k])
        for rid, values in live.scores[k].items():
            # stored as float32: exactly the float32 rounding of the live scores
            assert np.array_equal(got[rid], values.astype(np.float32).astype(np.float64))
            np.testing.assert_allclose(got[rid], values, rtol=2.0**-24, atol=0)
        before = live.scores[k - 1] if k > 0 else {}
        changed += any(r not in before or not np.array_equal(live.scores[k][r], before[r])
                       for r in live.scores[k])
    assert changed > 3


def test_quantized_candidate_scores(tmp_path: Path) -> None:
    mission = fm.make_mission(fm.fake_scenario(), 0)
    recorder = StateRecorder(tmp_path, 0, {}, score_quantum=1e-3)
    capture = Capture(recorder)
    drive(mission, StopRule.fixed(25), [recorder, capture])
    log = read_state_log(tmp_path)
    assert log.score_quantum == 1e-3
    seen = 0
    for k in [*range(26), 20, 3, 11]:
        got = log.candidate_scores(k)
        assert list(got) == list(capture.live.scores[k])
        for rid, values in capture.live.scores[k].items():
            assert got[rid].shape == values.shape
            assert np.max(np.abs(got[rid] - values)) <= 5e-4 + 1e-12
            seen += 1
    assert seen > 20


def test_events_and_event_steps(tiny_run: TinyRun) -> None:
    out, live, _ = tiny_run
    log = read_state_log(out)
    every = [e for r in live.records for e in r.events]
    assert list(log.events_between(0, TINY_STEPS)) == every
    for a, b in ((0, 0), (3, 17), (40, 90), (5, 4)):
        assert list(log.events_between(a, b)) == [e for e in every if a <= e.step <= b]
    for kinds in (EVENT_KINDS, ("found",), ("task_change", "delivered")):
        want = sorted({r.step for r in live.records for e in r.events if e.kind in kinds})
        assert list(log.event_steps(kinds)) == want
    assert log.event_steps(("found",))  # tiny's subjects are found within the run


def test_static_things_and_header(tiny_run: TinyRun) -> None:
    out, _, mission = tiny_run
    log = read_state_log(out)
    assert dataclasses.replace(log.scenario, source=mission.scenario.source) == mission.scenario
    assert log.scenario.source == mission.scenario.source
    assert log.seed == mission.seed and log.options == mission.options.as_dict()
    truth = mission.truth_grid()
    assert_same(truth, log.truth_grid(), "truth")
    assert np.array_equal(log.candidates(), mission.candidates())
    assert log.automata() == mission.automata()


def test_recording_does_not_change_the_mission(tiny_run: TinyRun) -> None:
    """The recorder asks for the display grids, which the headless mission never computes; the
    mission must make the same decisions all the same."""
    _, live, _ = tiny_run
    mission = Mission(load_scenario("tiny"), seed=0)
    records = [mission.initial_record]
    for _ in range(TINY_STEPS):
        records.append(mission.step())
    for k, (a, b) in enumerate(zip(records, live.records, strict=True)):
        assert_same(dataclasses.replace(a, stage_ms={}), dataclasses.replace(b, stage_ms={}),
                    f"step {k}")


def test_close_releases_the_file(fake_log: FakeLog) -> None:
    path, live = fake_log
    with read_state_log(path) as log:
        record, grid = log.record(7), log.terrain_grid(7)
    assert_same(live.records[7], record)  # what was read stays valid
    assert grid.layers["mean"].shape == live.grids[7]["terrain"].layers["mean"].shape
    with pytest.raises(StateLogError) as exc:
        log.record(8)
    _one_line(exc, path, "closed")
    with pytest.raises(StateLogError):
        log.terrain_grid(7)


def test_seek_is_independent_of_the_path_taken(tiny_run: TinyRun) -> None:
    """Forward play (cached delta sums), backwards, and jumps give the same arrays."""
    out, _, _ = tiny_run
    forward = read_state_log(out)
    jumper = read_state_log(out)
    fwd = {k: forward.terrain_grid(k).layers["std"] for k in range(TINY_STEPS + 1)}
    for k in reversed(range(TINY_STEPS + 1)):
        assert np.array_equal(jumper.terrain_grid(k).layers["std"], fwd[k])


# -- the MissionView -------------------------------------------------------------------------


def _what_a_viewer_reads(view: MissionView) -> tuple[int, int, int]:
    """Typed against the protocol: mypy checks that a ReplayMission may be passed here."""
    return (view.step_index, view.terrain_grid().version, len(view.candidates()))


def test_replay_mission_is_a_mission_view(tiny_run: TinyRun) -> None:
    out, live, mission = tiny_run
    replay = ReplayMission(out)
    assert isinstance(replay, MissionView)
    assert_same(live.records[0], replay.initial_record)
    for k in (0, 1, 37, TINY_STEPS, 12):
        record = replay.seek(k)
        assert_same(live.records[k], record)
        assert replay.record is record and replay.step_index == k
        assert (replay.done, replay.complete) == live.flags[k]
        assert _what_a_viewer_reads(replay) == (k, live.grids[k]["terrain"].version,
                                                len(mission.candidates()))
        assert replay.belief_grid().version == live.grids[k]["belief"].version
        assert list(replay.candidate_scores()) == list(live.scores[k])
        assert replay.automata() == mission.automata()
        assert replay.truth_grid().version == mission.truth_grid().version
    assert replay.seek(10_000).step == TINY_STEPS and replay.seek(-5).step == 0
    found = [k for k in replay.log.event_steps() if k > 0]
    replay.seek(0)
    assert replay.next_event_step() == found[0]
    replay.seek(TINY_STEPS)
    assert replay.previous_event_step() == found[-1]


def test_replay_does_not_import_the_mission() -> None:
    import subprocess
    import sys

    code = ("import sys, sar_viz.runs.replay, sar_viz.runs.statelog; "
            "print('sar_viz.mission' in sys.modules, 'casadi' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False"]


def test_the_scene_draws_a_replay(tiny_run: TinyRun) -> None:
    """The app's scene code, unchanged, driven by a ReplayMission: robots where they were."""
    import socket

    import viser

    from sar_viz.app.scene import scene as scene_mod
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out, live, _ = tiny_run
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        replay = ReplayMission(out)
        scene = scene_mod.MissionScene(server, replay)
        for k in (5, 60, 20):
            scene.update(replay.seek(k), replay, now_s=1000.0 + k)
            for robot in live.records[k].robots:
                assert np.allclose(scene.robot_frames[robot.id].position, robot.position_m)
    finally:
        server.stop()


# -- generic serialization -------------------------------------------------------------------


def test_records_round_trip_extra_and_fields_an_old_log_lacks(tmp_path: Path) -> None:
    from sar_viz.runs.statelog import _ENCODER, _RECORD_DECODER

    mission = fm.make_mission(fm.fake_scenario(), 0)
    record = dataclasses.replace(mission.step(),
                                 extra={"note": "x", "n": 3, "plan": np.arange(6.0).reshape(2, 3)})
    back = _RECORD_DECODER.decode(_ENCODER.encode(record))
    assert_same(dataclasses.replace(record, extra={}), dataclasses.replace(back, extra={}))
    assert back.extra["note"] == "x" and back.extra["n"] == 3
    assert np.array_equal(back.extra["plan"], record.extra["plan"])  # type: ignore[arg-type]
    # A log written before a field with a default existed reads back with the default.
    raw = msgspec.msgpack.decode(_ENCODER.encode(record),
                                 ext_hook=lambda c, d: msgspec.msgpack.Ext(c, bytes(d)))
    del raw["terrain_changed"]
    for robot in raw["robots"]:
        del robot["lateral_slope"], robot["carrying"]
    old = _RECORD_DECODER.decode(msgspec.msgpack.encode(raw))
    assert old.terrain_changed is True and all(r.lateral_slope == 0.0 and r.carrying is None
                                               for r in old.robots)


def test_a_non_finite_layer_is_stored_exactly(tmp_path: Path) -> None:
    """NaN at some steps only: the layer goes exact, then is keyed again inside grid deltas."""
    mission = fm.make_mission(fm.fake_scenario(), 0)
    original = mission.terrain_grid

    def terrain_grid() -> GridView:
        g = original()
        mean = g.layers["mean"].copy()
        if mission.step_index in (3, 4, 9):
            mean[3, 4] = np.nan
        return GridView(g.xs, g.ys, {**g.layers, "mean": mean, "big": np.full_like(mean, 1e300)},
                        g.version)

    mission.terrain_grid = terrain_grid  # type: ignore[method-assign]
    recorder = StateRecorder(tmp_path, 0, {}, keyframe_every=6)
    capture = Capture(recorder)
    drive(mission, StopRule.fixed(14), [recorder, capture])
    log = read_state_log(tmp_path)
    for k in [*range(15), 12, 5, 10, 4, 13, 2]:
        want, got = capture.live.grids[k]["terrain"], log.terrain_grid(k)
        assert np.array_equal(got.layers["big"], want.layers["big"])
        if k in (3, 4, 9):
            assert np.array_equal(got.layers["mean"], want.layers["mean"], equal_nan=True)
        for layer in ("mean", "std"):
            err = np.nanmax(np.abs(got.layers[layer] - want.layers[layer]))
            assert err <= log.quantum("terrain", layer) / 2 + 1e-12, (k, layer)


# -- damaged, foreign and missing logs -------------------------------------------------------


def _one_line(exc: pytest.ExceptionInfo[StateLogError], path: Path, *words: str) -> None:
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg, msg
    for w in words:
        assert w in msg, msg


def test_missing_log(tmp_path: Path) -> None:
    with pytest.raises(StateLogError) as exc:
        read_state_log(tmp_path)
    _one_line(exc, tmp_path / STATE_LOG_NAME, "no state log")
    with pytest.raises(StateLogError) as exc:
        read_state_log(tmp_path / "nowhere" / "statelog.bin")
    _one_line(exc, tmp_path / "nowhere", "no state log")


def test_foreign_files(tmp_path: Path) -> None:
    cases = {"empty.bin": b"", "text.bin": b"step,t_s\n0,0.0\n",
             "short.bin": MAGIC[:7], "random.bin": np.random.default_rng(0).bytes(5000)}
    for name, data in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(StateLogError) as exc:
            read_state_log(path)
        _one_line(exc, path)
        assert "not a" in str(exc.value) or "empty" in str(exc.value)


def test_another_format_version(fake_log: FakeLog) -> None:
    path, _ = fake_log
    data = bytearray(path.read_bytes())
    data[len(MAGIC)] = FORMAT_VERSION + 1
    path.write_bytes(bytes(data))
    with pytest.raises(StateLogError) as exc:
        read_state_log(path)
    _one_line(exc, path, f"version {FORMAT_VERSION + 1}", f"reads version {FORMAT_VERSION}")


def test_a_flipped_byte_reads_up_to_the_last_intact_step(fake_log: FakeLog) -> None:
    path, live = fake_log
    data = path.read_bytes()
    last = len(live.records) - 1
    for k, where in ((17, "body"), (5, "meta"), (last, "body"), (1, "meta")):
        path.write_bytes(data)
        frame = hl.step_frame(hl.read_frames(data), k)
        hl.flip_byte(path, frame, where)
        log = read_state_log(path)
        assert log.last_step == k - 1 and log.interrupted is None, (k, where)
        assert log.damage is not None and (log.damage.frame, log.damage.step) == (frame, k)
        assert log.warning("replaying") == (f"{path}: frame {frame} (step {k}) is damaged "
                                            f"(checksum mismatch); replaying steps 0..{k - 1}")
        assert_same(live.records[k - 1], log.record(k - 1))
        for name in ("terrain", "belief"):  # the grids before it decode
            assert log.grid(name, k - 1).version == live.grids[k - 1][name].version
        assert list(log.events_between(0, last)) == [e for r in live.records[:k]
                                                     for e in r.events]
        with pytest.raises(IndexError):
            log.record(k)
        log.close()
    # the end frame: every step is there, and the line says which frame it was
    path.write_bytes(data)
    hl.flip_byte(path, len(hl.read_frames(data)) - 1, "meta")
    log = read_state_log(path)
    assert log.last_step == last and log.damage is not None and log.damage.end_frame
    assert "(the end frame) is damaged (checksum mismatch)" in str(log.warning("replaying"))
    log.close()
    # nothing intact to read: the header or the first step
    for frame, words in ((0, ("corrupt frame at byte 16", "checksum mismatch")),
                         (1, ("frame 1 (the first step) is damaged (checksum mismatch)",
                              "no intact step before it"))):
        path.write_bytes(data)
        hl.flip_byte(path, frame)
        with pytest.raises(StateLogError) as exc:
            read_state_log(path)
        _one_line(exc, path, *words)


def test_any_flipped_byte_keeps_the_steps_before_its_frame(fake_log: FakeLog) -> None:
    """Anywhere after the header, its frame head included (a length that runs past the end
    reads as a file cut short): the log opens up to a step before the damaged frame."""
    path, live = fake_log
    data = path.read_bytes()
    for at in np.random.default_rng(3).integers(live.frame_end[0], len(data), size=12):
        damaged = bytearray(data)
        damaged[int(at)] ^= 0x5A
        path.write_bytes(bytes(damaged))
        # the damaged frame holds the first step whose frame ends after the byte (or it is
        # the end frame): every step before it reads
        last = next((k - 1 for k, end in enumerate(live.frame_end) if end > at),
                    len(live.frame_end) - 1)
        log = read_state_log(path)
        assert log.last_step == last, (at, log.warning("replaying"))
        line = log.warning("exporting")
        assert line is not None and "\n" not in line and str(path) in line, line
        assert_same(live.records[log.last_step], log.record(log.last_step))
        log.close()


BOMBS = {"1 TiB declared": (hl.tebibyte_declaration, f"declares {hl.TIB} bytes"),
         "3 GiB of zeros": (hl.zeros_bomb, f"declares {hl.BOMB_ZEROS} bytes"),
         "3 GiB of zeros, size left out": (lambda: hl.zeros_bomb(declared=False),
                                           "holds more than the")}
STEP_BLOBS = {  # where in which step's frame, and a step before it that still decodes
    "record": (17, ("record",), 16),
    "terrain delta": (13, ("grids", "terrain", "layers", "mean"), 12),
    "belief keyframe": (16, ("grids", "belief", "layers", "std"), 15),
    "scores": (16, ("scores", "quad_0"), 15),
    "terrain axes": (0, ("grids", "terrain", "xs"), None),
}


@pytest.mark.parametrize("bomb", list(BOMBS))
@pytest.mark.parametrize("blob", list(STEP_BLOBS))
def test_a_zstd_bomb_in_a_step_is_one_line_at_its_bound(fake_log: FakeLog, blob: str,
                                                        bomb: str) -> None:
    """A blob that declares (or decodes to) far more than its frame can hold: refused before
    anything that size is allocated, naming the file, the frame and the step. Unbounded, the
    1 TiB declaration was a MemoryError and the zeros took 3.3 GB and 21-34 s."""
    path, _ = fake_log
    step, where, before = STEP_BLOBS[blob]
    make, words = BOMBS[bomb]
    frames = hl.read_frames(path.read_bytes())
    index = hl.step_frame(frames, step)
    hl.edit_log(path, lambda fr: hl.put_blob(fr[index], where, make()))
    log = read_state_log(path)  # opening decodes no step blob
    t0 = time.perf_counter()
    with pytest.raises(FrameError) as exc:
        log.decode_step(step)
    assert time.perf_counter() - t0 < 1.0
    _one_line(exc, path, f"frame {index} (step {step}) is damaged", words)
    assert (exc.value.damage.frame, exc.value.damage.step) == (index, step)
    if before is not None:
        log.decode_step(before)  # the steps before it are intact
    with pytest.raises(FrameError):  # and it stays refused, at every read
        log.decode_step(step)


HEADER_BLOBS = {"truth layer": ("truth", "layers", "elevation"), "candidates": ("candidates",),
                "automata": ("automata",), "truth axes": ("truth", "xs")}


@pytest.mark.parametrize("bomb", list(BOMBS))
@pytest.mark.parametrize("blob", list(HEADER_BLOBS))
def test_a_zstd_bomb_in_the_header_is_one_line(fake_log: FakeLog, blob: str, bomb: str) -> None:
    path, _ = fake_log
    make, words = BOMBS[bomb]
    hl.edit_log(path, lambda fr: hl.put_blob(fr[0], HEADER_BLOBS[blob], make()))
    t0 = time.perf_counter()
    with pytest.raises(StateLogError) as exc:
        read_state_log(path)
    assert time.perf_counter() - t0 < 1.0
    _one_line(exc, path, "corrupt header frame", words)


def _set(frame: hl.Frame, path: tuple[Any, ...], value: Any) -> None:
    node = frame.meta
    for key in path[:-1]:
        node = node.setdefault(key, {})
    node[path[-1]] = value


HAND_MADE = {  # a step frame's meta, with a valid checksum, edited to ... -> what the line says
    "a robot the scenario lacks": (("scores", "stranger"), [0, 4], "not a robot of the scenario"),
    "a huge grid": (("grids", "terrain", "shape"), [100_000, 100_000], "(100000, 100000)"),
    "many layers": (("grids", "belief", "layers"),
                    {f"l{i}": ["key", 0, 1, 1] for i in range(50)}, "at most 8"),
    "a text reference": (("record",), "everything", "a blob reference"),
    "no done flag": (("done",), None, "not booleans"),
    "a float width": (("grids", "terrain", "layers", "mean"), ["delta", 0, 1, 1.5],
                      "a blob reference [0, 1, 1.5]"),
    "an unknown encoding": (("grids", "terrain", "layers", "mean"), ["zip", 0, 1, 1],
                            "a grid layer entry"),
    "the step skips": (("step",), 40, "step 40 follows step 16"),
}


@pytest.mark.parametrize("case", list(HAND_MADE))
def test_a_hand_made_step_frame_ends_the_log_before_it(fake_log: FakeLog, case: str) -> None:
    path, live = fake_log
    where, value, words = HAND_MADE[case]
    index = hl.step_frame(hl.read_frames(path.read_bytes()), 17)
    hl.edit_log(path, lambda fr: _set(fr[index], where, value))
    log = read_state_log(path)
    assert log.last_step == 16
    line = log.warning("replaying")
    assert line is not None and "\n" not in line, line
    assert line.startswith(f"{path}: frame {index} (step 17) is damaged (corrupt frame head: ")
    assert words in line and line.endswith("; replaying steps 0..16"), line
    assert_same(live.records[16], log.record(16))
    log.decode_step(16)


def test_cut_at_forgets_the_later_steps(fake_log: FakeLog) -> None:
    """What a full pass does when it meets a damaged step: the log ends before it."""
    path, live = fake_log
    log = read_state_log(path)
    log.decode_step(20)
    damage = Damage(19, 18, "corrupt record: x")
    log.cut_at(18, damage)
    assert log.last_step == 17 and log.interrupted is None and log.damage == damage
    assert log.warning("exporting") == (f"{path}: frame 19 (step 18) is damaged (corrupt "
                                        "record: x); exporting steps 0..17")
    assert max(log.grid_update_steps("terrain")) <= 17
    assert list(log.events_between(0, 30)) == [e for r in live.records[:18] for e in r.events]
    assert log.candidate_scores(17).keys() == live.scores[17].keys()
    with pytest.raises(IndexError):
        log.record(18)
    with pytest.raises(StateLogError) as exc:
        log.cut_at(0, Damage(1, 0, "corrupt record: y"))
    _one_line(exc, path, "frame 1 (step 0) is damaged", "no intact step before it")
    log.close()


def test_a_cut_log_reads_up_to_its_last_complete_step(fake_log: FakeLog) -> None:
    path, live = fake_log
    data = path.read_bytes()
    full = read_state_log(path)
    assert full.interrupted is False and not full.truncated
    cuts = np.random.default_rng(4).integers(1, len(data), size=25)
    for cut in [*cuts, live.frame_end[0] - 1, live.frame_end[0], live.frame_end[-1] + 3]:
        cut = int(cut)
        path.write_bytes(data[:cut])
        complete = [k for k, end in enumerate(live.frame_end) if end <= cut]
        if not complete:
            with pytest.raises(StateLogError) as exc:
                read_state_log(path)
            _one_line(exc, path)
            continue
        log = read_state_log(path)
        assert log.last_step == complete[-1] and log.interrupted is None
        assert log.truncated == (cut not in live.frame_end)
        k = log.last_step
        assert_same(live.records[k], log.record(k))
        for name in ("terrain", "belief"):
            assert log.grid(name, k).version == live.grids[k][name].version
            assert np.max(np.abs(log.grid(name, k).layers["mean"]
                                 - live.grids[k][name].layers["mean"])) <= 2.5e-4 + 1e-12
        with pytest.raises(IndexError):
            log.record(k + 1)


def _frame(meta: Any, body: bytes = b"") -> bytes:
    head = msgspec.msgpack.encode(meta)
    crc = zlib.crc32(body, zlib.crc32(head))
    return struct.pack("<III", len(head), len(body), crc) + head + body


def test_well_formed_frames_with_wrong_contents(fake_log: FakeLog, tmp_path: Path) -> None:
    path, live = fake_log
    data = path.read_bytes()
    start = MAGIC + bytes([FORMAT_VERSION])
    cases = {
        "list.bin": start + _frame([1, 2, 3]),
        "nohead.bin": start + _frame({"type": "step", "step": 0, "events": b"", "record": [0, 0]}),
        "badheader.bin": start + _frame({"type": "header"}) + data[live.frame_end[0]:],
    }
    for name, content in cases.items():
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(StateLogError) as exc:
            read_state_log(p)
        _one_line(exc, p, "corrupt")


# -- the run command ---------------------------------------------------------------------------


def test_run_records_by_default_and_no_record_turns_it_off(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert cli_main(["run", "--scenario", "tiny", "--steps", "4", "--out", str(out),
                     "--quiet"]) == 0
    log = read_state_log(out)
    assert log.last_step == 4 and log.interrupted is False
    assert log.scenario.name == "tiny"
    assert list(log.events_between(0, 4)) == _events_jsonl(out)
    # --overwrite replaces the whole run, the log included; --no-record writes none
    assert cli_main(["run", "--scenario", "tiny", "--steps", "2", "--out", str(out),
                     "--quiet", "--overwrite", "--no-record"]) == 0
    assert not (out / STATE_LOG_NAME).exists()
    assert (out / "summary.json").exists()


def _events_jsonl(out: Path) -> list[Event]:
    import json

    return [Event(**{"robot_id": None, "subject_id": None, **json.loads(line)})
            for line in (out / "events.jsonl").read_text().splitlines()]


def test_a_failing_mission_leaves_a_readable_interrupted_log(tmp_path: Path) -> None:
    mission = fm.make_mission(fm.fake_scenario(), 0)
    recorder = StateRecorder(tmp_path, 0, {})

    class FailAt(Observer):
        def on_step(self, m: MissionView, record: StepRecord) -> None:
            if record.step == 6:
                m.fail_next_step = True  # type: ignore[attr-defined]

    with pytest.raises(RuntimeError):
        drive(mission, StopRule.fixed(20), [recorder, FailAt()])
    log = read_state_log(tmp_path)
    assert log.last_step == 6 and log.interrupted is True and not log.truncated


def test_size_per_step_of_a_paper_default_run(tmp_path: Path) -> None:
    """The early steps change the maps most; the budget is 20 MB per 1000 steps."""
    mission = Mission(load_scenario("paper_default"), seed=0)
    recorder = StateRecorder(tmp_path, 0, mission.options.as_dict())
    drive(mission, StopRule.fixed(40), [recorder])
    log = read_state_log(tmp_path)
    per_step = log.size_bytes / len(log.steps)
    assert per_step * 1000 <= 20e6, f"{per_step:.0f} bytes a step"
    parts = log.size_breakdown()
    assert sum(parts.values()) == log.size_bytes  # every byte accounted for


def test_a_header_scenario_bomb_is_refused_as_a_scenario_file_is(fake_log: FakeLog) -> None:
    """The scenario a log carries is a file the user was sent: the same linear pre-scan as any
    scenario file (a dotted key of 20 000 parts took tomllib 12 s and 1.6 GB)."""
    import time

    path, _ = fake_log
    bomb = ".".join(["a"] * 20_000) + " = 1\n"
    hl.edit_log(path, lambda fr: fr[0].meta.__setitem__("scenario_toml", bomb))
    t0 = time.process_time()
    with pytest.raises(StateLogError, match="expected a key of at most 4 dotted parts, got "
                                            "20000"):
        read_state_log(path)
    assert time.process_time() - t0 < 2.0
