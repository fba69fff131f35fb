"""The static folder `sar-viz export` writes: the viewer page and the recording beside it."""

from __future__ import annotations

from pathlib import Path

from sar_viz.runs.rundir import RunDirError

__all__ = ["EXPORT_FILES", "write_export"]

EXPORT_FILES = ("index.html", "mission.viser")
"""What an export writes (and replaces in a folder that holds an earlier export)."""


def write_export(out_dir: Path, client_html: Path, head_script: str,
                 recording: bytes) -> dict[str, int]:
    """Write a static viewer folder: `index.html` (the viewer page `client_html` with
    `head_script` run first in its <head>) and `mission.viser` (the recording). The folder may
    be new, empty or hold an earlier export; RunDirError if it holds anything else (the export
    never deletes what it did not write). Returns each file's size in bytes."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise RunDirError(f"{out_dir}: exists and is not a directory")
    if out_dir.is_dir():
        other = sorted(p.name for p in out_dir.iterdir() if p.name not in EXPORT_FILES)
        if other:
            raise RunDirError(f"{out_dir}: holds other files ({', '.join(other[:3])}); choose "
                              "a new or empty --out")
    try:
        page = client_html.read_text()
    except OSError as exc:
        raise RunDirError(f"{client_html}: cannot read viser's client ({exc.strerror or exc})"
                          ) from None
    head = page.find("<head>")
    if head < 0:
        raise RunDirError(f"{client_html}: no <head> in viser's client page")
    head += len("<head>")
    page = page[:head] + head_script + page[head:]
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "index.html").write_text(page)
    (out_dir / "mission.viser").write_bytes(recording)
    return {name: (out_dir / name).stat().st_size for name in EXPORT_FILES}
