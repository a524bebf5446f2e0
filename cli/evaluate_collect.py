"""`echo-eval collect`: a keystep policy's own closed-loop episodes, relabelled by the planner, as datasets."""
from __future__ import annotations

from pathlib import Path

import typer

from cli.common import user_errors
from echo_data.sim import DEFAULT_MAX_FRAMES


def register(app: typer.Typer) -> None:
    @app.command()
    def collect(
        run: Path = typer.Argument(..., help="run directory of echo-train policy (keystep mode)"),
        task: list[str] = typer.Option(..., "--task", help="task to roll out; repeat for several"),
        ev: list[float] = typer.Option([0.0, -4.0], "--ev", help="exposure shift in stops; repeat (--ev 0 --ev -4)"),
        episodes: int = typer.Option(8, "--episodes", help="episodes per task and EV"),
        seed: int = typer.Option(2000, "--seed", help="episode i uses demo_seed(SEED, i, 0): keep it apart from "
                                                      "the evaluation's --seed (echo-eval run refuses overlaps)"),
        out: Path = typer.Option(Path("data/rollouts"), "--out", help="one dataset per task and EV inside, "
                                                                    "<task>_ev<ev> (a rerun resumes)"),
        noise_scale: float = typer.Option(1.0, "--noise-scale", help="the policy's flow noise times S, as in "
                                                                    "echo-eval run"),
        max_frames: int = typer.Option(DEFAULT_MAX_FRAMES, "--max-frames", help="step budget for tasks the run "
                                       "has no demos of (otherwise 1.5x its longest demo, as echo-eval run)"),
        relabel: str = typer.Option("progress", "--relabel", help="which plan waypoints count as done when the "
                                    "planner names the next: progress (in order, or passed along the path, or "
                                    "shown done by the scene's state) or in-order (reached in order within 2 cm)"),
        keep: str = typer.Option("all", "--keep", help="which rollouts to store: all, or failures (the "
                                 "episodes the policy did not succeed in)"),
        device: str = typer.Option("cpu", "--device", help="cpu, cuda or cuda:N"),
        data: list[Path] = typer.Option(None, "--data", help="where the run's datasets are now, if they moved since "
                                                            "training (matched by fingerprint); repeat for several"),
    ) -> None:
        """Roll out the policy on new seeds and store each episode with the planner's answer at every decision as
        its keystep targets (DAgger's expert), ready for echo-data voxelize and echo-train policy."""
        from echo_model.policy.relabel import collect as collect_rollouts

        with user_errors():
            try:
                summary = collect_rollouts(run, tuple(task), tuple(ev), episodes, seed, out, device,
                                           data or None, noise_scale, max_frames, relabel, keep)
            except ValueError as exc:
                raise typer.BadParameter(str(exc)) from None
        typer.echo(str(summary))
