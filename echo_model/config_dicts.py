"""Frozen dataclass configs <-> plain JSON-able dicts, so run.json and every checkpoint carry the exact config."""
from __future__ import annotations

import dataclasses
import typing


def to_dict(config) -> dict:
    """A nested frozen dataclass as plain JSON-able dicts (tuples become lists)."""
    return dataclasses.asdict(config)


def from_dict(cls, data: dict):
    """Inverse of `to_dict`: rebuilds nested dataclasses and tuples; unknown keys raise TypeError."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise TypeError(f"{cls.__name__} has no field(s) {', '.join(sorted(unknown))}")
    kwargs = {}
    for key, value in data.items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint):
            value = from_dict(hint, value)
        elif typing.get_origin(hint) is tuple:
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)
