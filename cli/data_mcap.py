"""`echo-data import (alias import-mcap) | export-mcap`: real recordings in, ROS 2 MCAP out of format v1."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from cli.common import usage_error, user_errors


def register(app: typer.Typer) -> None:
    def import_recordings(
        inputs: list[Path] = typer.Argument(..., help="recordings: MCAP files, rosbag2 folders (mcap or sqlite3), ROS 1 "
                                            ".bag, Prophesee/DVSync .raw (EVT 3.0, EVT 2.0), AEDAT 4.0; one episode each"),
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
        task: Optional[str] = typer.Option(None, "--task", help="task name (default: the recording's own, else 'real')"),
        instruction: Optional[str] = typer.Option(None, "--instruction", help="language instruction (default: the "
                                                  "recording's own, else empty)"),
        ev: Optional[float] = typer.Option(None, "--ev", help="lighting label in EV relative to normal light (e.g. -4 "
                                           "for dark; default: the recording's own, else 0)"),
        keysteps: str = typer.Option("auto", "--keysteps", help="auto (the recording's own keysteps, else PerAct's "
                                     "rule), or FILE.json: a list of frame indices (one episode), or an object mapping "
                                     "episode ids to such lists"),
        stamp_anchor: str = typer.Option("first", "--stamp-anchor", help="first|last: the event of an evt3 packet its "
                                         "header stamp follows (first: metavision driver since late 2022)"),
        frame_rate: Optional[float] = typer.Option(None, "--frame-rate", metavar="HZ",
                                                   help="frame clock for recordings without images (event-only)"),
        proprio: Optional[Path] = typer.Option(None, "--proprio", help="robot state table FILE.parquet|csv: t_us and "
                                               "joint_*/gripper/eef_* columns (schemas/README.md)"),
        video: Optional[list[Path]] = typer.Option(None, "--video", help="FILE.mp4 of the frames that go with a .raw "
                                                   "recording (DVSync APS); once per .raw input, in order"),
        video_times: Optional[list[Path]] = typer.Option(None, "--video-times", help="FILE of a video's frame times, "
                                                         "us on the events' clock, one per line (default: the header)"),
        sensor_size: Optional[str] = typer.Option(None, "--sensor-size", metavar="WIDTHxHEIGHT",
                                                  help="sensor size of a .raw file whose header has none"),
    ) -> None:
        """Import wrist event-camera recordings: events, triggers, RGB, robot state on one clock, keysteps detected."""
        from echo_data.io.importer import ImportConfig, import_recordings as run_import
        from echo_data.io.recording import TopicChoice
        from echo_data.io.sources import RawOptions

        keystep_file = None
        if keysteps != "auto":
            keystep_file = Path(keysteps)
            if not keystep_file.is_file():
                usage_error(f"--keysteps: no such file {keysteps}; give 'auto' or a JSON file of keystep frames")
        if stamp_anchor not in ("first", "last"):
            usage_error(f"--stamp-anchor: {stamp_anchor!r}; give first or last")
        if frame_rate is not None and not frame_rate > 0:
            usage_error(f"--frame-rate: {frame_rate}; give a rate in Hz above 0")
        for flag, paths in (("--proprio", [proprio] if proprio else []), ("--video", video or []),
                            ("--video-times", video_times or [])):
            for path in paths:
                if not path.is_file():
                    usage_error(f"{flag}: no such file {path}")
        size = None
        if sensor_size is not None:
            parts = sensor_size.lower().split("x")
            if len(parts) != 2 or not all(p.isdigit() and int(p) > 0 for p in parts):
                usage_error(f"--sensor-size: {sensor_size!r}; give WIDTHxHEIGHT, e.g. 1280x720")
            size = (int(parts[0]), int(parts[1]))
        cfg = ImportConfig(
            topics=TopicChoice(events_topic, image_topic, joints_topic, pose_topic, split_topic),
            gripper_joint=gripper_joint, gripper_closed_high=gripper_closed_high, task=task, instruction=instruction,
            ev=ev, keysteps=keystep_file, stamp_anchor=stamp_anchor, frame_rate=frame_rate, proprio=proprio,
            raw=RawOptions(size, tuple(video or ()), tuple(video_times or ())))
        with user_errors():
            result = run_import(inputs, out, cfg)
        for warning in result.warnings:
            typer.echo(f"warning: {warning}", err=True)
        skipped = f" ({len(result.episodes_skipped)} already there)" if result.episodes_skipped else ""
        n = len(result.episodes_written)
        typer.echo(f"imported {n} episode{'' if n == 1 else 's'}{skipped}, {result.frames} frames, "
                   f"{result.events / 1e6:.2f} M events, {result.triggers} triggers in {result.seconds:.1f} s -> {out} "
                   f"(clock, drop and trigger counts: {out}/imports/)")

    app.command("import")(import_recordings)
    app.command("import-mcap", help="Alias of `import`.")(import_recordings)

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
            usage_error(f"--out: {out}: use a .mcap file name")
        with user_errors():
            counts = export_episode(root, episode, out, ExportConfig(packet_us=packet_us))
        typer.echo(f"wrote {out}: episode {episode}, {counts[IMAGE_TOPIC]} frames, {counts[EVENTS_TOPIC]} event packets, "
                   f"{counts[KEYSTEPS_TOPIC]} keysteps ({sum(counts.values())} messages)")
