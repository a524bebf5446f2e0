"""`echo-data cache-teacher`. torch and transformers are imported inside the command, so `--help` stays fast."""
from __future__ import annotations

from pathlib import Path

import typer

from cli import split_flags
from cli.common import usage_error, user_errors


def _layers(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        usage_error(f"--layers: expected comma-separated block numbers like 6,12,18,24, got {text!r}")


def register(app: typer.Typer) -> None:
    @app.command("cache-teacher")
    def cache_teacher(
        root: Path = typer.Argument(..., help="dataset directory"),
        weights: str = typer.Option(None, "--weights",
                                    help="DINOv3 model directory (save_pretrained layout, loaded offline) or hub id"),
        layers: str = typer.Option("6,12,18,24", "--layers", help="1-based blocks to concatenate (paper: 6,12,18,24)"),
        pca_dim: int = typer.Option(256, "--pca-dim", help="feature dims after PCA (paper: 256)"),
        pca: Path = typer.Option(None, "--pca", help="reuse this basis (.npz with mean, components) instead of "
                                                     "fitting one, e.g. another dataset's teacher/pca.npz"),
        image_size: int = typer.Option(256, "--image-size", help="model input side in pixels (paper: 256)"),
        device: str = typer.Option("cpu", "--device", help="cpu or cuda"),
        batch_size: int = typer.Option(8, "--batch-size", help="keystep frames per forward pass (x4 shifted images)"),
        overwrite: bool = typer.Option(False, "--overwrite",
                                       help="replace features made with another model, basis or parameters"),
        num_shards: int = split_flags.NUM_SHARDS,
        shard_index: int = split_flags.SHARD_INDEX,
    ) -> None:
        """DINOv3 teacher features of every keystep frame, written into each shard as `teacher/features` (resumes)."""
        from echo_data.pipeline.sharing import Split
        from echo_data.pipeline.teacher_stage import cache_teacher as run_stage
        from echo_data.teacher import TeacherConfig, TeacherError

        try:
            config = TeacherConfig(layers=_layers(layers), pca_dim=pca_dim, image_size=image_size)
            split = Split(num_shards, shard_index)
            with user_errors():
                summary = run_stage(root, weights, config, pca_file=pca, device=device, batch_size=batch_size,
                                    overwrite=overwrite, split=split)
        except TeacherError as exc:
            usage_error(f"{exc.flag}: {exc.message}")
        except ValueError as exc:
            usage_error(str(exc))
        typer.echo(str(summary))
