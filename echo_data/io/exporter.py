"""`echo-data export-mcap`: one stored episode as a ROS 2 MCAP file that Foxglove (and `import-mcap`) opens.

Topics (schemas are ros2msg, messages CDR; header stamps = log times):
  /wrist/image_raw    sensor_msgs/msg/Image, rgb8: the wrist RGB frames
  /wrist/event_frame  foxglove_msgs/msg/RawImage, rgb8: the events of each frame interval [t_f, t_f+1) on white,
                      red where ON events outnumber OFF, blue where OFF do, shaded by density (viz.colours);
                      stamped at the interval's end. A Foxglove type, so the file keeps a single sensor_msgs image
                      topic for import-mcap.
  /wrist/events       event_camera_msgs/msg/EventPacket, encoding evt3: the raw events, one packet per
                      `packet_us` of sensor time, stamped at the packet's first event (as the metavision
                      driver stamps a packet with the arrival of its first buffer)
  /joint_states       sensor_msgs/msg/JointState: joint_1..joint_J (rad) and, where known, `gripper` (opening 0..1)
  /eef_pose           geometry_msgs/msg/PoseStamped (frame_id `base`), where the episode has poses
  /keysteps           rcl_interfaces/msg/Log, one INFO entry per keystep (Foxglove's Log panel lists them)
  /tf                 tf2_msgs/msg/TFMessage per frame: base -> eef (the eef pose) and, for simulated episodes,
                      eef -> wrist_camera (the Panda's camera mount), so Foxglove's 3D panel places the camera
  /wrist/camera_info  sensor_msgs/msg/CameraInfo per frame (simulated episodes: the pinhole of the MuJoCo camera)
Frames: `base` (robot base), `eef` (grip site between the fingertips), `wrist_camera` (optical: x right, y down,
z forward), `event_camera` (the event frames and packets). Real recordings carry no camera mount or lens, so
their export has base -> eef only and no CameraInfo.
Clocks: frame time t (us from the episode start) is host time host_start_ns + 1000 t and sensor time
sensor_start_us + t, so `import-mcap` of the file recovers every event's t exactly. Same episode, same bytes.
"""
from __future__ import annotations

import heapq
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
from mcap_ros2.writer import Writer
from tqdm import tqdm

from echo_data.export.camera import camera_mount
from echo_data.export.steps import EpisodeSteps
from echo_data.io import msgdefs
from echo_data.io.evt3 import Evt3Encoder
from echo_data.outputs import check_output_path, writing
from echo_data.store import Dataset, EpisodeReader
from echo_data.store.episode import EventArrays
from echo_data.viz.colours import event_frame

IMAGE_TOPIC = "/wrist/image_raw"
EVENT_FRAME_TOPIC = "/wrist/event_frame"
EVENTS_TOPIC = "/wrist/events"
JOINTS_TOPIC = "/joint_states"
POSE_TOPIC = "/eef_pose"
KEYSTEPS_TOPIC = "/keysteps"
TF_TOPIC = "/tf"
CAMERA_INFO_TOPIC = "/wrist/camera_info"
GRIPPER_JOINT = "gripper"
_LOG_INFO = 20


@dataclass(frozen=True)
class ExportConfig:
    packet_us: int = 1000  # sensor time per EventPacket (the metavision driver's default of 1 ms)
    host_start_ns: int = 1_700_000_000 * 10**9  # host time of t = 0: fixed, so an export is reproducible
    sensor_start_us: int = 0  # sensor clock at t = 0


