"""File helpers: files written on a browser's behalf into one folder, and a file replaced in one
step.

A browser may name the file `sar-viz serve`'s `Save scenario` writes, so that write must land
in the save folder and nowhere else, whatever the folder already holds: `SaveFolder` (and
`write_text_in`, the same write without pinning the folder) work through one open descriptor
of the folder (`*at` system calls, so the folder cannot be swapped between check and write),
never open an existing file for writing (the new contents go to a fresh temporary file that is
then renamed into place: a rename replaces the directory entry, it never writes through a hard
link or a symbolic link), and refuse to replace a symbolic link, anything but a regular file,
or a file with more than one hard link (its contents are shared with a name elsewhere, perhaps
outside the folder: replacing this name would silently split them).
"""

from __future__ import annotations

import errno
import os
import secrets
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

__all__ = ["RefusedWrite", "SaveFolder", "replaced_atomically", "write_text_in"]

_DIR_FLAGS = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_NOFOLLOW", 0) \
    | getattr(os, "O_CLOEXEC", 0)
_NEW_FILE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) \
    | getattr(os, "O_CLOEXEC", 0)


class RefusedWrite(OSError):
    """A write refused before anything was written; the message says why in a few words
    (`is a symbolic link`, `has 2 hard links`, ...)."""


def bare_name_problem(name: str) -> str | None:
    """Why `name` is not a bare file name (None: it is one)."""
    if not name or name in (".", "..") or any(c in name for c in "/\\\0"):
        return f"{name[:60]!r} is not a bare file name"
    return None


class SaveFolder:
    """The one folder files named by a browser are written into (`sar-viz serve --save-dir`).

    It is created on the first write if missing. Its identity (device and inode) is pinned the
    first time it is seen (here if it exists, else when it is created): a folder later replaced
    by another one, or by a symbolic link, is refused rather than written into.

    Args:
        path: The folder (made absolute and resolved now: the operator's choice, links and all).
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path).resolve()
        self._identity: tuple[int, int] | None = None
        if self.path.exists():
            if not self.path.is_dir():
                raise NotADirectoryError(f"{self.path} is not a folder")
            st = os.stat(self.path)
            self._identity = (st.st_dev, st.st_ino)

    def write_file(self, name: str, text: str, *, overwrite: bool = False) -> Path:
        """Write `text` (UTF-8) as the file `name` directly inside the folder (see the module's
        docstring for what is refused). Raises ValueError for a bad name, FileExistsError when
        the file exists and not `overwrite`, RefusedWrite, or OSError."""
        problem = bare_name_problem(name)
        if problem is not None:
            raise ValueError(problem)
        created = False
        try:
            os.makedirs(self.path, 0o755)
            created = True
        except FileExistsError:
            pass
        dir_fd = _open_folder(self.path)
        try:
            st = os.fstat(dir_fd)
            identity = (st.st_dev, st.st_ino)
            if self._identity is None or created:
                self._identity = identity  # first seen, or made anew after it was removed
            elif identity != self._identity:
                raise RefusedWrite(f"the save folder {self.path.name!r} was replaced by another "
                                   "folder while the server ran (restart it to use the new one)")
            _write_at(dir_fd, name, text, overwrite)
        finally:
            os.close(dir_fd)
        return self.path / name


def write_text_in(folder: Path, name: str, text: str, *, overwrite: bool = False) -> Path:
    """Write `text` (UTF-8) as the file `name` directly inside the existing `folder`, as
    `SaveFolder.write_file` does (without pinning the folder's identity)."""
    problem = bare_name_problem(name)
    if problem is not None:
        raise ValueError(problem)
    dir_fd = _open_folder(Path(folder))
    try:
        _write_at(dir_fd, name, text, overwrite)
    finally:
        os.close(dir_fd)
    return Path(folder) / name


def _open_folder(path: Path) -> int:
    """A descriptor of the folder itself: a symbolic link in its place is refused (O_NOFOLLOW),
    so are a file and a FIFO (O_DIRECTORY: nothing is blocked on)."""
    try:
        return os.open(path, _DIR_FLAGS)
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.ENOTDIR):
            raise RefusedWrite(f"the save folder {path.name!r} is not a folder (a symbolic "
                               "link or a file is in its place)") from None
        raise


def _existing(dir_fd: int, name: str) -> os.stat_result | None:
    try:
        return os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
    except FileNotFoundError:
        return None


def _refusal(st: os.stat_result) -> str | None:
    """Why an existing entry may not be replaced (None: it may)."""
    if stat.S_ISLNK(st.st_mode):
        return "is a symbolic link"
    if not stat.S_ISREG(st.st_mode):
        return "is not a regular file"
    if st.st_nlink > 1:
        return (f"has {st.st_nlink} hard links (its contents are shared with another name, "
                "perhaps outside the folder)")
    return None


def _write_at(dir_fd: int, name: str, text: str, overwrite: bool) -> None:
    """The checks, then a fresh temporary file renamed into place, all relative to `dir_fd`."""
    st = _existing(dir_fd, name)
    if st is not None:
        refusal = _refusal(st)
        if refusal is not None:
            raise RefusedWrite(f"{name!r} {refusal}")
        if not overwrite:
            raise FileExistsError(errno.EEXIST, "exists", name)
    # A hidden name no browser may choose (a saved name never starts with '.').
    tmp = f".{name}.{secrets.token_hex(6)}.tmp"
    fd = os.open(tmp, _NEW_FILE_FLAGS, 0o644, dir_fd=dir_fd)
    try:
        try:
            view = memoryview(text.encode("utf-8"))
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        if overwrite:
            # A rename replaces the entry: a link swapped in after the check is unlinked from
            # this folder, never written through.
            os.replace(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
        else:
            _link_new(dir_fd, tmp, name)
    finally:
        try:
            os.unlink(tmp, dir_fd=dir_fd)
        except FileNotFoundError:
            pass  # renamed into place
    try:
        os.fsync(dir_fd)  # the rename itself survives a crash
    except OSError:
        pass  # some file systems cannot sync a folder; the file is written either way


def _link_new(dir_fd: int, tmp: str, name: str) -> None:
    """Give the written file its name only if nothing has it (FileExistsError otherwise, even
    for a file created after the check): a hard link fails rather than replace; where the file
    system has no hard links, the name is reserved with O_EXCL and then replaced."""
    try:
        os.link(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd, follow_symlinks=False)
        return
    except FileExistsError:
        raise
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK):
            raise
    os.close(os.open(name, _NEW_FILE_FLAGS, 0o644, dir_fd=dir_fd))
    os.replace(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)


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
