"""Errors raised for bad datasets: each names the file and how to fix it."""
from __future__ import annotations

import errno
from pathlib import Path


class DatasetError(Exception):
    """A problem with a dataset on disk, reported as one line: `<file>: <what> (<fix>)`."""

    def __init__(self, path: Path | str, message: str, fix: str = ""):
        self.path = Path(path)
        self.message = message
        self.fix = fix
        super().__init__(str(self))

    def __str__(self) -> str:
        text = f"{self.path}: {self.message}"
        return f"{text} ({self.fix})" if self.fix else text

    def __reduce__(self):  # rebuilt from its parts when it crosses from a worker process
        return type(self), (self.path, self.message, self.fix)


class StageConflict(DatasetError):
    """A stage is run with parameters other than the ones already recorded for it."""


RESUME = "what was stored before is kept; rerun the same command to resume"
_FIXES = {
    errno.ENOSPC: f"the disk is full: free space or choose another --out; {RESUME}",
    errno.EDQUOT: f"the disk quota is used up: free space or choose another --out; {RESUME}",
    errno.EFBIG: f"a file size limit was hit (ulimit -f): raise it or choose another --out; {RESUME}",
    errno.EACCES: "not writable for this user: choose another --out or fix the folder's permissions",
    errno.EPERM: "not writable for this user: choose another --out or fix the folder's permissions",
    errno.EROFS: "a read-only file system: choose another --out on a writable disk",
    errno.ENOTDIR: "a file stands where a folder is needed: choose another --out",
    errno.EEXIST: "a file stands where a folder is needed: choose another --out",
    errno.EISDIR: "a folder stands where a file is needed: choose another path",
    errno.ENOENT: "no such file or folder: check the path, or create the folder first",
}


def os_error(exc: OSError, path: Path | str | None = None) -> DatasetError:
    """A DatasetError for an operating system error (disk full, no permission, a file in the way): one line naming
    `path` (what was being written; else the file the system named) and what to do."""
    where = path if path is not None else (exc.filename if exc.filename is not None else "?")
    what = exc.strerror or str(exc) or type(exc).__name__
    return DatasetError(where, what[0].lower() + what[1:], _FIXES.get(exc.errno, f"check the disk and the path; {RESUME}"))