def _stamp(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _header(ns: int, frame_id: str) -> dict:
    return {"stamp": _stamp(ns), "frame_id": frame_id}


def _transform(ns: int, parent: str, child: str, pos, quat) -> dict:
    return {"header": _header(ns, parent), "child_frame_id": child,
            "transform": {"translation": dict(zip("xyz", map(float, pos))), "rotation": dict(zip("xyzw", map(float, quat)))}}


def _camera_messages(ep: EpisodeReader, cfg: ExportConfig) -> Iterator[tuple[int, str, dict]]:
    """/tf (base -> eef per frame with a pose, eef -> wrist_camera with a known mount) and /wrist/camera_info."""
    mount = camera_mount(ep)
    steps = EpisodeSteps.of(ep)
    pos, quat = steps.eef_pos.astype(np.float64), steps.eef_quat.astype(np.float64)
    info = mount.camera_info(*ep.dataset.rgb_size) if mount else None
    for f in range(ep.num_frames):
        ns = cfg.host_start_ns + int(ep.t_us[f]) * 1000
        transforms = []
        if not (np.isnan(pos[f]).any() or np.isnan(quat[f]).any()):
            transforms.append(_transform(ns, "base", "eef", pos[f], quat[f]))
        if mount:
            transforms.append(_transform(ns, "eef", "wrist_camera", mount.pos, mount.quat_xyzw))
        if transforms:
            yield ns, TF_TOPIC, {"transforms": transforms}
        if info:
            yield ns, CAMERA_INFO_TOPIC, {"header": _header(ns, "wrist_camera"), **info}


def _frame_messages(ep: EpisodeReader, cfg: ExportConfig) -> Iterator[tuple[int, str, dict]]:
    height, width = ep.dataset.rgb_size
    for f in range(ep.num_frames):
        ns = cfg.host_start_ns + int(ep.t_us[f]) * 1000
        yield ns, IMAGE_TOPIC, {"header": _header(ns, "wrist_camera"), "height": height, "width": width,
                                "encoding": "rgb8", "is_bigendian": 0, "step": width * 3, "data": ep.frame(f).tobytes()}


def _frame_ends(ep: EpisodeReader) -> np.ndarray:
    """(F,) end of each frame's event interval: the next frame's time, one median interval after the last."""
    t = np.asarray(ep.t_us, np.int64)
    interval = int(np.median(np.diff(t))) if len(t) > 1 else 0
    return np.append(t[1:], t[-1] + interval)


def _event_frame_messages(ep: EpisodeReader, cfg: ExportConfig) -> Iterator[tuple[int, str, dict]]:
    height, width = ep.dataset.event_size
    for f, end in enumerate(_frame_ends(ep)):
        ns = cfg.host_start_ns + int(end) * 1000
        rgb = event_frame(ep.frame_events(f, f + 1), height, width)
        yield ns, EVENT_FRAME_TOPIC, {"timestamp": _stamp(ns), "frame_id": "event_camera", "width": width,
                                      "height": height, "encoding": "rgb8", "step": width * 3, "data": rgb.tobytes()}


def _packet_messages(ep: EpisodeReader, cfg: ExportConfig) -> Iterator[tuple[int, str, dict]]:
    height, width = ep.dataset.event_size
    events = ep.all_events()
    sensor = events.t + cfg.sensor_start_us
    cuts = np.flatnonzero(np.diff(sensor // cfg.packet_us)) + 1
    encoder = Evt3Encoder()
    for seq, (i0, i1) in enumerate(zip(np.concatenate([[0], cuts]), np.append(cuts, len(sensor)))):
        if i1 == i0:
            continue
        words = encoder.encode(EventArrays(sensor[i0:i1], events.x[i0:i1], events.y[i0:i1], events.p[i0:i1]))
        ns = cfg.host_start_ns + int(events.t[i0]) * 1000
        yield ns, EVENTS_TOPIC, {"header": _header(ns, "event_camera"), "height": height, "width": width, "seq": seq,
                                 "time_base": 0, "encoding": "evt3", "is_bigendian": False,
                                 "events": words.astype("<u2").tobytes()}


def _state_messages(ep: EpisodeReader, cfg: ExportConfig) -> Iterator[tuple[int, str, dict]]:
    steps = ep.steps
    joints = np.asarray(steps.column("joints").to_pylist(), np.float64).reshape(ep.num_frames, -1)
    gripper = steps.column("gripper").to_numpy()
    pos = np.asarray(steps.column("eef_pos").to_pylist(), np.float64)
    quat = np.asarray(steps.column("eef_quat").to_pylist(), np.float64)
    names = [f"joint_{j + 1}" for j in range(joints.shape[1])]
    for f in range(ep.num_frames):
        ns = cfg.host_start_ns + int(ep.t_us[f]) * 1000
        known = not np.isnan(gripper[f])
        yield ns, JOINTS_TOPIC, {
            "header": _header(ns, ""), "name": names + ([GRIPPER_JOINT] if known else []),
            "position": joints[f].tolist() + ([float(gripper[f])] if known else []), "velocity": [], "effort": []}
        if not np.isnan(pos[f]).any() and not np.isnan(quat[f]).any():
            yield ns, POSE_TOPIC, {"header": _header(ns, "base"), "pose": {
                "position": dict(zip("xyz", pos[f].tolist())), "orientation": dict(zip("xyzw", quat[f].tolist()))}}


def _keystep_messages(ep: EpisodeReader, cfg: ExportConfig) -> Iterator[tuple[int, str, dict]]:
    ks = ep.keysteps.to_pylist()
    for row in ks:
        ns = cfg.host_start_ns + int(row["t_us"]) * 1000
        command = row["gripper_command"]
        grip = "close" if command > 0 else "open" if command < 0 else "unknown"
        target = ", ".join(f"{v:.3f}" for v in row["target_pos"])
        yield ns, KEYSTEPS_TOPIC, {
            "stamp": _stamp(ns), "level": _LOG_INFO, "name": "keysteps",
            "msg": f"keystep {row['keystep']}: frame {row['frame']}, {row['event_count']} events in its segment, "
                   f"gripper {grip}, target ({target})",
            "file": "", "function": "", "line": 0}


def export_episode(root: Path, episode: int, out: Path, cfg: ExportConfig = ExportConfig(), progress: bool = True) -> dict:
    """Write episode `episode` of the dataset at `root` to `out` (written to a temp name, then renamed).

    Returns counts per topic.
    """
    ep = Dataset(root).episode(episode)
    out = check_output_path(out, (".mcap",))
    types = {IMAGE_TOPIC: msgdefs.IMAGE, EVENT_FRAME_TOPIC: msgdefs.RAW_IMAGE, EVENTS_TOPIC: msgdefs.EVENT_PACKET,
             JOINTS_TOPIC: msgdefs.JOINT_STATE, POSE_TOPIC: msgdefs.POSE_STAMPED, KEYSTEPS_TOPIC: msgdefs.LOG,
             TF_TOPIC: msgdefs.TF_MESSAGE, CAMERA_INFO_TOPIC: msgdefs.CAMERA_INFO}
    counts = {t: 0 for t in types}
    streams = [s(ep, cfg) for s in (_frame_messages, _event_frame_messages, _packet_messages, _state_messages,
                                    _keystep_messages, _camera_messages)]
    with writing(out) as tmp, open(tmp, "wb") as f:
        writer = Writer(f)
        schemas = {t: writer.register_msgdef(ty, msgdefs.definition(ty)) for t, ty in types.items()}
        info = ep.info
        writer.add_metadata("echo", {"dataset": str(Path(root).resolve()), "episode": str(episode),
                                     "task": info["task"], "instruction": info["instruction"], "ev": str(info["ev"])})
        for ns, topic, msg in tqdm(heapq.merge(*streams, key=lambda m: m[0]), desc="export-mcap", unit="msg",
                                   disable=not progress):
            writer.write_message(topic, schemas[topic], msg, log_time=ns, publish_time=ns)
            counts[topic] += 1
        writer.finish()
    return counts
