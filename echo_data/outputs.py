"""Checks shared by every command that writes one output file (view, export-mcap): a bad name is one error line."""
from __future__ import annotations

import os
from pathlib import Path

from echo_data.store.errors import DatasetError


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


def temporary_name(out: Path) -> Path:
    """A hidden name beside `out` to write to before renaming, so a killed run never leaves a half file at `out`."""
    out = Path(out)
    return out.with_name(f".{out.name}.tmp-{os.getpid()}")
