"""Command-line flags generated from a frozen config dataclass, so each default and help text lives once: in the
dataclass field (its `help` metadata) and in the named recipes (echo_model.recipes).

`@config_flags(TrainConfig, "pretrain")` adds `--batch-size` etc. for every field of TrainConfig to a typer
command. A flag left out keeps the recipe's value (its help lists each recipe's); the command receives the flags
that were given as `overrides={"batch_size": 8, ...}`. `names=` picks some fields only and `into=` names the
argument they arrive in, so one command can take flags of two configs (the model's and the training's). A field
holding a named object (a policy Variant) takes its name on the command line.

`@dataclass_flags(EvalConfig, names=(...), into="settings")` does the same for a config without recipes: the
flags' defaults are the fields' own.
"""
from __future__ import annotations

import dataclasses
import functools
import inspect
import typing

import typer

from echo_model.recipes import DEFAULT_RECIPE, RECIPES

_FLAG_TYPES = (bool, int, float, str)


def _shown(value) -> str:
    return str(getattr(value, "name", value))


def config_flags(cls, kind: str, field_of_recipe: str = "train", names: tuple[str, ...] | None = None,
                 into: str = "overrides"):
    """Decorator: one `--field-name` option per field of `cls` (or per field in `names`); the `field_of_recipe`
    config of the recipes of `kind` supplies the defaults shown; the command receives `into={field: value}`."""
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if names is None or f.name in names]

    def decorate(command):
        signature = inspect.signature(command)
        params = [p for p in signature.parameters.values() if p.name != into]
        for f in fields:
            values = ", ".join(f"{r.name} {_shown(getattr(getattr(r, field_of_recipe), f.name))}"
                               for r in RECIPES.values() if r.kind == kind)
            flag = "--" + f.name.replace("_", "-")
            flag_type = hints[f.name] if hints[f.name] in _FLAG_TYPES else str
            option = typer.Option(None, f"{flag}/--no-{flag[2:]}" if flag_type is bool else flag,
                                  help=f"{f.metadata['help']} (default: the recipe's; {values})")
            params.append(inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=option,
                                            annotation=typing.Optional[flag_type]))

        @functools.wraps(command)
        def wrapper(**kwargs):
            given = {f.name: kwargs.pop(f.name) for f in fields}
            return command(**kwargs, **{into: {k: v for k, v in given.items() if v is not None}})

        wrapper.__signature__ = signature.replace(parameters=params)
        return wrapper

    return decorate


def _flag_type(hint):
    """The typer annotation of a field: a tuple[X, ...] field is a repeatable flag (list[X])."""
    if typing.get_origin(hint) is tuple:
        return list[typing.get_args(hint)[0]]
    return hint if hint in _FLAG_TYPES else str


def dataclass_flags(cls, names: tuple[str, ...], into: str):
    """Decorator: one `--field-name` option (or the field's `flag` metadata) per field in `names` of a config
    without recipes, its default the field's default and its help the field's `help`; the command receives
    `into={field: value}` with every field (a repeatable flag's values as a tuple)."""
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.name in names]

    def decorate(command):
        signature = inspect.signature(command)
        params = [p for p in signature.parameters.values() if p.name != into]
        for f in fields:
            flag = f.metadata.get("flag", "--" + f.name.replace("_", "-"))
            flag_type = _flag_type(hints[f.name])
            option_names = f"{flag}/--no-{flag[2:]}" if flag_type is bool else flag
            default = list(f.default) if isinstance(f.default, tuple) else f.default
            params.append(inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, annotation=flag_type,
                                            default=typer.Option(default, option_names, help=f.metadata["help"])))

        @functools.wraps(command)
        def wrapper(**kwargs):
            given = {f.name: kwargs.pop(f.name) for f in fields}
            return command(**kwargs, **{into: {k: tuple(v) if isinstance(v, list) else v for k, v in given.items()}})

        wrapper.__signature__ = signature.replace(parameters=params)
        return wrapper

    return decorate


def recipe_option(kind: str):
    """The `--recipe NAME` option of a `kind` command, its help listing the registry's recipes of that kind."""
    names = ", ".join(f"{r.name} ({r.doc})" for r in RECIPES.values() if r.kind == kind)
    return typer.Option(DEFAULT_RECIPE, "--recipe", help=f"named settings, the flags below replace single values: {names}")
