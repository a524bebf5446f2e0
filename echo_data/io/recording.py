"""One recording read into memory: topics chosen (given, or detected by message type), every chosen stream decoded.

Roles and the types they accept:
  events  event_camera_msgs/msg/EventPacket (evt3, mono), dvs_msgs/msg/EventArray, prophesee_event_msgs/msg/EventArray
  image   sensor_msgs/msg/Image (rgb8, bgr8, mono8), sensor_msgs/msg/CompressedImage (jpeg, png)
  joints  sensor_msgs/msg/JointState (optional)        pose  geometry_msgs/msg/PoseStamped (optional)
  split   any topic: each of its messages starts a new episode at its log time (optional)
A role without a given topic takes the one topic of its types; none (for events / image) or several is an error
that lists every topic found with its type.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from echo_data.io import msgdefs
from echo_data.io.event_messages import EventStream, EventTopicDecoder
from echo_data.io.images import image_stamp_and_rgb
from echo_data.io.mcap_files import MessageRun, ReadStats, list_topics, read_messages
from echo_data.io.proprio import JointSeries, PoseSeries
from echo_data.store.errors import DatasetError

ROLE_TYPES = {
    "events": msgdefs.EVENT_TYPES,
    "image": msgdefs.IMAGE_TYPES,
    "joints": (msgdefs.JOINT_STATE,),
    "pose": (msgdefs.POSE_STAMPED,),
}
REQUIRED_ROLES = ("events", "image")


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
    """role -> topic for events, image, joints, pose and split. Raises DatasetError naming `where`."""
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
    return chosen


@dataclass
class Recording:
    """Decoded streams of one recording. Times are host-clock ns; frames are sorted with repeated stamps dropped."""

    files: list[Path]
    topics: dict[str, str]
    chosen: dict[str, str | None]
    frame_ns: np.ndarray  # (F,) int64
    rgb: np.ndarray  # (F, H, W, 3) uint8
    events: EventStream
    joints: JointSeries | None
    pose: PoseSeries | None
    split_ns: np.ndarray  # (S,) int64 sorted episode starts; empty without --split-topic
    stats: list[ReadStats] = field(default_factory=list)
    repeated_frames: int = 0


def read_recording(files: list[Path], choice: TopicChoice, on_bytes=lambda n: None) -> Recording:
    """Read and decode the chosen topics of one recording (its files in order). Raises DatasetError."""
    where = files[0] if len(files) == 1 else files[0].parent
    topics, counts = list_topics(files)
    chosen = select_topics(topics, choice, where)
    events = EventTopicDecoder(topics[chosen["events"]], counts.get(chosen["events"]))
    image_type = topics[chosen["image"]]
    joints = JointSeries() if chosen["joints"] else None
    pose = PoseSeries() if chosen["pose"] else None
    frames: list[tuple[int, np.ndarray]] = []
    split: list[int] = []
    stats: list[ReadStats] = []
    wanted = {t for t in chosen.values() if t is not None}
    runs = frozenset({chosen["events"]} - {chosen["split"]})  # ~1000 messages a second: a chunk at a time
    topic = chosen["events"]
    try:
        for topic, log_time, data in read_messages(files, wanted, stats, on_bytes, runs):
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
    except ValueError as exc:
        path = stats[-1].path if stats else where
        raise DatasetError(path, f"topic {topic}: {exc}", "the message does not match its ROS 2 type; check the recorder")
    if not frames:
        raise DatasetError(where, f"no readable messages on the image topic {chosen['image']}",
                           "check the recording, or choose another --image-topic")
    frames.sort(key=lambda f: f[0])
    stamps = np.array([f[0] for f in frames], np.int64)
    keep = np.concatenate([[True], np.diff(stamps // 1000) > 0])
    shapes = {f[1].shape for f in frames}
    if len(shapes) > 1:
        raise DatasetError(where, f"images on {chosen['image']} change size ({', '.join(map(str, sorted(shapes)))})",
                           "record one camera resolution per recording")
    rgb = np.stack([f[1] for f, k in zip(frames, keep) if k])
    if joints is not None and not joints.names:
        joints = None
    if pose is not None and not len(pose):
        pose = None
    return Recording(files, topics, chosen, stamps[keep], rgb, events.finish(), joints, pose,
                     np.unique(np.asarray(split, np.int64)), stats, int(np.count_nonzero(~keep)))
