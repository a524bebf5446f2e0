"""`echo-data tasks | generate`."""
from __future__ import annotations

from pathlib import Path

import typer

from cli import split_flags
from cli.common import user_errors


def register(app: typer.Typer) -> None:
    @app.command()
    def tasks() -> None:
        """The six simulated tasks: instruction, keysteps per episode, success rule, object pose ranges."""
        from echo_data.sim.tasks import task_table

        for line in task_table():
            typer.echo(line)

    @app.command()
    def generate(
        task: str = typer.Option(..., "--task", help="task name (see `echo-data tasks`)"),
        episodes: int = typer.Option(5, "--episodes", help="episodes in the dataset (ids 0..N-1)"),
        seed: int = typer.Option(0, "--seed", help="base seed; episode e, attempt a is simulated from (seed, e, a)"),
        out: Path | None = typer.Option(None, "--out", help="dataset directory (default: data/<task>_ev<ev>)"),
        workers: int = typer.Option(1, "--workers", help="local worker processes"),
        resolution: int = typer.Option(128, "--resolution", help="wrist camera and event sensor size, 32..256 px"),
        ev: float = typer.Option(0.0, "--ev", min=-10.0, max=10.0,
                                 help="exposure shift in stops, -10..10 (paper: 0 and -4)"),
        event_preset: str = typer.Option("default", "--event-preset",
                                         help="event camera model: ideal|default|v2e|noisy"),
        sampling: str = typer.Option("floor13", "--sampling",
                                     help="sub-frame renders for the events: "
                                          "dense|esim|floor2|floor5|floor10|floor13|floor25 (docs/sensors.md)"),
        num_shards: int = split_flags.NUM_SHARDS,
        shard_index: int = split_flags.SHARD_INDEX,
    ) -> None:
        """Scripted robosuite demos with wrist RGB, events, proprioception and keysteps (a rerun resumes)."""
        from echo_data.pipeline.generate_stage import GenerateConfig, ScaleOut, default_out, generate as run
        from echo_data.sensors.wrist import SensorSetup

        try:
            config = GenerateConfig(task=task, episodes=episodes, seed=seed, resolution=resolution,
                                    sensors=SensorSetup.from_preset(ev, event_preset, sampling))
            scale = ScaleOut(workers=workers, num_shards=num_shards, shard_index=shard_index)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
        with user_errors():
            summary = run(config, out or default_out(task, ev), scale)
        typer.echo(str(summary))
