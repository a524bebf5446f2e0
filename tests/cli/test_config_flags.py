"""echo-train's training flags come from TrainConfig: one flag per field, named after it, recipe defaults kept."""
from __future__ import annotations

import dataclasses
import inspect

import typer
from typer.testing import CliRunner

from cli.config_flags import config_flags
from cli.train import app
from echo_model.training.config import TrainConfig


def test_one_flag_per_field_and_only_given_flags_override():
    seen = {}

    @config_flags(TrainConfig, "policy")
    def command(name: str = typer.Option("x", "--name"), overrides: dict | None = None):
        seen.update(name=name, overrides=overrides)

    params = inspect.signature(command).parameters
    assert [p for p in params if p != "name"] == [f.name for f in dataclasses.fields(TrainConfig)]
    probe = typer.Typer()
    probe.command()(command)
    result = CliRunner().invoke(probe, ["--steps", "7", "--lr", "0.01"])
    assert result.exit_code == 0, result.output
    assert seen == {"name": "x", "overrides": {"steps": 7, "lr": 0.01}}


def test_help_shows_every_field_with_the_recipes_defaults():
    for command, shown in (("pretrain", "tiny 0.001, paper 0.0001"), ("policy", "tiny 0.0005, base 0.0001")):
        out = CliRunner().invoke(app, [command, "--help"], terminal_width=200).output
        for f in dataclasses.fields(TrainConfig):
            assert "--" + f.name.replace("_", "-") in out
        assert shown in " ".join(out.split())
        assert "--variant" in out and "--recipe" in out
