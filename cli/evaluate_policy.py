"""`echo-eval run`: closed-loop success rates of policy runs in robosuite, as a Table I shaped Markdown and CSV."""
from __future__ import annotations

from pathlib import Path

import typer

from cli.common import user_errors


def register(app: typer.Typer) -> None:
    @app.command()
    def run(
        runs: list[Path] = typer.Argument(..., help="run directories of echo-train policy (one table row each)"),
        task: list[str] = typer.Option(..., "--task", help="task to evaluate; repeat for several (--task laptop "
                                                           "--task fridge)"),
        ev: list[float] = typer.Option([0.0, -4.0], "--ev", help="exposure shift in stops; repeat (--ev 0 --ev -4)"),
        episodes: int = typer.Option(25, "--episodes", help="episodes per task and EV"),
        seed: int = typer.Option(1000, "--seed", help="evaluation seeds demo_seed(SEED, i, 0); must differ from the "
                                                      "training datasets' seeds"),
        out: Path = typer.Option(Path("results.md"), "--out", help="Markdown table; .csv, .jsonl (per episode, "
                                                                   "resumes) and .png (contact sheet) beside it"),
        max_frames: int = typer.Option(400, "--max-frames", help="step budget for tasks the runs have no demos of "
                                                                 "(otherwise 1.5x their longest demo)"),
        baselines: bool = typer.Option(True, "--baselines/--no-baselines",
                                       help="add the scripted-planner and mean-action rows"),
        device: str = typer.Option("cpu", "--device", help="cpu, cuda or cuda:N"),
        data: list[Path] = typer.Option(None, "--data", help="where the runs' datasets are now, if they moved since "
                                                            "training (matched by fingerprint); repeat for several"),
    ) -> None:
        """Roll out each run on held-out seeds with RGB and events rendered online; success by the task's check."""
        from echo_model.policy.closed_loop import EvalConfig, evaluate

        with user_errors():
            try:
                config = EvalConfig(tasks=tuple(task), evs=tuple(ev), episodes=episodes, seed=seed,
                                    max_frames=max_frames, baselines=baselines)
                summary = evaluate(runs, config, out, device=device, data=data or None)
            except ValueError as exc:
                raise typer.BadParameter(str(exc)) from None
        typer.echo(out.read_text())
        typer.echo(str(summary))
