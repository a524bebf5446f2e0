"""`echo-train policy`: the ECHO policy and the ablation rows of Table I."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import typer

from cli.common import DEVICE_HELP, RESUME_HELP, user_errors
from cli.config_flags import config_flags, recipe_option
from echo_model.policy.config import PolicyConfig
from echo_model.training.config import TrainConfig


def register(app: typer.Typer) -> None:
    @app.command()
    @config_flags(TrainConfig, "policy")
    @config_flags(PolicyConfig, "policy", "model",
                  names=("variant", "mode", "dense_keysteps", "dense_last_segment", "event_drop", "freeze_encoder",
                         "state_noise_m", "state_noise_rot"), into="model_overrides")
    def policy(
        datasets: list[Path] = typer.Argument(..., help="dataset directories (echo-data generate), one or more tasks"),
        out: Path = typer.Option(..., "--out", help="run directory: checkpoint, metrics.jsonl, held-out report"),
        encoder: Path = typer.Option(None, "--encoder", help="run directory of echo-train pretrain (needed by every "
                                                             "variant with a pretrained encoder)"),
        recipe: str = recipe_option("policy"),
        device: str = typer.Option("auto", "--device", help=DEVICE_HELP),
        resume: bool = typer.Option(False, "--resume", help=RESUME_HELP),
        overrides: dict | None = None,
        model_overrides: dict | None = None,
    ) -> None:
        """Train the prefix-expert flow-matching policy (one Table I variant) on keystep or chunk samples."""
        from echo_model.policy.heldout import format_offline
        from echo_model.policy.trainer import run_config, train_policy
        from echo_model.recipes import recipe as find_recipe
        from echo_model.training.device import distributed_from_env

        main_rank = distributed_from_env().rank == 0
        with user_errors():
            try:
                model = dict(model_overrides)
                config = run_config(recipe, model.pop("variant", None), model.pop("mode", None), encoder, **model)
                train_config = replace(find_recipe("policy", recipe).train, **overrides)
                result = train_policy(datasets, out, config, train_config, encoder_run=encoder, device=device,
                                      resume=resume, echo=typer.echo if main_rank else None)
            except ValueError as exc:
                raise typer.BadParameter(str(exc)) from None
        if main_rank:
            if result.report is not None:
                typer.echo(format_offline(result.report))
            typer.echo(result.summary)
