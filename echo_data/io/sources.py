"""What a recording is, told by its content (not its name), and reading it into a Recording.

  MCAP file (magic 0x89 MCAP0)                     our MCAP reader (mcap_files)
  rosbag2 folder (metadata.yaml)                   mcap storage: our MCAP reader, sqlite3: rosbags (bags)
  folder of .mcap files without metadata.yaml      our MCAP reader, files in natural name order
  ROS 1 bag (#ROSBAG V2.0)                         rosbags
  Prophesee / DVSense .raw (`% ` header lines)     raw_files, EVT 3.0 and EVT 2.0; --video pairs the frames
  AEDAT 4.0 (#!AER-DAT4.0)                         aedat (aedat4)
Anything else is refused with what it is (when known) and what is supported.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from echo_data.store.errors import DatasetError

SUPPORTED = ("MCAP files, rosbag2 folders (mcap or sqlite3), ROS 1 .bag files, Prophesee/DVSync .raw (EVT 3.0, "
             "EVT 2.0) and AEDAT 4.0 files")
_KNOWN = [  # (first bytes, what it is, how to get something supported)
    (b"#ROSBAG V1", "a ROS bag of format 1.2 or older", "migrate it with `rosbag fix` to format 2.0"),
    (b"#!AER-DAT2", "an AEDAT 2.0 file (jAER)", "convert it to AEDAT 4.0 with DV"),
    (b"#!AER-DAT3", "an AEDAT 3.1 file (cAER)", "convert it to AEDAT 4.0 with DV"),
    (b"\x89HDF\r\n\x1a\n", "an HDF5 file (e.g. Prophesee HDF5 or a converter's output)",
     "import the .raw recording it was made from"),
]


@dataclass(frozen=True)
class SourceSpec:
    """A detected recording: kind is one of mcap, rosbag2, ros1, raw, aedat4; files are what is read (for sizes
    and the report), storage the rosbag2 storage."""

    path: Path
    kind: str
    files: list[Path]
    storage: str = ""


def _natural(p: Path) -> list:
    return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", p.name)]


def _refuse(path: Path, what: str, fix: str) -> None:
    raise DatasetError(path, f"{what}, which this import does not read (supported: {SUPPORTED})", fix)


def detect(path: Path) -> SourceSpec:
    """The kind of the recording at `path` (a file or a folder). Raises DatasetError for anything unsupported."""
    from echo_data.io.bags import ROS1_MAGIC, rosbag2_files

    path = Path(path)
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            storage, files = rosbag2_files(path)
            return SourceSpec(path, "rosbag2", files, storage)
        files = sorted(path.glob("*.mcap"), key=_natural)
        if files:
            return SourceSpec(path, "mcap", files)
        held = ", ".join(sorted({p.suffix or p.name for p in path.iterdir()})[:8]) or "nothing"
        raise DatasetError(path, f"a folder that is no rosbag2 bag (no metadata.yaml, no .mcap files; it holds {held})",
                           f"give a recording or a bag folder (supported: {SUPPORTED})")
    if not path.is_file():
        raise DatasetError(path, "no such file or directory", f"give a recording (supported: {SUPPORTED})")
    with open(path, "rb") as f:
        head = f.read(256)
    if head.startswith(b"\x89MCAP0\r\n"):
        return SourceSpec(path, "mcap", [path])
    if head.startswith(ROS1_MAGIC):
        return SourceSpec(path, "ros1", [path])
    if head.startswith(b"SQLite format 3\x00"):
        if (path.parent / "metadata.yaml").is_file():
            return detect(path.parent)
        _refuse(path, "a rosbag2 sqlite3 file without the metadata.yaml of its folder",
                "give the whole bag folder, or recreate metadata.yaml with `ros2 bag reindex FOLDER`")
    if head.startswith(b"#!AER-DAT4.0"):
        return SourceSpec(path, "aedat4", [path])
    if head.startswith(b"% "):
        if b"Data file containing" in head:
            _refuse(path, "a Prophesee DAT file", "import the .raw recording it was made from")
        return SourceSpec(path, "raw", [path])
    if head[4:8] == b"ftyp":
        _refuse(path, "a video file", "pass it with --video beside the .raw recording its frames belong to")
    for magic, what, fix in _KNOWN:
        if head.startswith(magic):
            _refuse(path, what, fix)
    start = head[:12].decode("ascii", "replace").encode("unicode_escape").decode()
    raise DatasetError(path, f"not a recording this import reads (it starts with '{start}')",
                       f"supported: {SUPPORTED}")


@dataclass(frozen=True)
class RawOptions:
    """What a .raw file does not say itself: the sensor size, the paired video and its frame times. For a whole
    import, video and video_times hold one file per .raw input, in input order; for one input, a file or None."""

    sensor_size: tuple[int, int] | None = None  # (width, height)
    video: tuple[Path, ...] | Path | None = ()
    video_times: tuple[Path, ...] | Path | None = ()


def read_source(spec: SourceSpec, topics, options: RawOptions, stamp_anchor: str, on_bytes):
    """The Recording of a detected source (recording.Recording). Raises DatasetError."""
    from echo_data.io.recording import Recording, read_recording

    if spec.kind in ("mcap", "rosbag2", "ros1"):
        if options.video:
            raise DatasetError(spec.path, "--video pairs frames with a .raw recording; this is a ROS recording",
                               "its images come from its image topic")
        if spec.kind == "mcap" or spec.storage == "mcap":
            from echo_data.io.mcap_files import McapSource

            source = McapSource(spec.files)
        else:
            from echo_data.io.bags import BagSource

            source = BagSource(spec.path)
        return read_recording(source, topics, on_bytes, stamp_anchor)
    if spec.kind == "aedat4":
        from echo_data.io.aedat4 import read_aedat4

        if options.video:
            raise DatasetError(spec.path, "--video pairs frames with a .raw recording; AEDAT 4.0 holds its own",
                               "drop --video")
        out = read_aedat4(spec.path, on_bytes)
        frame_ns, rgb, repeated = np.zeros(0, np.int64), None, 0
        if out["frames"]:
            from echo_data.io.recording import stack_frames

            frame_ns, rgb, repeated = stack_frames([(t * 1000, f) for t, f in out["frames"]], spec.path, "the frame stream")
        imu = out["imu"]
        if imu is not None:
            imu.t = imu.t * 1000
        return Recording([spec.path], {}, {"events": "events", "image": "frame" if rgb is not None else None},
                         frame_ns, rgb, out["events"], None, None, np.zeros(0, np.int64), [out["stats"]], repeated,
                         imu=imu, details=out["details"])
    from echo_data.io.raw_files import read_raw

    header, events, stats = read_raw(spec.path, options.sensor_size, on_bytes)
    frame_ns, rgb = np.zeros(0, np.int64), None
    details = {"header": header.fields, "evt": header.evt, "dvs_start_timestamp_us": header.dvs_start_us,
               "aps_start_timestamp_us": header.aps_start_us}
    if options.video:
        from echo_data.io.video import read_frame_times, read_video

        pts, rgb = read_video(options.video)
        if options.video_times:
            frame_us = read_frame_times(options.video_times, len(pts))
            details["frame_times"] = f"from {Path(options.video_times).name}"
        elif header.aps_start_us is not None:
            frame_us = pts + header.aps_start_us
            details["frame_times"] = "container time + aps_start_timestamp"
        else:
            raise DatasetError(spec.path, "the header has no aps_start_timestamp to put the video's frames on the "
                                          "events' clock", "give the frame times with --video-times FILE")
        from echo_data.io.recording import stack_frames

        frame_ns, rgb, repeated = stack_frames(list(zip((frame_us * 1000).tolist(), rgb)), Path(options.video), "the video")
        details["video"] = {"file": str(options.video), "frames": len(pts), "repeated_times_dropped": repeated}
    elif options.video_times:
        raise DatasetError(Path(options.video_times), "--video-times without --video", "give the video with --video")
    return Recording([spec.path], {}, {"events": "events", "image": "video" if rgb is not None else None},
                     frame_ns, rgb, events, None, None, np.zeros(0, np.int64), [stats], details=details)
