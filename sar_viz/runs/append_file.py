"""A file a run appends to in whole pieces (a metrics row, a state log frame): each append is
written entirely or not at all.

A full disk (ENOSPC) or the file size limit (`ulimit -f`: EFBIG once SIGXFSZ is ignored) can
stop a write part way; the file is then cut back to where the piece began and the error
raised, so a reader never finds half a row or half a frame, and the run's files can be made to
end at the same step. Writes go straight to the file descriptor (no buffer that would hold
the rest of a failed piece and write it later, or fail again when the file is closed).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

__all__ = ["AppendFile"]


class AppendFile:
    """A file created (or emptied) at `path` and written by `append`; `size` is its length."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.size = 0

    @property
    def closed(self) -> bool:
        return self._fd < 0

    def append(self, data: bytes) -> None:
        """Write `data` at the end; on OSError the file is as it was before, and it raises."""
        start = self.size
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self._fd, view):]
        except OSError:
            # Shrinking needs no space and is within any size limit; should it fail too, the
            # first error is the one to report.
            with contextlib.suppress(OSError):
                self.truncate(start)
            raise
        self.size = start + len(data)

    def truncate(self, size: int) -> None:
        """Cut the file back to its first `size` bytes (what was appended since is gone)."""
        os.ftruncate(self._fd, size)
        os.lseek(self._fd, size, os.SEEK_SET)
        self.size = size

    def close(self) -> None:
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            os.close(fd)
