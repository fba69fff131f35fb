"""The layering rules of DESIGN.md, held by parsing every module's imports and calls."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "sar_viz"
MODULES = sorted(PACKAGE.rglob("*.py"))
FILE_CALLS = {"open", "write_text", "read_text", "write_bytes", "read_bytes", "mkdir",
              "savefig", "unlink"}


def _rel(path: Path) -> str:
    return path.relative_to(PACKAGE).as_posix()


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def _file_calls(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            name = getattr(f, "id", None) or getattr(f, "attr", "")
            if name in FILE_CALLS:
                found.add(name)
    return found


def test_there_are_modules_to_check():
    assert len(MODULES) > 10


@pytest.mark.parametrize("path", MODULES, ids=_rel)
def test_only_app_imports_viser(path: Path):
    if not _rel(path).startswith("app/"):
        assert "viser" not in _imports(path)


@pytest.mark.parametrize("path", MODULES, ids=_rel)
def test_only_models_and_mpc_import_casadi(path: Path):
    if _rel(path) not in ("models.py", "mpc.py", "mpc_block.py"):
        assert "casadi" not in _imports(path)


@pytest.mark.parametrize("path", MODULES, ids=_rel)
def test_only_scenario_report_statelog_and_sweep_touch_files(path: Path):
    if _rel(path) not in ("scenario.py", "report.py", "statelog.py", "sweep.py"):
        assert not _file_calls(path), f"{_rel(path)} does file I/O: {_file_calls(path)}"


@pytest.mark.parametrize("path", MODULES, ids=_rel)
def test_only_sweep_dask_imports_dask(path: Path):
    # the sweep engine, its files and the experiment run without a cluster; Dask is a backend
    if _rel(path) != "sweep_dask.py":
        assert not {"dask", "distributed"} & _imports(path)


def test_mission_core_knows_nothing_of_the_app():
    for path in MODULES:
        if not _rel(path).startswith(("app/", "cli.py", "benchmarks/")):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and node.module:
                    assert not node.module.startswith("sar_viz.app"), _rel(path)
