"""Saving and opening scenario files from the Edit folder.

- `Save scenario` sends the edited scenario, as the TOML the loader reads back (`validated`), to
  the browser that asked, and writes it into the server's save folder only when asked to and
  allowed (`sar-viz serve --save-dir`, default `scenarios/`), through the runs layer's
  `SaveFolder` (a bare name, written to a fresh file renamed into place; never over a symbolic
  link or a file with other hard links; an existing file replaced only when confirmed).
- `Open scenario` checks an uploaded file as the loader checks one on disk, from its bytes
  (`scenario_from_upload`): nothing is read from the server's disk by name.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import viser

from sar_viz.app.commands import OpenScenario, SaveScenario
from sar_viz.app.edit.editing import (
    EDITED_SOURCE,
    MAX_UPLOAD_BYTES,
    EditError,
    save_name_problem,
    scenario_from_upload,
    validated,
)
from sar_viz.config import Scenario
from sar_viz.runs.files import RefusedWrite, SaveFolder
from sar_viz.scenario import scenario_to_toml


def default_file_name(scenario: Scenario) -> str:
    """What `File name` says until someone types another."""
    return f"{scenario.name}_edited.toml"


class ScenarioFiles:
    """Downloads, writes on the server and uploads of scenario files.

    Args:
        server: The viser server (downloads go to the asking client).
        save_dir: Folder `Save scenario` may write into (None: only downloads).
    """

    def __init__(self, server: viser.ViserServer, save_dir: Path | None) -> None:
        self.server = server
        self.folder = None if save_dir is None else SaveFolder(save_dir)

    @property
    def can_write(self) -> bool:
        return self.folder is not None

    @property
    def folder_name(self) -> str:
        """The save folder as browsers are told of it: its last part (not the server's path)."""
        return "" if self.folder is None else f"{self.folder.path.name}/"

    def save(self, command: SaveScenario, edited: Scenario) -> str:
        """Send `edited` (checked by the loader first) to the asking client, and write it on
        the server when the command says so; what was done, as a note. EditError or
        ScenarioError when it cannot be saved."""
        scenario = validated(edited)
        text = scenario_to_toml(replace(scenario, source=EDITED_SOURCE))
        name = command.file_name.strip() or default_file_name(scenario)
        problem = save_name_problem(name)
        if problem is not None:
            raise EditError(f"Save scenario: {problem}")
        client = self.server.get_clients().get(command.client_id)
        if client is not None:
            client.send_file_download(name, text.encode("utf-8"), save_immediately=True)
        done = f"sent {name} to client {command.client_id}"
        if command.write_on_server:
            done += "; " + self._write(name, text, command.overwrite)
        return done

    def _write(self, name: str, text: str, overwrite: bool) -> str:
        if self.folder is None:
            raise EditError("Save scenario: this server writes no files")
        where = f"the server's save folder {self.folder_name}"
        try:
            self.folder.write_file(name, text, overwrite=overwrite)
        except FileExistsError:
            raise EditError(f"Save scenario: {name!r} exists in {where}; check `Overwrite an "
                            "existing file` to replace it") from None
        except RefusedWrite as exc:
            raise EditError(f"Save scenario: {exc}; not written") from None
        except (OSError, ValueError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise EditError(f"Save scenario: could not write {name!r} in {where} "
                            f"({type(exc).__name__}: {reason})") from None
        return f"wrote {name} in {where}"

    @staticmethod
    def read_upload(command: OpenScenario) -> Scenario:
        """The uploaded scenario, checked like a file on disk (ScenarioError if it is not one)."""
        return scenario_from_upload(command.filename, command.content)

    @staticmethod
    def refusal(reason: str) -> str:
        """The guard's reason for refusing an upload, as the Edit folder shows it (its size
        limits, in the folder's own words)."""
        if "size_bytes" in reason or "part_count" in reason or "wrong size" in reason:
            reason = f"expected a file of at most {MAX_UPLOAD_BYTES // 1024} KiB"
        return f"Open scenario: {reason}"
