"""Claims: which run works on which shard, so that several runs of one stage on one dataset share the work.

A claim is an exclusive `flock` on `shards/.<shard>.<stage>.lock`, held while one run processes the shard. The
kernel drops it when its holder exits or is killed, so a dead run never leaves a stale claim; a run that finds a
shard claimed moves on and comes back to it at the end, waits for the claim, and does the shard itself if its
holder died before finishing it. The lock file is deleted by its holder, and a run that got the lock of a file
deleted meanwhile takes it again. On file systems without locks (some cluster mounts) claims always succeed:
split the work with `--num-shards K --shard-index i` there.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from pathlib import Path
from typing import Iterator

from echo_data.store import layout

_NO_LOCKS = (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)


def claim_path(root: Path | str, shard: str, stage: str) -> Path:
    return layout.shards_dir(root) / f".{shard}.{stage}.lock"


@contextlib.contextmanager
def claim(root: Path | str, shard: str, stage: str, wait: bool = False) -> Iterator[bool]:
    """Hold the claim of `stage` on shard `shard` (a name like shard-00003) for the `with` block: yields True, or
    False at once when another process holds it and not `wait` (with `wait`, blocks until it is free)."""
    path = claim_path(root, shard, stage)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            yield False
            return
        except OSError as exc:
            os.close(fd)
            if exc.errno not in _NO_LOCKS:
                raise
            yield True
            return
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # its holder deleted the file after we opened it: lock the file at the path now
    try:
        yield True
    finally:
        Path(path).unlink(missing_ok=True)  # while still locked, so no one locks a file about to vanish
        os.close(fd)


def sweep_free_claims(root: Path | str) -> None:
    """Delete the claim files no process holds (left by killed runs; the next claim would delete them anyway)."""
    for path in layout.shards_dir(root).glob(".*.lock"):
        shard, _, stage = path.name[1:-len(".lock")].partition(".")
        with claim(root, shard, stage):
            pass


@contextlib.contextmanager
def dataset_lock(root: Path | str, name: str) -> Iterator[None]:
    """An exclusive lock on `root/.<name>.lock` for read-modify-write steps (dataset.json, episodes.parquet, the
    teacher's basis) shared by every process on the dataset."""
    with open(Path(root) / f".{name}.lock", "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX)
        except OSError as exc:
            if exc.errno not in _NO_LOCKS:
                raise
        yield
