"""The belief map in a helper process (`sar_viz.estimator.belief_process`): the same records as in
one process, to the bit, through resets, two MPC processes and a viewer reading from another
thread; a helper that fails leaves the map here with its data; no helper outlives its mission."""

from __future__ import annotations

import gc
import hashlib
import logging
import os
import pickle
import threading
from dataclasses import replace

import numpy as np
import pytest
from processes import alive

from sar_viz.estimator.belief_process import RemoteBeliefMap
from sar_viz.estimator.maps import BeliefMap
from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario


def _records(mission: Mission, steps: int) -> list[bytes]:
    """Each step's record, pickled with its timings cleared."""
    return [pickle.dumps(replace(mission.step(), stage_ms={})) for _ in range(steps)]


def _digest(records: list[bytes]) -> str:
    return hashlib.sha256(b"".join(records)).hexdigest()


@pytest.fixture(scope="module")
def reference() -> dict[str, list[bytes]]:
    """large_area in one process: 30 steps, a reset to seed 4, 12 steps."""
    m = Mission(load_scenario("large_area"), seed=0)
    try:
        first = _records(m, 30)
        m.reset(4)
        return {"first": first, "after_reset": _records(m, 12)}
    finally:
        m.close()


def test_the_helper_gives_the_same_records_to_the_bit_through_a_reset(reference):
    m = Mission(load_scenario("large_area"), seed=0, belief_process=True)
    try:
        assert isinstance(m.belief_map, RemoteBeliefMap) and m.belief_helper_pid is not None
        assert _digest(_records(m, 30)) == _digest(reference["first"])
        pid = m.belief_helper_pid
        earlier = m.belief_map
        X, b = earlier.data()
        m.reset(4)  # the same helper holds the new mission's map
        assert m.belief_helper_pid == pid and m.belief_map.in_helper  # type: ignore[union-attr]
        assert _digest(_records(m, 12)) == _digest(reference["after_reset"])
        # the earlier mission's map still answers, rebuilt here from what it was sent
        X2, b2 = earlier.data()
        np.testing.assert_array_equal(X2, X)
        np.testing.assert_array_equal(b2, b)
        assert not earlier.in_helper and m.belief_map.in_helper  # type: ignore[union-attr]
        assert 50.0 < (m.belief_helper_peak_rss_mb() or 0.0) < 1000.0
    finally:
        m.close()


def test_with_two_mpc_processes_and_a_viewer_reading_from_another_thread(reference):
    """What `sar-viz serve` runs: both helpers, and the display reading the belief while the
    mission steps (every exchange with the helper is one, under a lock)."""
    m = Mission(load_scenario("large_area"), seed=0, mpc_processes=2, belief_process=True)
    stop = threading.Event()
    seen: list[int] = []
    errors: list[BaseException] = []

    def viewer() -> None:
        try:
            while not stop.is_set():
                g = m.belief_map.grid()
                assert g.mean.shape == (100, 100) and np.all(np.isfinite(g.std))
                seen.append(g.version)
        except BaseException as exc:  # noqa: BLE001 - handed to the test's thread
            errors.append(exc)

    thread = threading.Thread(target=viewer)
    try:
        thread.start()
        records = _records(m, 30)
    finally:
        stop.set()
        thread.join()
        m.close()
    assert not errors and len(seen) > 5 and seen == sorted(seen)
    assert _digest(records) == _digest(reference["first"])


def test_a_killed_helper_leaves_the_map_here_with_its_data(caplog):
    m = Mission(load_scenario("large_area"), seed=0, belief_process=True)
    try:
        for _ in range(8):
            m.step()
        belief = m.belief_map
        assert isinstance(belief, RemoteBeliefMap)
        X, b = belief.data()
        version, n = belief.version, belief.n
        pid = m.belief_helper_pid
        assert pid is not None
        os.kill(pid, 9)
        with caplog.at_level(logging.WARNING, logger="sar_viz.estimator.belief_process"):
            X2, b2 = belief.data()  # rebuilt here from the training set and what was sent
        assert not belief.in_helper and m.belief_helper_pid is None
        assert any("stopped being used" in r.getMessage() for r in caplog.records)
        assert any("continues in this process" in r.getMessage() for r in caplog.records)
        np.testing.assert_array_equal(X2, X)
        np.testing.assert_array_equal(b2, b)
        assert (belief.version, belief.n) == (version, n)
        for _ in range(4):
            record = m.step()
        assert record.metrics.n_belief_points >= n
    finally:
        m.close()


def test_bad_points_are_refused_here_and_the_helper_keeps_serving():
    m = Mission(load_scenario("large_area"), seed=0, belief_process=True)
    try:
        m.step()
        with pytest.raises(ValueError, match="xy"):
            m.belief_map.add_no_subject([[1.0, float("nan")]])
        with pytest.raises(ValueError, match="xy"):
            m.belief_map.ucb(np.zeros((3, 3)), 1.0)
        assert m.belief_map.in_helper  # type: ignore[union-attr]
        with pytest.raises(AttributeError, match="helper process"):
            _ = m.belief_map.gp  # type: ignore[union-attr]
        m.step()
    finally:
        m.close()


def test_close_and_collection_stop_the_helper_and_a_small_map_starts_none():
    m = Mission(load_scenario("large_area"), seed=0, belief_process=True)
    pid = m.belief_helper_pid
    assert pid is not None and alive(pid)
    m.close()
    assert m.belief_helper_pid is None and not alive(pid)
    m = Mission(load_scenario("large_area"), seed=0, belief_process=True)
    pid = m.belief_helper_pid
    assert pid is not None
    del m
    gc.collect()
    assert not alive(pid)
    small = Mission(load_scenario("paper_default"), seed=0, belief_process=True)
    assert small.belief_helper_pid is None and isinstance(small.belief_map, BeliefMap)
    small.close()
