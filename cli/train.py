"""`echo-train`: model training commands."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import typer

from cli import train_flags, train_policy
from cli.common import user_errors

app = typer.Typer(help="ECHO training: event encoder pretraining and the policy.", no_args_is_help=True,
                  add_completion=False, rich_markup_mode=None)


@app.callback()
def main() -> None:
    """Train the ECHO models on format v1 datasets."""


@app.command()
def pretrain(
    datasets: list[Path] = typer.Argument(..., help="dataset directories with teacher features "
                                                    "(echo-data cache-teacher)"),
    out: Path = typer.Option(..., "--out", help="run directory: checkpoints, metrics.jsonl, held-out report"),
    preset: str = typer.Option("tiny", "--preset", help="model preset: tiny (CPU) or paper (~60M-parameter encoder)"),
    steps: int = train_flags.STEPS,
    batch_size: int = typer.Option(32, "--batch-size", help="global batch, split over DDP ranks (>= 2 per rank)"),
    lr: float = train_flags.LR,
    warmup_steps: int = train_flags.WARMUP_STEPS,
    device: str = train_flags.DEVICE,
    resume: bool = train_flags.RESUME,
    workers: int = train_flags.WORKERS,
    threads: int = train_flags.THREADS,
    seed: int = typer.Option(0, "--seed", help="seeds the model init and the sample stream"),
    holdout: float = train_flags.HOLDOUT,
    checkpoint_every: int = train_flags.CHECKPOINT_EVERY,
    eval_batches: int = train_flags.EVAL_BATCHES,
    variant: str = typer.Option("warp+synthesis", "--variant",
                                help="warp+synthesis (ECHO) or warp (ablation: warp head only, no gate)"),
) -> None:
    """Pretrain the event encoder: warp + synthesis reconstruction of the teacher's future features, MDC, variance."""
    from echo_model.config import TrainConfig, pretrain_preset
    from echo_model.train import distributed_from_env, pretrain as run_pretrain, report_table

    try:
        model_config = replace(pretrain_preset(preset), branches=variant)
        train_config = TrainConfig(steps=steps, batch_size=batch_size, lr=lr, warmup_steps=warmup_steps, seed=seed,
                                   workers=workers, threads=threads, holdout=holdout,
                                   checkpoint_every=checkpoint_every, eval_batches=eval_batches)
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


train_policy.register(app)
