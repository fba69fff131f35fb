"""The scenarios the app may load: what the dropdown offers, fixed when the server starts.

A browser can only pick a label from this list; the label is looked up here and only its
source (a bundled name or a file named at start) reaches the loader, so no string a client sends
ever names a file (docs/network.md).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from sar_viz.config import Scenario

LoadScenario = Callable[[str], Scenario]
ListScenarios = Callable[[], list[tuple[str, str]]]


class CatalogError(ValueError):
    """A scenario folder that cannot be listed as asked: one clear line."""


def _bundled_load(name_or_path: str) -> Scenario:
    from sar_viz.scenario import load_scenario

    return load_scenario(name_or_path)


def _bundled_list() -> list[tuple[str, str]]:
    from sar_viz.scenario import list_scenarios

    return list(list_scenarios())


def scenario_files(scenarios: Sequence[str] = (), scenarios_dir: str | None = None
                   ) -> list[str]:
    """The scenario files the dropdown may load: those named with `--scenario` (paths, not
    bundled names) and every `*.toml` in `--scenarios-dir` at start (listed, not read)."""
    files = [s for s in scenarios if "/" in s or s.endswith(".toml")]
    if scenarios_dir is not None:
        folder = Path(scenarios_dir)
        if not folder.is_dir():
            raise CatalogError(f"--scenarios-dir {scenarios_dir!r}: not a directory")
        files += [str(p) for p in sorted(folder.glob("*.toml")) if p.is_file()]
    return list(dict.fromkeys(files))


class ScenarioCatalog:
    """The loader and the list of what it may load (`load`, `list_scenarios` default to the
    bundled scenarios of `sar_viz.scenario`; the app's tests give their fake's)."""

    def __init__(self, load: LoadScenario | None = None,
                 list_scenarios: ListScenarios | None = None,
                 extra_files: Sequence[str] = ()) -> None:
        self.load: LoadScenario = load or _bundled_load
        self._list = list_scenarios or _bundled_list
        self.extra_files = tuple(extra_files)

    def choices(self, current_label: str) -> dict[str, str]:
        """Dropdown label -> source: the current scenario, the listed ones, the extra files."""
        choices = {current_label: current_label}
        choices |= {name: name for name, _ in self._safe_list()}
        choices |= {path: path for path in self.extra_files}
        return choices

    def _safe_list(self) -> list[tuple[str, str]]:
        try:
            return list(self._list())
        except Exception as exc:  # noqa: BLE001 - the dropdown then shows only the current one
            print(f"warning: could not list scenarios: {exc}", file=sys.stderr)
            return []
