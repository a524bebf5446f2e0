"""`echo-train policy`: the ECHO policy and the ablation rows of Table I."""
from __future__ import annotations

from pathlib import Path

import typer

from cli import train_flags
from cli.common import user_errors


def register(app: typer.Typer) -> None:
    @app.command()
    def policy(
        datasets: list[Path] = typer.Argument(..., help="dataset directories (echo-data generate), one or more tasks"),
        out: Path = typer.Option(..., "--out", help="run directory: checkpoint, metrics.jsonl, held-out report"),
        encoder: Path = typer.Option(None, "--encoder", help="run directory of echo-train pretrain (needed by every "
                                                             "variant with a pretrained encoder)"),
        variant: str = typer.Option("full", "--variant", help="Table I row: rgb, rgb+event, full, no-foresight, "
                                    "no-context, no-event-context, no-pretrained-encoder, foresight-in-expert"),
        mode: str = typer.Option("keystep", "--mode", help="keystep (H=1, next keystep pose) or chunk (H=16)"),
        dense_keysteps: bool = typer.Option(False, "--dense-keysteps", help="keystep mode: every frame is a sample "
                                            "aimed at the next keystep (ours; the paper samples keystep frames only)"),
        preset: str = typer.Option("tiny", "--preset", help="model preset: tiny (CPU) or base (GPU)"),
        steps: int = train_flags.STEPS,
        batch_size: int = typer.Option(32, "--batch-size", help="global batch, split over DDP ranks"),
        lr: float = train_flags.LR,
        warmup_steps: int = train_flags.WARMUP_STEPS,
        device: str = train_flags.DEVICE,
        resume: bool = train_flags.RESUME,
        workers: int = train_flags.WORKERS,
        threads: int = train_flags.THREADS,
        seed: int = typer.Option(0, "--seed", help="seeds the model init, the sample stream and the flow noise"),
        holdout: float = train_flags.HOLDOUT,
        checkpoint_every: int = train_flags.CHECKPOINT_EVERY,
        eval_batches: int = train_flags.EVAL_BATCHES,
    ) -> None:
        """Train the prefix-expert flow-matching policy (one Table I variant) on keystep or chunk samples."""
        from echo_model.config import TrainConfig
        from echo_model.train import distributed_from_env
        from echo_model.train_policy import format_offline, run_config, train_policy

        main_rank = distributed_from_env().rank == 0
        with user_errors():
            try:
                config = run_config(preset, variant, mode, encoder, dense_keysteps)
                train_config = TrainConfig(steps=steps, batch_size=batch_size, lr=lr, warmup_steps=warmup_steps,
                                           seed=seed, workers=workers, threads=threads, holdout=holdout,
                                           checkpoint_every=checkpoint_every, eval_batches=eval_batches)
                result = train_policy(datasets, out, config, train_config, encoder_run=encoder, device=device,
                                      resume=resume, echo=typer.echo if main_rank else None)
            except ValueError as exc:
                raise typer.BadParameter(str(exc)) from None
        if main_rank:
            if result.report is not None:
                typer.echo(format_offline(result.report))
            typer.echo(result.summary)
