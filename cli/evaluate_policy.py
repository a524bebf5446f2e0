"""`echo-eval run`: closed-loop success rates of policy runs in robosuite, as a Table I shaped Markdown and CSV."""
from __future__ import annotations

from pathlib import Path

import typer

from cli.common import user_errors
from cli.config_flags import dataclass_flags
from echo_model.policy.eval_config import EvalConfig


def register(app: typer.Typer) -> None:
    @app.command()
    @dataclass_flags(EvalConfig, ("evs", "episodes", "seed", "max_frames", "requery_frames", "noise_scale",
                                  "baselines", "pool_seeds"), into="settings")
    def run(
        runs: list[Path] = typer.Argument(..., help="run directories of echo-train policy (one table row each, or "
                                                    "one per recipe with --pool-seeds)"),
        task: list[str] = typer.Option(..., "--task", help="task to evaluate; repeat for several (--task laptop "
                                                           "--task fridge)"),
        out: Path = typer.Option(Path("results.md"), "--out", help="Markdown table; .csv, .jsonl (per episode, "
                                                                   "resumes) and .png (contact sheet) beside it"),
        log: Path = typer.Option(None, "--log", help="per-episode log to read and append to (default: the .jsonl "
                                                     "beside --out); one log can feed several tables"),
        table_only: bool = typer.Option(False, "--table-only", help="roll nothing out: write the tables from the "
                                                                    "episodes already in the .jsonl log"),
        device: str = typer.Option("cpu", "--device", help="cpu, cuda or cuda:N"),
        data: list[Path] = typer.Option(None, "--data", help="where the runs' datasets are now, if they moved since "
                                                            "training (matched by fingerprint); repeat for several"),
        settings: dict | None = None,
    ) -> None:
        """Roll out each run on held-out seeds with RGB and events rendered online; success by the task's check."""
        from echo_model.policy.closed_loop import evaluate

        with user_errors():
            try:
                config = EvalConfig(tasks=tuple(task), **settings)
                summary = evaluate(runs, config, out, device=device, data=data or None, rollouts=not table_only,
                                   log=log)
            except ValueError as exc:
                raise typer.BadParameter(str(exc)) from None
        typer.echo(out.read_text())
        typer.echo(str(summary))
