"""The MPC's blocks on two processes (`sar_viz.planner.mpc.pool`): the same records as one process,
a deal that balances the lanes, and a helper that never outlives or breaks its mission."""

from __future__ import annotations

import gc
import itertools
import logging
import os
import pickle
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from processes import alive

from sar_viz.mission import Mission
from sar_viz.planner.mpc import second_core
from sar_viz.planner.mpc.pool import (
    LANES,
    BlockSolverPool,
    SolveJob,
    expected_cost,
    parse_processes,
)
from sar_viz.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _signature(mission: Mission) -> list[np.ndarray]:
    """Everything a step decided: every robot's planned states and inputs."""
    plan = mission.planner.plan
    assert plan is not None
    return [a for rid in sorted(plan.states) for a in (plan.states[rid], plan.inputs[rid])]


def _sent_to_helper(mission: Mission) -> list[int]:
    """Counts, per step, of the blocks the helper is sent (wraps the pool's deal)."""
    pool = mission.planner.mpc._pool
    deal = pool.deal
    counts: list[int] = []

    def counting(keyed_jobs):  # type: ignore[no-untyped-def]
        lanes = deal(keyed_jobs)
        counts.append(len(lanes[1]))
        return lanes

    pool.deal = counting  # type: ignore[method-assign]
    return counts


def test_two_processes_plan_exactly_as_one():
    """Bit for bit, step after step, on a team whose blocks change (pairs form and split)."""
    sc = load_scenario("large_team")
    one = Mission(sc, seed=3, mpc_processes=1)
    two = Mission(sc, seed=3, mpc_processes=2)
    try:
        assert one.planner.mpc.processes == 1 and two.planner.mpc.processes == 2
        sent = _sent_to_helper(two)
        for step in range(60):
            a, b = one.step(), two.step()
            for x, y in zip(_signature(one), _signature(two), strict=True):
                assert np.array_equal(x, y), f"step {step + 1}"
            # the whole record but its wall times, to the bit
            assert pickle.dumps(replace(a, stage_ms={})) == pickle.dumps(replace(b, stage_ms={}))
        assert two.planner.mpc.processes == 2  # the helper ran throughout
        assert sum(sent) > 0 and all(n > 0 for n in sent[5:]), sent
    finally:
        one.close()
        two.close()


def _jobs(shapes: list[tuple[int, int]]) -> list[tuple[object, SolveJob]]:
    empty = np.zeros(0)
    return [((f"r{i}",), SolveJob(shape, empty, empty, empty, empty, empty, 0, True, False))
            for i, shape in enumerate(shapes)]


