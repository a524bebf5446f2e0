"""Temporary names of what is being written, and the sweep that removes those a killed writer left behind.

Every file or folder of a dataset is first written as `.<name>.tmp-<host>-<pid>` beside its final place and then
renamed there, so readers never see half of it. A writer killed before the rename leaves its temp behind; the
next run on the same host removes every temp whose process is gone (temps of live writers, and those of other
hosts, whose processes cannot be checked from here, are left alone).
"""
from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
from pathlib import Path
from typing import Iterator

_MARK = ".tmp-"


def temp_path(final: Path | str) -> Path:
    """Where `final` is written before it is renamed into place."""
    final = Path(final)
    return final.with_name(f".{final.name}{_MARK}{socket.gethostname()}-{os.getpid()}")


@contextlib.contextmanager
def replacing(final: Path | str) -> Iterator[Path]:
    """A temp path to write `final`'s new content to: renamed onto `final` when the block ends, removed if it raises."""
    tmp = temp_path(final)
    try:
        yield tmp
        os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)


def _owner(name: str, host: str) -> int | None:
    """The pid of this host's writer that made temp `name` (the older `.tmp-<name>-<host>-<pid>` form too)."""
    match = re.search(rf"-{re.escape(host)}-(\d+)$", name)
    if not name.startswith(".") or _MARK not in name or match is None:
        return None
    return int(match[1])


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_dead_temps(directory: Path | str) -> list[Path]:
    """Remove the temps in `directory` (not below it) left by dead writers on this host; returns what it removed."""
    host = socket.gethostname()
    removed = []
    try:
        entries = list(os.scandir(directory))
    except (FileNotFoundError, NotADirectoryError):
        return removed
    for entry in entries:
        pid = _owner(entry.name, host)
        if pid is None or pid_alive(pid):
            continue
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(entry.path, ignore_errors=True)
        else:
            Path(entry.path).unlink(missing_ok=True)
        removed.append(Path(entry.path))
    return removed


def sweep_dataset_temps(root: Path | str) -> None:
    """Sweep the dataset's own folder and each folder in it (shards/, teacher/, imports/): where its files are
    written. Temps inside a shard are swept by the stage that writes there."""
    root = Path(root)
    sweep_dead_temps(root)
    for entry in os.scandir(root):
        if entry.is_dir(follow_symlinks=False) and not entry.name.startswith("."):
            sweep_dead_temps(entry.path)


def sweep_temps_below(root: Path | str) -> None:
    """Sweep `root` and every folder below it (an export's nested folders)."""
    for folder, dirs, _ in os.walk(root):
        dirs[:] = [d for d in dirs if _MARK not in d]  # a temp folder is removed whole, or belongs to a live writer
        sweep_dead_temps(folder)
