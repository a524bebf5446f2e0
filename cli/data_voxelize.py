"""`echo-data voxelize`."""
from __future__ import annotations

from pathlib import Path

import typer

from cli import split_flags
from cli.common import user_errors


def register(app: typer.Typer) -> None:
    @app.command()
    def voxelize(
        root: Path = typer.Argument(..., help="dataset directory"),
        bins: int = typer.Option(6, "--bins", help="temporal bins per volume (paper: 6)"),
        window: str = typer.Option("keystep", "--window",
                                   help="keystep: one volume per keystep segment; interval: one per RGB frame"),
        interval_us: int | None = typer.Option(None, "--interval-us",
                                               help="with --window interval: window length in us (default: the "
                                                    "RGB interval before each frame)"),
        overwrite: bool = typer.Option(False, "--overwrite", help="replace volumes made with other parameters"),
        num_shards: int = split_flags.NUM_SHARDS,
        shard_index: int = split_flags.SHARD_INDEX,
    ) -> None:
        """Signed voxel volumes of the event windows, written into every shard as `voxels` (resumes)."""
        from echo_data.pipeline.sharing import Split
        from echo_data.pipeline.voxelize_stage import VoxelizeConfig, voxelize_dataset

        try:
            config = VoxelizeConfig(bins=bins, window=window, interval_us=interval_us)
            split = Split(num_shards, shard_index)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
        with user_errors():
            summary = voxelize_dataset(root, config, overwrite=overwrite, split=split)
        typer.echo(str(summary))