@pytest.mark.parametrize("seed", range(25))
def test_the_deal_is_within_grahams_bound_of_the_best_split(seed: int):
    """Longest-first onto the least-loaded lane is within 7/6 of the best makespan on two
    lanes (Graham 1969), found here by brute force over every split."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 11))
    shapes = [(int(rng.integers(0, 4)), 0) if rng.random() < 0.5 else (0, 1) for _ in range(n)]
    shapes = [s if s != (0, 0) else (1, 0) for s in shapes]
    keyed = _jobs(shapes)
    pool = BlockSolverPool(None, None, "fatrop", {}, [], 1)  # type: ignore[arg-type]
    pool._iterations = {key: int(rng.integers(3, 20)) for key, _ in keyed if rng.random() < 0.8}
    costs = [expected_cost(job.shape, pool._iterations.get(key)) for key, job in keyed]
    lanes = pool.deal(keyed)
    assert len(lanes) == LANES
    assert sorted(i for lane in lanes for i in lane) == list(range(n))
    makespan = max(sum(costs[i] for i in lane) for lane in lanes)
    best = min(max(sum(c for c, side in zip(costs, split, strict=True) if side == k)
                   for k in range(LANES))
               for split in itertools.product(range(LANES), repeat=n))
    assert makespan <= 7 / 6 * best + 1e-9
    assert pool.deal(keyed) == lanes  # a function of the blocks and the iterations only


def test_processes_are_checked():
    assert parse_processes("1") == 1 and parse_processes(" AUTO ") in (1, 2)
    for bad in ("0", "3", "two", ""):
        with pytest.raises(ValueError, match="expected auto or 1 to 2"):
            parse_processes(bad)
    with pytest.raises(ValueError, match="MPC processes must be 1 to 2, got 3"):
        Mission(load_scenario("tiny"), mpc_processes=3)


def test_a_killed_helper_leaves_the_mission_running_in_one_process(caplog):
    mission = Mission(load_scenario("paper_default"), seed=0, mpc_processes=2)
    try:
        for _ in range(5):
            mission.step()
        pid = mission.planner.mpc.helper_pid
        assert pid is not None and mission.planner.mpc.helper_peak_rss_mb() > 50
        mission.planner.mpc._pool._helper.process.kill()  # type: ignore[union-attr]
        mission.planner.mpc._pool._helper.process.wait()  # type: ignore[union-attr]
        with caplog.at_level(logging.WARNING, logger="sar_viz.planner.mpc.pool"):
            for _ in range(10):
                record = mission.step()
        assert mission.planner.mpc.processes == 1 and mission.planner.mpc.helper_pid is None
        assert any("stopped being used" in r.getMessage() for r in caplog.records)
        assert any("lane 1 continues in this process" in r.getMessage() for r in caplog.records)
        assert record.mpc_status and mission.planner.plan is not None
        assert mission.planner.plan.ok
    finally:
        mission.close()


def test_close_and_collection_stop_the_helper():
    mission = Mission(load_scenario("tiny"), seed=0, mpc_processes=2)
    mission.step()
    pid = mission.planner.mpc.helper_pid
    assert pid is not None and alive(pid)
    mission.close()
    assert mission.planner.mpc.helper_pid is None and not alive(pid)
    mission.step()  # a closed mission still steps, in one process

    mission = Mission(load_scenario("tiny"), seed=0, mpc_processes=2)
    pid = mission.planner.mpc.helper_pid
    assert pid is not None
    process = mission.planner.mpc._pool._helper.process  # type: ignore[union-attr]
    del mission
    gc.collect()
    assert process.poll() is not None  # stopped and reaped


def test_a_script_without_a_main_guard_runs_once(tmp_path: Path):
    """The helper is a fresh `python -m sar_viz.planner.mpc.pool`, not multiprocessing's spawn,
    which would import the user's script again in the helper."""
    script = tmp_path / "plain.py"
    script.write_text(textwrap.dedent("""
        import sar_viz
        from sar_viz.mission import Mission
        from sar_viz.scenario import load_scenario

        print("script ran", flush=True)
        m = Mission(load_scenario("tiny"), seed=0, mpc_processes=2)
        m.step()
        print("processes", m.planner.mpc.processes, flush=True)
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("script ran") == 1 and "processes 2" in out.stdout
    assert "Traceback" not in out.stderr


def test_the_helper_imports_the_parents_sar_viz_not_one_in_the_working_directory(
        tmp_path: Path):
    """Run from a folder holding another `sar_viz` (a checkout of another version), the helper
    must still run the parent's code: `python -m` alone would import the folder's."""
    decoy = tmp_path / "sar_viz"
    (decoy / "planner" / "mpc").mkdir(parents=True)
    for init in (decoy, decoy / "planner", decoy / "planner" / "mpc"):
        (init / "__init__.py").write_text("")
    (decoy / "planner" / "mpc" / "pool.py").write_text("raise SystemExit('the decoy ran')\n")
    scripts = tmp_path / "scripts"
    scripts.mkdir()
    script = scripts / "two.py"
    script.write_text(textwrap.dedent("""
        import sar_viz
        from sar_viz.mission import Mission
        from sar_viz.scenario import load_scenario

        m = Mission(load_scenario("tiny"), seed=0, mpc_processes=2)
        m.step()
        print("from", sar_viz.__file__, "processes", m.planner.mpc.processes, flush=True)
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert f"from {ROOT / 'sar_viz' / '__init__.py'} processes 2" in out.stdout, out.stderr


def test_the_helper_leaves_signals_to_its_parent():
    """A SIGTERM to the process group (a service manager stopping `sar-viz run`) must not cut
    the helper off mid-step: the parent finishes the step, then closes the pipe."""
    import signal

    sc = load_scenario("paper_default")
    one = Mission(sc, seed=0, mpc_processes=1)
    two = Mission(sc, seed=0, mpc_processes=2)
    try:
        for _ in range(3):
            one.step()
            two.step()
        pid = two.planner.mpc.helper_pid
        assert pid is not None
        for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
            os.kill(pid, sig)
        for _ in range(5):
            a, b = one.step(), two.step()
            assert pickle.dumps(replace(a, stage_ms={})) == pickle.dumps(replace(b, stage_ms={}))
        assert two.planner.mpc.helper_pid == pid and alive(pid)
    finally:
        one.close()
        two.close()
    assert not alive(pid)


def test_auto_keeps_one_process_when_the_second_core_is_taken() -> None:
    """The probe run in a process pinned to one CPU (its child inherits the pin): the two
    copies share that core, the speed-up is near 1 and `auto` keeps one process."""
    code = ("import os; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))}); "
            "from sar_viz.planner.mpc import second_core as s; p = s.measure(cores=2); "
            "print(p.processes, p.speedup); print(p.reason)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.splitlines()
    processes, speedup = out[0].split()
    assert processes == "1" and float(speedup) < second_core.MIN_SPEEDUP, out
    assert "the second core is busy" in out[1]


def test_auto_on_one_core_does_not_measure() -> None:
    found = second_core.measure(cores=1)
    assert (found.processes, found.speedup) == (1, None) and "one core" in found.reason
    chosen = parse_processes("2")
    assert chosen == 2 and chosen.reason == "as asked"
