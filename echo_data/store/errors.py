"""Errors raised for bad datasets: each names the file and how to fix it."""
from __future__ import annotations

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


class StageConflict(DatasetError):
    """A stage is run with parameters other than the ones already recorded for it."""
