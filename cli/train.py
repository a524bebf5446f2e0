"""`echo-train`: model training commands. Flags of the training and model settings come from TrainConfig and the
model configs (cli/config_flags.py), their defaults from the named recipes (echo_model.recipes)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import typer

from cli import train_policy
from cli.common import DEVICE_HELP, RESUME_HELP, user_errors
from cli.config_flags import config_flags, recipe_option
from echo_model.pretrain.config import PretrainConfig
from echo_model.training.config import TrainConfig

app = typer.Typer(help="ECHO training: event encoder pretraining and the policy.", no_args_is_help=True,
                  add_completion=False, rich_markup_mode=None)

@app.callback()
def main() -> None:
    """Train the ECHO models on format v1 datasets."""


@app.command()
@config_flags(TrainConfig, "pretrain")
@config_flags(PretrainConfig, "pretrain", "model", names=("variant",), into="model_overrides")
def pretrain(
    datasets: list[Path] = typer.Argument(..., help="dataset directories with teacher features "
                                                    "(echo-data cache-teacher)"),
    out: Path = typer.Option(..., "--out", help="run directory: checkpoints, metrics.jsonl, held-out report"),
    recipe: str = recipe_option("pretrain"),
    device: str = typer.Option("auto", "--device", help=DEVICE_HELP),
    resume: bool = typer.Option(False, "--resume", help=RESUME_HELP),
    overrides: dict | None = None,
    model_overrides: dict | None = None,
) -> None:
    """Pretrain the event encoder: warp + synthesis reconstruction of the teacher's future features, MDC, variance."""
    from echo_model.pretrain.trainer import pretrain as run_pretrain, report_table
    from echo_model.recipes import recipe as find_recipe
    from echo_model.training.device import distributed_from_env

    try:
        chosen = find_recipe("pretrain", recipe)
        model_config = replace(chosen.model, **model_overrides)
        train_config = replace(chosen.train, **overrides)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    with user_errors():
        try:
            result = run_pretrain(datasets, out, model_config, train_config, device=device, resume=resume,
                                  echo=typer.echo)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
    if distributed_from_env().rank == 0:
        typer.echo(report_table(result))
        typer.echo(result.summary)


@app.command()
def plot(
    run: Path = typer.Argument(..., help="run directory of echo-train pretrain or policy"),
    out: Path = typer.Option(Path("curves.png"), "--out", help="PNG file to write"),
) -> None:
    """Training curves of a run (every logged loss term and the learning rate against the step) as a PNG."""
    from echo_model.training.plot import plot_run

    with user_errors():
        summary = plot_run(run, out)
    typer.echo(summary)


train_policy.register(app)
