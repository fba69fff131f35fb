"""Saving and opening scenario files from the Edit folder.

- `Save scenario` sends the edited scenario, as the TOML the loader reads back (`validated`), to
  the browser that asked, and writes it into the server's save folder only when asked to and
  allowed (`sar-viz serve --save-dir`), through the runs layer's `write_text_in` (a bare name,
  no symlink followed, an existing file replaced only when confirmed).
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
from sar_viz.runs.files import write_text_in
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
        self.save_dir = save_dir

    @property
    def can_write(self) -> bool:
        return self.save_dir is not None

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
        if self.save_dir is None:
            raise EditError("Save scenario: this server writes no files")
        path = self.save_dir / name
        # `write_text_in` refuses both too; asked first, the message says what to do about it
        if path.is_symlink():
            raise EditError(f"Save scenario: {name!r} is a symbolic link; not written")
        if path.exists() and not overwrite:
            raise EditError(f"Save scenario: {name!r} exists on the server; check `Overwrite "
                            "an existing file` to replace it")
        try:
            write_text_in(self.save_dir, name, text, overwrite=overwrite)
        except (OSError, ValueError) as exc:
            raise EditError(f"Save scenario: could not write {name!r} "
                            f"({type(exc).__name__}: {exc})") from None
        return f"wrote {name} in the server's working directory"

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
