"""`echo-data export-lerobot`: a dataset as a LeRobotDataset v3.0 for LeRobot and the Hugging Face Hub."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from cli.common import user_errors


def register(app: typer.Typer) -> None:
    @app.command("export-lerobot")
    def export_lerobot(
        root: Path = typer.Argument(..., help="dataset directory"),
        out: Path = typer.Option(..., "--out", help="folder of the LeRobot dataset (created, or resumed)"),
        episodes: Optional[list[int]] = typer.Option(None, "--episodes", help="episode id to export (repeat; default all)"),
        event_bins: int = typer.Option(6, "--event-bins", min=0,
                                       help="time bins of observation.events per frame interval (0: leave it out)"),
        crf: int = typer.Option(18, "--crf", min=0, max=51, help="H.264 quality of the wrist video (lower is better)"),
        repo_id: Optional[str] = typer.Option(None, "--repo-id", help="Hub name for the dataset card (default: local/<out>)"),
        license_id: Optional[str] = typer.Option(None, "--license", help="Hub licence id for the dataset card"),
        overwrite: bool = typer.Option(False, "--overwrite", help="replace an export made with other parameters"),
    ) -> None:
        """Write a LeRobotDataset v3.0: wrist H.264 video, state, action, event volumes, raw events beside."""
        from echo_data.export.lerobot import LeRobotConfig, export_lerobot as run_export
        from echo_data.viz.h264 import H264Config

        cfg = LeRobotConfig(episodes=tuple(episodes) if episodes else None, bins=event_bins, video=H264Config(crf=crf),
                            repo_id=repo_id or f"local/{out.name}", license=license_id)
        with user_errors():
            result = run_export(root, out, cfg, overwrite=overwrite)
        skipped = f" ({result.episodes_skipped} already there)" if result.episodes_skipped else ""
        typer.echo(f"exported {result.episodes_written} episodes{skipped}, {result.frames} frames, "
                   f"{result.events / 1e6:.2f} M events in {result.seconds:.1f} s -> {out} "
                   f"(LeRobot v3.0; timestamp = {result.timestamps})")
