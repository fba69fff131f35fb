"""The architecture's rules that an import graph cannot state, and the old module paths.

The layer order itself, "only the app imports viser", "only the MPC and the dynamics import
CasADi", "only the Dask backend imports Dask" and "no cycles" are import-linter contracts in
pyproject.toml, checked by `lint-imports` in `make test`. Here: that the contract covers every
module (a new one cannot slip between the layers), that only the layers that own files touch
them, and that the deprecated old paths still lead to the moved modules.
"""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import pytest

from sar_viz import _moved

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sar_viz"
MODULES = sorted(PACKAGE.rglob("*.py"))
FILE_CALLS = {"open", "write_text", "read_text", "write_bytes", "read_bytes", "mkdir",
              "savefig", "unlink", "rmtree"}
OWN_FILES = ("runs/", "sweeps/", "scenario.py", "planner/mpc/compiled.py",
             # reads the elevation rasters a scenario names (`terrain.raster`,
             # `terrain_gp.prior_raster`): loader work, in the one module that bounds and
             # checks them; it never writes
             "geo/raster.py",
             # reads the GeoJSON a scenario names (`geo.features`): loader work, called only
             # by scenario.py, beside the geo frame it converts with; it never writes
             "geo/features.py",
             # reads /proc/self/status for a helper process's own peak memory (VmHWM: the
             # helper's ru_maxrss starts from its parent's); never a file a user names
             "helper_process.py")
"""The layers that read and write files; everything else goes through them. The MPC's solver
cache is the one module outside them: it keeps its own folder (`~/.cache/sar_viz/mpc`), never
a file a user names."""


def _rel(path: Path) -> str:
    return path.relative_to(PACKAGE).as_posix()


def _contracts() -> list[dict[str, object]]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    contracts: list[dict[str, object]] = config["tool"]["importlinter"]["contracts"]
    return contracts


def _layer_names(contract: dict[str, object]) -> set[str]:
    layers = contract["layers"]
    assert isinstance(layers, list)
    return {name.strip() for layer in layers for name in layer.replace(":", "|").split("|")}


def _children(package: Path) -> set[str]:
    """The modules and subpackages directly inside `package` (not `__init__`)."""
    names = {p.stem for p in package.glob("*.py") if p.stem != "__init__"}
    names |= {p.name for p in package.iterdir() if (p / "__init__.py").is_file()}
    return names


def _file_calls(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call):
            f = node.func
            name = getattr(f, "id", None) or getattr(f, "attr", "")
            if name in FILE_CALLS:
                found.add(name)
    return found


def test_there_are_modules_to_check() -> None:
    assert len(MODULES) > 40


@pytest.mark.parametrize(("container", "folder", "exempt"), [
    ("sar_viz", PACKAGE, {"_moved"}),
    ("sar_viz.app", PACKAGE / "app", set()),
])
def test_the_layer_contract_names_every_module(container: str, folder: Path,
                                               exempt: set[str]) -> None:
    contract = next(c for c in _contracts()
                    if c["type"] == "layers" and c["containers"] == [container])
    assert _layer_names(contract) == _children(folder) - exempt


@pytest.mark.parametrize("path", MODULES, ids=_rel)
def test_only_the_layers_that_own_files_touch_them(path: Path) -> None:
    if not _rel(path).startswith(OWN_FILES):
        assert not _file_calls(path), f"{_rel(path)} does file I/O: {_file_calls(path)}"


@pytest.mark.parametrize(("old", "new"), sorted(_moved.MOVED.items()))
def test_an_old_module_path_is_the_moved_module_with_a_warning(old: str, new: str) -> None:
    sys.modules.pop(old, None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        module = importlib.import_module(old)
    assert module is importlib.import_module(new)
    assert module.__spec__ is not None and module.__spec__.name == new
    assert any(issubclass(w.category, DeprecationWarning) and new in str(w.message)
               for w in caught)


def test_python_dash_m_on_an_old_path_runs_the_moved_module() -> None:
    done = subprocess.run([sys.executable, "-m", "sar_viz.app.probe", "--help"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "usage:" in done.stdout and "sar_viz.app.bench.probe" in done.stderr
