"""ECHO data: simulated and recorded wrist demonstrations in format v1.

`echo_data.open_dataset(path)` is the public entry point (see echo_data.api); it is imported on first use so that
`import echo_data` stays cheap for the command line.
"""
from __future__ import annotations

__all__ = ["open_dataset"]


def __getattr__(name: str):
    if name == "open_dataset":
        from echo_data.api import open_dataset

        return open_dataset
    raise AttributeError(f"module 'echo_data' has no attribute {name!r}")
