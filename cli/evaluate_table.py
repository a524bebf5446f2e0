"""`echo-eval table`: Table I from an evaluation log alone, rows pooling runs named on the command line."""
from __future__ import annotations

from pathlib import Path

import typer

from cli.common import user_errors
from cli.config_flags import dataclass_flags
from echo_model.policy.eval_config import EvalConfig


def register(app: typer.Typer) -> None:
    @app.command()
    @dataclass_flags(EvalConfig, ("evs", "episodes", "seed"), into="settings")
    def table(
        log: Path = typer.Argument(..., help="per-episode log of echo-eval run (.jsonl)"),
        row: list[str] = typer.Option(..., "--row", help="NAME=RUN[,RUN...]: one row pooling these runs' episodes "
                                                         "(run directory names as logged); repeat, first row first"),
        task: list[str] = typer.Option(..., "--task", help="task column; repeat for several"),
        out: Path = typer.Option(Path("results.md"), "--out", help="Markdown table; the .csv goes beside it"),
        settings: dict | None = None,
    ) -> None:
        """Write the tables of `echo-eval run --table-only` from the log alone: no run directory is opened, so runs
        of one recipe made on other machines (their directories gone) pool into one row."""
        from echo_model.policy.log_table import parse_row, write_log_tables

        with user_errors():
            try:
                config = EvalConfig(tasks=tuple(task), baselines=False, **settings)
                text = write_log_tables(log, [parse_row(r) for r in row], config, out)
            except ValueError as exc:
                raise typer.BadParameter(str(exc)) from None
        typer.echo(text)
        typer.echo(f"wrote {len(row)} rows from {log} -> {out}, {out.with_suffix('.csv')}")
