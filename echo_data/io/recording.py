"""One recording read into memory. For ROS recordings (MCAP, rosbag2, ROS 1 bags): topics chosen (given, or
detected by message type), every chosen stream decoded.

Roles and the types they accept:
  events    event_camera_msgs/msg/EventPacket (evt3, mono, libcaer, libcaer_cmp; also under its former name
            event_array_msgs/msg/EventArray), dvs_msgs/msg/EventArray, prophesee_event_msgs/msg/EventArray
  image     sensor_msgs/msg/Image (rgb8, bgr8, mono8), sensor_msgs/msg/CompressedImage (jpeg, png); optional: a
            recording without one is event-only (its frames come from a frame clock, see importer)
  joints    sensor_msgs/msg/JointState (optional)        pose  geometry_msgs/msg/PoseStamped (optional)
  keysteps  rcl_interfaces/msg/Log on /keysteps, as `export-mcap` writes it: one message per keystep (optional)
  split     any topic: each of its messages starts a new episode at its log time (optional)
A role without a given topic takes the one topic of its types; none (for events) or several is an error that
lists every topic found with its type.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Protocol

import numpy as np

from echo_data.io import msgdefs
from echo_data.io.cdr import CdrCursor
from echo_data.io.event_messages import EventStream, EventTopicDecoder
from echo_data.io.images import image_stamp_and_rgb
from echo_data.io.mcap_files import MessageRun, ReadStats
from echo_data.io.proprio import JointSeries, PoseSeries
from echo_data.store.episode import ImuSamples
from echo_data.store.errors import DatasetError

ROLE_TYPES = {
    "events": msgdefs.EVENT_TYPES,
    "image": msgdefs.IMAGE_TYPES,
    "joints": (msgdefs.JOINT_STATE,),
    "pose": (msgdefs.POSE_STAMPED,),
}
REQUIRED_ROLES = ("events",)
KEYSTEPS_TOPIC = "/keysteps"  # the keystep log export-mcap writes
EXPORT_METADATA = "echo"  # the MCAP metadata record export-mcap writes: task, instruction, ev


class MessageSource(Protocol):
    """Raw messages of one recording: McapSource (mcap_files) or BagSource (bags)."""

    where: Path
    ros1: bool
    files: list[Path]
    stats: list[ReadStats]
    metadata: dict[str, dict]

    def topics(self) -> tuple[dict[str, str], dict[str, int]]: ...

    def messages(self, topics: set[str], on_bytes, runs: frozenset[str]) -> Iterator: ...


@dataclass(frozen=True)
class TopicChoice:
    """Topics given by the user; None means detect by type."""

    events: str | None = None
    image: str | None = None
    joints: str | None = None
    pose: str | None = None
    split: str | None = None


def _listing(topics: dict[str, str]) -> str:
    return ", ".join(f"{t} ({ty})" for t, ty in sorted(topics.items())) or "none"


def select_topics(topics: dict[str, str], choice: TopicChoice, where: Path) -> dict[str, str | None]:
    """role -> topic for events, image, joints, pose, keysteps and split. Raises DatasetError naming `where`."""
    found = _listing(topics)
    chosen: dict[str, str | None] = {}
    for role, types in ROLE_TYPES.items():
        given = getattr(choice, role)
        flag = f"--{role}-topic"
        if given is not None:
            if given not in topics:
                raise DatasetError(where, f"no topic {given}; topics found: {found}", f"pass one of them with {flag}")
            if topics[given] not in types:
                raise DatasetError(where, f"topic {given} is {topics[given]}, {flag} needs {' or '.join(types)}",
                                   f"topics found: {found}")
            chosen[role] = given
            continue
        matches = sorted(t for t, ty in topics.items() if ty in types)
        if len(matches) > 1:
            raise DatasetError(where, f"several {role} topics: {_listing({t: topics[t] for t in matches})}",
                               f"choose one with {flag}")
        if not matches and role in REQUIRED_ROLES:
            raise DatasetError(where, f"no {role} topic ({' or '.join(types)}); topics found: {found}",
                               f"record one, or name it with {flag}")
        chosen[role] = matches[0] if matches else None
    if choice.split is not None and choice.split not in topics:
        raise DatasetError(where, f"no topic {choice.split}; topics found: {found}", "pass one of them with --split-topic")
    chosen["split"] = choice.split
    chosen["keysteps"] = KEYSTEPS_TOPIC if topics.get(KEYSTEPS_TOPIC) == msgdefs.LOG else None
    return chosen


@dataclass
class Recording:
    """Decoded streams of one recording. Times are ns on the recording's clock (host time for ROS recordings, the
    sensor's for .raw and .aedat4 files); frames are sorted with repeated stamps dropped.

    rgb is None for an event-only recording (frame_ns is then empty until the importer sets a frame clock)."""

    files: list[Path]
    topics: dict[str, str]
    chosen: dict[str, str | None]
    frame_ns: np.ndarray  # (F,) int64
    rgb: np.ndarray | None  # (F, H, W, 3) uint8
    events: EventStream
    joints: JointSeries | None
    pose: PoseSeries | None
    split_ns: np.ndarray  # (S,) int64 sorted episode starts; empty without --split-topic
    stats: list[ReadStats] = field(default_factory=list)
    repeated_frames: int = 0
    keystep_ns: np.ndarray | None = None  # (K,) int64 recorded keystep times (export-mcap's /keysteps)
    labels: dict = field(default_factory=dict)  # task, instruction, ev recorded with the file
    imu: ImuSamples | None = None  # t in ns
    details: dict = field(default_factory=dict)  # what the file's header says, for the import report


def _log_stamp_ns(data) -> int:
    """rcl_interfaces/msg/Log: its stamp (the first field) in ns."""
    return CdrCursor(data).time_ns()


def stack_frames(frames: list[tuple[int, np.ndarray]], where: Path, what: str) -> tuple[np.ndarray, np.ndarray, int]:
    """(frame_ns (F,), rgb (F, H, W, 3), repeated) from (stamp ns, image) pairs: sorted, frames whose stamp repeats
    the previous one's microsecond dropped."""
    if not frames:
        raise DatasetError(where, f"no readable images on {what}", "check the recording, or import it event-only "
                                                                      "with --frame-rate HZ")
    frames.sort(key=lambda f: f[0])
    stamps = np.array([f[0] for f in frames], np.int64)
    keep = np.concatenate([[True], np.diff(stamps // 1000) > 0])
    shapes = {f[1].shape for f in frames}
    if len(shapes) > 1:
        raise DatasetError(where, f"images on {what} change size ({', '.join(map(str, sorted(shapes)))})",
                           "record one camera resolution per recording")
    rgb = np.stack([f[1] for f, k in zip(frames, keep) if k])
    return stamps[keep], rgb, int(np.count_nonzero(~keep))


def read_recording(source: MessageSource, choice: TopicChoice, on_bytes=lambda n: None,
                   stamp_anchor: str = "first") -> Recording:
    """Read and decode the chosen topics of one recording. Raises DatasetError."""
    where = source.where
    topics, counts = source.topics()
    chosen = select_topics(topics, choice, where)
    events = EventTopicDecoder(topics[chosen["events"]], counts.get(chosen["events"]), stamp_anchor, source.ros1)
    image_type = topics[chosen["image"]] if chosen["image"] else None
    joints = JointSeries() if chosen["joints"] else None
    pose = PoseSeries() if chosen["pose"] else None
    frames: list[tuple[int, np.ndarray]] = []
    split: list[int] = []
    keysteps: list[int] = []
    wanted = {t for t in chosen.values() if t is not None}
    runs = frozenset({chosen["events"]} - {chosen["split"]})  # ~1000 messages a second: a chunk at a time
    topic = chosen["events"]
    try:
        for topic, log_time, data in source.messages(wanted, on_bytes, runs):
            if topic == chosen["split"]:
                split.append(log_time)
            if topic == chosen["events"]:
                if isinstance(data, MessageRun):
                    events.add_run(data, log_time)
                else:
                    events.add(data, log_time)
            elif topic == chosen["image"]:
                stamp, rgb = image_stamp_and_rgb(image_type, data, log_time)
                frames.append((stamp, rgb.copy() if rgb.base is not None else rgb))  # a view holds its whole chunk
            elif topic == chosen["joints"]:
                joints.add(data, log_time)
            elif topic == chosen["pose"]:
                pose.add(data, log_time)
            elif topic == chosen["keysteps"]:
                keysteps.append(_log_stamp_ns(data) or log_time)
    except ValueError as exc:
        path = source.stats[-1].path if source.stats else where
        raise DatasetError(path, f"topic {topic} ({topics.get(topic)}): {exc}",
                           "record it with a supported encoding, or choose another topic") from None
    if chosen["image"]:
        frame_ns, rgb, repeated = stack_frames(frames, where, f"the image topic {chosen['image']}")
    else:
        frame_ns, rgb, repeated = np.zeros(0, np.int64), None, 0
    if joints is not None and not joints.names:
        joints = None
    if pose is not None and not len(pose):
        pose = None
    labels = dict(source.metadata.get(EXPORT_METADATA, {}))
    return Recording(list(source.files), topics, chosen, frame_ns, rgb, events.finish(), joints, pose,
                     np.unique(np.asarray(split, np.int64)), source.stats, repeated,
                     np.unique(np.asarray(keysteps, np.int64)) if keysteps else None, labels)
