"""Command-line flags generated from a frozen config dataclass, so each default and help text lives once: in the
dataclass field (its `help` metadata) and in the named recipes (echo_model.recipes).

`@config_flags(TrainConfig, "pretrain")` adds `--batch-size` etc. for every field of TrainConfig to a typer
command. A flag left out keeps the recipe's value (its help lists each recipe's); the command receives the flags
that were given as `overrides={"batch_size": 8, ...}`.
"""
from __future__ import annotations

import dataclasses
import functools
import inspect
import typing

import typer

from echo_model.recipes import RECIPES


def config_flags(cls, kind: str, field_of_recipe: str = "train"):
    """Decorator: one `--field-name` option per field of `cls`; recipes of `kind` supply the defaults shown."""
    hints = typing.get_type_hints(cls)
    fields = dataclasses.fields(cls)

    def decorate(command):
        signature = inspect.signature(command)
        params = [p for p in signature.parameters.values() if p.name != "overrides"]
        for f in fields:
            values = ", ".join(f"{r.name} {getattr(getattr(r, field_of_recipe), f.name)}" for r in RECIPES.values()
                               if r.kind == kind)
            option = typer.Option(None, "--" + f.name.replace("_", "-"),
                                  help=f"{f.metadata['help']} (default: the recipe's; {values})")
            params.append(inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=option,
                                            annotation=typing.Optional[hints[f.name]]))

        @functools.wraps(command)
        def wrapper(**kwargs):
            given = {f.name: kwargs.pop(f.name) for f in fields}
            return command(**kwargs, overrides={k: v for k, v in given.items() if v is not None})

        wrapper.__signature__ = signature.replace(parameters=params)
        return wrapper

    return decorate
