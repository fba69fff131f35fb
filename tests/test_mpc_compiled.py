"""Compiled block solvers (`sar_viz.planner.mpc.compiled`): the same records as CasADi's virtual
machine, kept in a per-machine cache, compiled in a child process, and a compiler that fails
leaves the virtual machine in place.

Compiling takes ~25 s of gcc per block shape, so the module compiles tiny's three shapes once
into one cache folder; the rest of the suite runs with `SAR_VIZ_MPC_COMPILE=off` (conftest).
"""

from __future__ import annotations

import pickle
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from sar_viz.mission import Mission
from sar_viz.planner.mpc import compiled
from sar_viz.planner.mpc.block import BlockModels, BlockNLP
from sar_viz.scenario import load_scenario

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("mpc_cache")


def _records(mission: Mission, steps: int) -> list[bytes]:
    try:
        return [pickle.dumps(replace(mission.step(), stage_ms={})) for _ in range(steps)]
    finally:
        mission.close()


def _use(monkeypatch: pytest.MonkeyPatch, cache: Path, mode: str) -> None:
    monkeypatch.setenv("SAR_VIZ_CACHE_DIR", str(cache))
    monkeypatch.setenv("SAR_VIZ_MPC_COMPILE", mode)


def test_a_shape_compiles_in_the_background_and_the_next_build_loads_it(monkeypatch, cache):
    _use(monkeypatch, cache, "background")
    sc = load_scenario("tiny")
    models = BlockModels.for_team(sc.mpc, sc.biped, sc.quadrotor)
    first = BlockNLP(0, 1, models, sc.mpc.solver)
    assert not first.compiled  # the compile runs in a child meanwhile
    worker = compiled.COMPILED._worker
    assert worker is not None
    worker.join(timeout=600)
    (folder,) = [p for p in (cache / "mpc").iterdir() if (p / compiled.BLOB).exists()]
    assert not list(folder.glob("*.o")) and not list(folder.glob("*.c"))
    assert list(folder.glob("*.so"))
    assert not (folder / compiled.LOCK).exists()
    blob_mtime = (folder / compiled.BLOB).stat().st_mtime_ns
    second = BlockNLP(0, 1, models, sc.mpc.solver)
    assert second.compiled
    assert (folder / compiled.BLOB).stat().st_mtime_ns == blob_mtime  # loaded, not rebuilt


def test_a_reset_takes_a_solver_compiled_since_the_mission_was_built(monkeypatch, cache):
    """A reset renews a solver's state instead of loading it again (`BlockNLP.renew`), but a
    solver in the virtual machine whose compiled twin has reached the cache since is refused,
    so that the reset builds the block anew, on the compiled solver."""
    sc = load_scenario("tiny")
    models = BlockModels.for_team(sc.mpc, sc.biped, sc.quadrotor)
    _use(monkeypatch, cache, "off")
    in_vm = BlockNLP(0, 1, models, sc.mpc.solver)
    assert not in_vm.compiled and in_vm.renew()  # nothing to load while the cache is off
    _use(monkeypatch, cache, "wait")
    loaded = BlockNLP(0, 1, models, sc.mpc.solver)  # compiled now if it was not yet
    assert loaded.compiled and loaded.renew()
    assert not in_vm.renew()


def test_a_mission_on_compiled_solvers_has_the_same_records_to_the_bit(monkeypatch, cache):
    """tiny, 60 steps: every block of every shape on compiled solvers, against the virtual
    machine's; then a reset of the compiled mission (fresh compiled solvers) against a new
    one."""
    sc = load_scenario("tiny")
    _use(monkeypatch, cache, "off")
    expected = _records(Mission(sc, seed=3), 60)
    _use(monkeypatch, cache, "wait")
    mission = Mission(sc, seed=3)
    got = [pickle.dumps(replace(mission.step(), stage_ms={})) for _ in range(60)]
    built = mission.planner.mpc._solvers.built
    assert set(built) == {(1, 0), (2, 0), (0, 1)} and all(n.compiled for n in built.values())
    mission.reset(3)
    again = _records(mission, 60)
    first = next((i + 1 for i, (a, b) in enumerate(zip(expected, got, strict=True)) if a != b),
                 None)
    assert first is None, f"the compiled solvers' records differ from step {first}"
    assert again == expected


def test_a_failed_compile_is_recorded_and_the_virtual_machine_solves(monkeypatch, tmp_path):
    """No compiler on the PATH: the child fails, the failure is written to the cache, the
    block solves in the virtual machine, and the next build does not try again."""
    _use(monkeypatch, tmp_path, "wait")
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    sc = load_scenario("tiny")
    models = BlockModels.for_team(replace(sc.mpc, horizon=4), sc.biped, sc.quadrotor)
    nlp = BlockNLP(0, 1, models, sc.mpc.solver)
    assert not nlp.compiled
    (failed,) = (tmp_path / "mpc").glob(f"*/{compiled.FAILED}")
    assert failed.read_text().strip()  # what the child printed
    mtime = failed.stat().st_mtime_ns
    assert not BlockNLP(0, 1, models, sc.mpc.solver).compiled
    assert failed.stat().st_mtime_ns == mtime


def test_an_unknown_policy_is_off_and_the_cache_folder_follows_the_environment(monkeypatch,
                                                                               tmp_path):
    monkeypatch.setenv("SAR_VIZ_MPC_COMPILE", "sometimes")
    assert compiled.policy() == "off"
    monkeypatch.delenv("SAR_VIZ_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compiled.cache_dir() == tmp_path / "sar_viz" / "mpc"
