"""`echo-data validate | info | view | reindex`."""
from __future__ import annotations

import json
from pathlib import Path

import typer

from cli.common import user_errors


def register(app: typer.Typer) -> None:
    @app.command()
    def validate(root: Path = typer.Argument(..., help="dataset directory"),
                 quick: bool = typer.Option(False, "--quick", help="sizes and types only: every chunk and table "
                                                                   "file present with its size, no data read")) -> None:
        """Check a dataset against format v1 and every chunk against its checksum; one line per problem, exit 1 if any."""
        from echo_data.store.validate import arrays_without_checksums, validate_dataset

        with user_errors():
            problems = validate_dataset(root, quick=quick, progress=True)
            unchecked = [] if quick or problems else arrays_without_checksums(root)
        for problem in problems:
            typer.echo(str(problem))
        if problems:
            typer.echo(f"{len(problems)} problem(s) in {root}", err=True)
            raise typer.Exit(1)
        if quick:
            depth = "sizes and types checked; run without --quick to verify every checksum"
        elif unchecked:
            depth = f"checksums verified, but {len(unchecked)} arrays have none (e.g. {unchecked[0]}): only their sizes"
        else:
            depth = "every checksum verified"
        typer.echo(f"ok: {root} is a valid format v1 dataset ({depth})")

    @app.command()
    def info(root: Path = typer.Argument(..., help="dataset directory"),
             as_json: bool = typer.Option(False, "--json", help="print JSON instead of a table")) -> None:
        """Episodes, frames, keysteps, events, duration and bytes, per task and EV."""
        from echo_data.store.info import dataset_summary

        with user_errors():
            summary = dataset_summary(root)
        if as_json:
            typer.echo(json.dumps(summary, indent=2))
            return
        typer.echo(f"{summary['path']}  {summary['format']}  rgb {summary['rgb_size']}  events {summary['event_size']}  "
                   f"{summary['shards']} shards  {summary['bytes'] / 2**20:.1f} MiB  stages: {', '.join(summary['stages']) or 'none'}")
        header = f"{'task':<12}{'ev':>6}{'episodes':>10}{'frames':>9}{'keysteps':>10}{'events':>12}{'seconds':>9}"
        typer.echo(header)
        for g in summary["groups"] + [{"task": "total", "ev": float("nan"), **summary}]:
            ev = "" if g["task"] == "total" else f"{g['ev']:g}"
            typer.echo(f"{g['task']:<12}{ev:>6}{g['episodes']:>10}{g['frames']:>9}{g['keysteps']:>10}{g['events']:>12}{g['duration_s']:>9.1f}")

    @app.command()
    def view(root: Path = typer.Argument(..., help="dataset directory"),
             episode: int = typer.Option(0, "--episode", help="episode id"),
             out: Path = typer.Option(Path("episode.png"), "--out",
                                      help="FILE.png (contact sheet), FILE.mp4 (H.264 video) or FILE.rrd (rerun recording)"),
             scale: int = typer.Option(2, "--scale", min=1, max=8, help="pixel zoom (png, mp4)"),
             voxels: bool = typer.Option(False, "--voxels", help="add the stored voxel bins of each keystep (png)"),
             external: str = typer.Option(None, "--external", metavar="CAMERA",
                                          help="add an external sim camera's view (agentview, frontview, sideview, "
                                               "birdview) at each keystep, by replaying the episode (png)")) -> None:
        """An episode as a contact sheet (keystep frames beside their events), a video or a rerun recording."""
        from echo_data.outputs import check_output_path
        from echo_data.store import Dataset

        suffix = out.suffix.lower()
        with user_errors():
            check_output_path(out, (".png", ".mp4", ".rrd"))
            ep = Dataset(root).episode(episode)
            if suffix == ".mp4":
                from echo_data.viz import episode_video

                frames = episode_video(ep, out, scale=scale)
                what = f"H.264, {frames} frames"
            elif suffix == ".rrd":
                from echo_data.export.rerun_recording import write_recording

                counts = write_recording(ep, out)
                what = f"rerun recording: {counts['frames']} frames, {counts['events']} events in " \
                       f"{counts['event_slices']} 1 ms slices, {counts['keysteps']} keysteps"
            else:
                from echo_data.viz import contact_sheet, external_views, write_png

                views = external_views(ep, external, 2 * ep.dataset.rgb_size[0] * scale) if external else None
                write_png(contact_sheet(ep, scale=scale, voxels=voxels, external=views), out)
                what = f"contact sheet: {ep.num_keysteps} keysteps"
        typer.echo(f"wrote {out} (episode {episode}, {what})")

    @app.command()
    def reindex(root: Path = typer.Argument(..., help="dataset directory")) -> None:
        """Rebuild episodes.parquet from the shards."""
        from echo_data.store import Dataset
        from echo_data.store.writer import reindex as run_reindex

        with user_errors():
            path = run_reindex(root)
            n = Dataset(root).episodes.num_rows
        typer.echo(f"wrote {path} ({n} episodes)")
