"""`echo-data import-mcap | export-mcap`: real-robot ROS 2 recordings in and out of format v1."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from cli.common import user_errors


def _usage_error(message: str) -> None:
    """A flag the user has to change: one `error:` line (typer's boxed message would wrap it), exit 2."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


def register(app: typer.Typer) -> None:
    @app.command("import-mcap")
    def import_mcap(
        inputs: list[Path] = typer.Argument(..., help="MCAP files or rosbag2 directories, one recording each"),
        out: Path = typer.Option(..., "--out", help="dataset directory (created, or resumed)"),
        events_topic: Optional[str] = typer.Option(None, "--events-topic",
                                                   help="event topic (default: the one of an event type)"),
        image_topic: Optional[str] = typer.Option(None, "--image-topic",
                                                  help="wrist camera topic (default: the one Image/CompressedImage)"),
        joints_topic: Optional[str] = typer.Option(None, "--joints-topic", help="sensor_msgs/JointState topic"),
        pose_topic: Optional[str] = typer.Option(None, "--pose-topic", help="geometry_msgs/PoseStamped end-effector topic"),
        split_topic: Optional[str] = typer.Option(None, "--split-topic", help="each message on it starts a new episode"),
        gripper_joint: Optional[str] = typer.Option(None, "--gripper-joint", help="joint whose range gives the opening"),
        gripper_closed_high: bool = typer.Option(False, "--gripper-closed-high", help="the gripper joint grows as it closes"),
        task: str = typer.Option("real", "--task", help="task name of the episodes"),
        instruction: str = typer.Option("", "--instruction", help="language instruction of the episodes"),
        ev: float = typer.Option(0.0, "--ev", help="lighting label in EV relative to normal light (e.g. -4 for dark)"),
        keysteps: str = typer.Option("auto", "--keysteps", help="auto (PerAct's rule), or FILE.json: a list of frame "
                                     "indices (one episode), or an object mapping episode ids to such lists"),
    ) -> None:
        """Import wrist event-camera recordings: events, RGB, joints and pose on one clock, keysteps detected."""
        from echo_data.io.importer import ImportConfig, import_mcap as run_import
        from echo_data.io.recording import TopicChoice

        keystep_file = None
        if keysteps != "auto":
            keystep_file = Path(keysteps)
            if not keystep_file.is_file():
                _usage_error(f"--keysteps: no such file {keysteps}; give 'auto' or a JSON file of keystep frames")
        cfg = ImportConfig(
            topics=TopicChoice(events_topic, image_topic, joints_topic, pose_topic, split_topic),
            gripper_joint=gripper_joint, gripper_closed_high=gripper_closed_high, task=task, instruction=instruction,
            ev=ev, keysteps=keystep_file)
        with user_errors():
            result = run_import(inputs, out, cfg)
        for warning in result.warnings:
            typer.echo(f"warning: {warning}", err=True)
        skipped = f" ({len(result.episodes_skipped)} already there)" if result.episodes_skipped else ""
        n = len(result.episodes_written)
        typer.echo(f"imported {n} episode{'' if n == 1 else 's'}{skipped}, {result.frames} frames, "
                   f"{result.events / 1e6:.2f} M events in {result.seconds:.1f} s -> {out} "
                   f"(clock and drop counts: {out}/imports/)")

    @app.command("export-mcap")
    def export_mcap(
        root: Path = typer.Argument(..., help="dataset directory"),
        episode: int = typer.Option(..., "--episode", help="episode id"),
        out: Path = typer.Option(..., "--out", help="FILE.mcap to write"),
        packet_us: int = typer.Option(1000, "--packet-us", min=1, help="sensor time per EventPacket, us"),
    ) -> None:
        """One episode as MCAP for Foxglove: RGB, event frames, raw EVT3 events, joints, pose, keystep log."""
        from echo_data.io.exporter import EVENTS_TOPIC, IMAGE_TOPIC, KEYSTEPS_TOPIC, ExportConfig, export_episode

        if out.suffix.lower() != ".mcap":
            _usage_error(f"--out: {out}: use a .mcap file name")
        with user_errors():
            counts = export_episode(root, episode, out, ExportConfig(packet_us=packet_us))
        typer.echo(f"wrote {out}: episode {episode}, {counts[IMAGE_TOPIC]} frames, {counts[EVENTS_TOPIC]} event packets, "
                   f"{counts[KEYSTEPS_TOPIC]} keysteps ({sum(counts.values())} messages)")
