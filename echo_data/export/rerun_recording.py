"""`echo-data view --out FILE.rrd`: one episode as a rerun recording (open it with `rerun FILE.rrd`).

Timelines: `time` (a duration from the episode start, at the store's integer-microsecond resolution) and `frame`
(the RGB frame index, on the frame-rate entities). Entities:
  wrist/rgb            Image per frame (time of the frame, frame index)
  wrist/events         Points2D per EVENT_SLICE_US slice of sensor time, stamped at the slice start: every event
                       of the slice at its pixel centre, ON red / OFF blue (the viewer shows the latest slice; widen
                       the visible time range to accumulate more)
  keysteps             TextLog at each keystep: frame, gripper command, events in its segment
  world/eef            Transform3D per frame (eef pose in the robot base frame), Points3D of the current position
  world/eef_trajectory LineStrips3D, static: the whole eef path
  world/keysteps       Points3D, static: the keystep target positions, labelled k0, k1, ...
  world/eef/wrist_camera  Transform3D + Pinhole (simulated episodes, where the camera mount is known) and the
                       image under it, so the 3D view shows the camera's frustum and view
  joints/joint_J, gripper  Scalars per frame (rad; opening 0..1)
The recording is written to a temporary name and renamed, so a killed run leaves no half file.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from echo_data.export.steps import EpisodeSteps
from echo_data.export.camera import camera_mount
from echo_data.outputs import check_output_path, writing
from echo_data.viz.colours import event_colours

APPLICATION_ID = "echo-toolkit"
EVENT_SLICE_US = 1000  # 1 ms of events per Points2D row
TIMELINE = "time"
FRAME_TIMELINE = "frame"


def _seconds(t_us: np.ndarray) -> np.ndarray:
    """Durations for a rerun TimeColumn: numpy timedelta64 in us, so no time is rounded through floats."""
    return np.asarray(t_us, np.int64).astype("timedelta64[us]")


def _log_frames(rec: rr.RecordingStream, ep, steps: EpisodeSteps, on_camera: bool) -> None:
    for f in range(ep.num_frames):
        rec.set_time(TIMELINE, duration=np.timedelta64(int(steps.t_us[f]), "us"))
        rec.set_time(FRAME_TIMELINE, sequence=f)
        image = rr.Image(ep.frame(f))
        rec.log("wrist/rgb", image)
        if on_camera:
            rec.log("world/eef/wrist_camera", image)
    rec.reset_time()


def _log_events(rec: rr.RecordingStream, ep) -> int:
    events = ep.all_events()
    if not len(events):
        return 0
    slices = events.t // EVENT_SLICE_US
    starts = np.flatnonzero(np.r_[True, slices[1:] != slices[:-1]])
    lengths = np.diff(np.r_[starts, len(events)])
    positions = np.stack([events.x + 0.5, events.y + 0.5], axis=1).astype(np.float32)
    rec.send_columns("wrist/events", indexes=[rr.TimeColumn(TIMELINE, duration=_seconds(slices[starts] * EVENT_SLICE_US))],
                     columns=rr.Points2D.columns(positions=positions, colors=event_colours(events.p)).partition(lengths))
    return len(starts)


def _log_state(rec: rr.RecordingStream, steps: EpisodeSteps) -> None:
    times = [rr.TimeColumn(TIMELINE, duration=_seconds(steps.t_us))]
    for j in range(steps.joints.shape[1]):
        rec.send_columns(f"joints/joint_{j + 1}", indexes=times, columns=rr.Scalars.columns(scalars=steps.joints[:, j]))
    if not np.isnan(steps.gripper).all():
        rec.send_columns("gripper", indexes=times, columns=rr.Scalars.columns(scalars=steps.gripper))
    known = ~(np.isnan(steps.eef_pos).any(axis=1) | np.isnan(steps.eef_quat).any(axis=1))
    if known.any():
        pos, quat = steps.eef_pos[known], steps.eef_quat[known]
        known_times = [rr.TimeColumn(TIMELINE, duration=_seconds(steps.t_us[known]))]
        rec.send_columns("world/eef", indexes=known_times,
                         columns=rr.Transform3D.columns(translation=pos, quaternion=quat))
        rec.log("world/eef_trajectory", rr.LineStrips3D([pos]), static=True)


def _log_keysteps(rec: rr.RecordingStream, ep) -> None:
    rows = ep.keysteps.to_pylist()
    for ks in rows:
        rec.set_time(TIMELINE, duration=np.timedelta64(int(ks["t_us"]), "us"))
        command = ks["gripper_command"]
        grip = "close" if command > 0 else "open" if command < 0 else "unknown"
        rec.log("keysteps", rr.TextLog(f"keystep {ks['keystep']}: frame {ks['frame']}, gripper {grip}, "
                                       f"{ks['event_count']} events in its segment"))
    rec.reset_time()
    targets = np.asarray([ks["target_pos"] for ks in rows], np.float32).reshape(-1, 3)
    keep = ~np.isnan(targets).any(axis=1)
    if keep.any():
        rec.log("world/keysteps", rr.Points3D(targets[keep], labels=[f"k{ks['keystep']}" for ks, k in zip(rows, keep) if k]),
                static=True)


def write_recording(ep, out: Path) -> dict:
    """Write the episode (an EpisodeReader) to `out` (.rrd). Returns counts: frames, event slices, events, keysteps."""
    out = check_output_path(out, (".rrd",))
    steps = EpisodeSteps.of(ep)
    mount = camera_mount(ep)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{ep.dataset.root.name}-episode-{ep.episode}")
    with writing(out) as tmp:
        rec.save(str(tmp))
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if mount:
            height, width = ep.dataset.rgb_size
            rec.log("world/eef/wrist_camera", rr.Transform3D(translation=mount.pos, quaternion=mount.quat_xyzw),
                    rr.Pinhole(focal_length=mount.focal_px(height), width=width, height=height), static=True)
        _log_frames(rec, ep, steps, on_camera=mount is not None)
        slices = _log_events(rec, ep)
        _log_state(rec, steps)
        _log_keysteps(rec, ep)
        rec.flush()
        rec.disconnect()
    return {"frames": ep.num_frames, "event_slices": slices, "events": int(ep.info["num_events"]),
            "keysteps": ep.num_keysteps}
