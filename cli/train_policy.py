"""`echo-train policy`: the ECHO policy and the ablation rows of Table I."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import typer

from cli.common import user_errors
from cli.config_flags import config_flags
from echo_model.policy.config import MODES, VARIANTS
from echo_model.training.config import TrainConfig


def register(app: typer.Typer) -> None:
    @app.command()
    @config_flags(TrainConfig, "policy")
    def policy(
        datasets: list[Path] = typer.Argument(..., help="dataset directories (echo-data generate), one or more tasks"),
        out: Path = typer.Option(..., "--out", help="run directory: checkpoint, metrics.jsonl, held-out report"),
        encoder: Path = typer.Option(None, "--encoder", help="run directory of echo-train pretrain (needed by every "
                                                             "variant with a pretrained encoder)"),
        variant: str = typer.Option(None, "--variant", help=f"Table I row, default the recipe's: {', '.join(VARIANTS)}"),
        mode: str = typer.Option(None, "--mode", help=f"{' or '.join(MODES)}, default the recipe's (keystep: H=1, "
                                                      f"the next keystep pose; chunk: H=16)"),
        dense_keysteps: bool = typer.Option(None, "--dense-keysteps/--sparse-keysteps", help="keystep mode: every "
                                            "frame is a sample aimed at the next keystep (ours; the paper samples "
                                            "keystep frames only); default the recipe's"),
        recipe: str = typer.Option("tiny", "--recipe", help="named settings: tiny (CPU) or base (GPU); flags below "
                                                            "replace single values"),
        device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N"),
        resume: bool = typer.Option(False, "--resume", help="continue the run in --out from its last checkpoint"),
        overrides: dict | None = None,
    ) -> None:
        """Train the prefix-expert flow-matching policy (one Table I variant) on keystep or chunk samples."""
        from echo_model.policy.heldout import format_offline
        from echo_model.policy.trainer import run_config, train_policy
        from echo_model.recipes import recipe as find_recipe
        from echo_model.training.device import distributed_from_env

        main_rank = distributed_from_env().rank == 0
        with user_errors():
            try:
                config = run_config(recipe, variant, mode, encoder, dense_keysteps)
                train_config = replace(find_recipe("policy", recipe).train, **overrides)
                result = train_policy(datasets, out, config, train_config, encoder_run=encoder, device=device,
                                      resume=resume, echo=typer.echo if main_rank else None)
            except ValueError as exc:
                raise typer.BadParameter(str(exc)) from None
        if main_rank:
            if result.report is not None:
                typer.echo(format_offline(result.report))
            typer.echo(result.summary)
