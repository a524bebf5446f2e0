"""`echo-eval`: evaluation commands."""
from __future__ import annotations

from pathlib import Path

import typer

from cli import evaluate_collect, evaluate_policy, evaluate_table
from cli.common import user_errors

app = typer.Typer(help="ECHO evaluation of trained runs.", no_args_is_help=True, add_completion=False,
                  rich_markup_mode=None)


@app.callback()
def main() -> None:
    """Evaluate runs made by echo-train."""


@app.command()
def pretrain(
    run: Path = typer.Argument(..., help="run directory of echo-train pretrain"),
    datasets: list[Path] = typer.Argument(None, help="datasets to evaluate on (all their episodes); "
                                                    "default: the run's own held-out episodes"),
    batch_size: int = typer.Option(8, "--batch-size", help="samples per batch"),
    batches: int = typer.Option(20, "--batches", help="at most this many batches"),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda or cuda:N"),
    workers: int = typer.Option(0, "--workers", help="DataLoader worker processes"),
    data: list[Path] = typer.Option(None, "--data", help="where the run's datasets are now, if they moved (matched "
                                                        "by fingerprint); repeat for several"),
) -> None:
    """Reconstruction error of the pretrained encoder vs the copy baseline and its warp branch, and MDC accuracy."""
    from echo_model.pretrain.heldout import evaluate_run, format_report

    if batch_size < 1 or batches < 1:
        raise typer.BadParameter(f"--batch-size and --batches must be >= 1, got {batch_size} and {batches}")
    with user_errors():
        report = evaluate_run(run, datasets or None, batch_size, batches, device, workers, data or None)
    typer.echo(format_report(report))


evaluate_policy.register(app)
evaluate_collect.register(app)
evaluate_table.register(app)
