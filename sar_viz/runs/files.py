"""File helpers: one file written on a browser's behalf, and a file replaced in one step."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

__all__ = ["replaced_atomically", "write_text_in"]


def write_text_in(folder: Path, name: str, text: str, *, overwrite: bool = False) -> Path:
    """Write `text` (UTF-8) to the file `name` directly inside `folder`, and nowhere else.

    For a name that came from a browser (`sar-viz serve`'s `Save scenario`): `name` must be a
    bare file name (no separator, not `.` / `..`); the file is opened without following a
    symlink (`O_NOFOLLOW`: a link planted in the folder cannot send the write elsewhere),
    created only if absent unless `overwrite`, and must be a regular file (a FIFO or a device
    is refused, not blocked on). Raises ValueError for a bad name, FileExistsError, or OSError.
    """
    if not name or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise ValueError(f"{name[:60]!r} is not a bare file name")
    path = folder.resolve(strict=True) / name
    flags = (os.O_WRONLY | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
             | getattr(os, "O_NONBLOCK", 0) | (os.O_TRUNC if overwrite else os.O_EXCL))
    fd = os.open(path, flags, 0o644)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"{name!r} is not a regular file")
        data = text.encode("utf-8")
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)
    return path


@contextmanager
def replaced_atomically(path: Path, newline: str | None = None) -> Iterator[IO[str]]:
    """A text file to write that replaces `path` only once it is complete and closed: it is
    written as `<name>.tmp` beside `path`, then renamed over it (`os.replace`, atomic on one
    file system), so a kill mid-write leaves the old file, never half a new one."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline=newline) as f:
        yield f
    os.replace(tmp, path)
