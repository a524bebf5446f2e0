"""Output files outside a dataset (view, export-mcap, the LeRobot export): a bad name is one error line, and each
file is written to a temporary name and renamed."""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

from echo_data.store.errors import DatasetError
from echo_data.store.tempnames import replacing, sweep_dead_temps, temp_path


def check_output_path(out: Path, suffixes: tuple[str, ...]) -> Path:
    """The output path if a file with one of `suffixes` can be written there; otherwise a DatasetError naming the
    wrong suffix, the missing folder or the folder in the way."""
    out = Path(out)
    names = " or ".join(suffixes) if len(suffixes) < 3 else ", ".join(suffixes[:-1]) + " or " + suffixes[-1]
    if out.suffix.lower() not in suffixes:
        raise DatasetError(out, "unknown output type", f"give a file name ending in {names}")
    if not out.parent.is_dir():
        raise DatasetError(out.parent, "no such folder", f"create it first (mkdir -p {out.parent})")
    if out.is_dir():
        raise DatasetError(out, "is a folder", f"give a file name ending in {names}")
    if not os.access(out.parent, os.W_OK):
        raise DatasetError(out.parent, "folder is not writable", "choose another output folder")
    return out


def output_temp(out: Path) -> Path:
    """The temporary name `out` is written to before it is renamed into place (`.<name>.tmp-<host>-<pid>`, as the
    dataset writers name theirs, echo_data.store.tempnames); the temps that killed writers left beside `out` are
    removed first."""
    out = Path(out)
    sweep_dead_temps(out.parent)
    return temp_path(out)


@contextlib.contextmanager
def writing(out: Path) -> Iterator[Path]:
    """`with writing(out) as tmp:` write to tmp (output_temp); renamed onto `out` when the block ends, removed if
    it raises."""
    output_temp(out)
    with replacing(out) as tmp:
        yield tmp
