"""echo-train's flags come from TrainConfig and the model configs: one flag per field, named after it, help from the
field's doc, recipe defaults kept."""
from __future__ import annotations

import dataclasses
import inspect

import typer
from typer.testing import CliRunner

from cli.config_flags import config_flags, dataclass_flags
from cli.evaluate import app as eval_app
from cli.train import app
from echo_model.policy.config import PolicyConfig
from echo_model.policy.eval_config import EvalConfig
from echo_model.pretrain.config import PretrainConfig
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


def test_model_flags_come_from_the_model_configs_and_arrive_apart():
    seen = {}

    @config_flags(TrainConfig, "policy")
    @config_flags(PolicyConfig, "policy", "model", names=("variant", "mode", "dense_keysteps"), into="model_overrides")
    def command(overrides: dict | None = None, model_overrides: dict | None = None):
        seen.update(overrides=overrides, model_overrides=model_overrides)

    probe = typer.Typer()
    probe.command()(command)
    result = CliRunner().invoke(probe, ["--variant", "rgb", "--no-dense-keysteps", "--lr", "0.01"])
    assert result.exit_code == 0, result.output
    assert seen == {"overrides": {"lr": 0.01}, "model_overrides": {"variant": "rgb", "dense_keysteps": False}}


def test_model_flag_help_is_the_field_doc_with_the_recipes_values():
    fields = {f.name: f for f in dataclasses.fields(PolicyConfig)}
    fields["pretrain_variant"] = next(f for f in dataclasses.fields(PretrainConfig) if f.name == "variant")
    for command, names, shown in (("pretrain", ["pretrain_variant"], "tiny warp+synthesis, paper warp+synthesis"),
                                  ("policy", ["variant", "mode", "dense_keysteps"], "tiny full, base full")):
        out = " ".join(CliRunner().invoke(app, [command, "--help"], terminal_width=200).output.split())
        for name in names:
            assert " ".join(fields[name].metadata["help"].split()) in out
        assert shown in out
    assert "--dense-keysteps / --no-dense-keysteps" in out


def test_flags_of_a_config_without_recipes_default_to_its_fields():
    seen = {}

    @dataclass_flags(EvalConfig, ("evs", "episodes", "seed", "max_frames", "baselines"), into="settings")
    def command(settings: dict | None = None):
        seen.update(settings)

    probe = typer.Typer()
    probe.command()(command)
    result = CliRunner().invoke(probe, ["--ev", "-2", "--episodes", "3", "--no-baselines"])
    assert result.exit_code == 0, result.output
    defaults = {f.name: f.default for f in dataclasses.fields(EvalConfig)}
    assert seen == {"evs": (-2.0,), "episodes": 3, "seed": defaults["seed"], "max_frames": defaults["max_frames"],
                    "baselines": False}
    out = " ".join(CliRunner().invoke(eval_app, ["run", "--help"], terminal_width=200).output.split())
    assert "[default: 0.0, -4.0]" in out and f"[default: {defaults['episodes']}]" in out
    assert " ".join(dataclasses.fields(EvalConfig)[3].metadata["help"].split()) in out
