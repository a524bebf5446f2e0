"""Arrow schemas of the format's tables and the conversion from an `Episode` to table rows."""
from __future__ import annotations

import numpy as np
import pyarrow as pa

from echo_data.store.episode import Episode

_f32 = pa.float32()


def _vec(n: int) -> pa.DataType:
    return pa.list_(_f32, n)


STEPS_SCHEMA = pa.schema(
    [
        pa.field("episode", pa.int64(), nullable=False),
        pa.field("frame", pa.int32(), nullable=False),
        pa.field("t_us", pa.int64(), nullable=False),
        pa.field("eef_pos", _vec(3), nullable=False),
        pa.field("eef_quat", _vec(4), nullable=False),
        pa.field("gripper", _f32, nullable=False),
        pa.field("joints", pa.list_(_f32), nullable=False),
        pa.field("action", pa.list_(_f32), nullable=False),
        pa.field("keystep", pa.int32(), nullable=False),
    ],
    metadata={
        "description": "one row per RGB frame",
        "t_us": "microseconds from the episode start",
        "eef_pos": "end-effector position, m, robot base frame",
        "eef_quat": "end-effector orientation, quaternion xyzw",
        "gripper": "gripper opening in [0, 1] (1 = fully open)",
        "joints": "arm joint positions, rad",
        "action": ("command applied after this frame; simulated demos and rollouts (source sim, rollout): 7 "
                   "floats, the OSC target position (3) m and orientation as an axis-angle vector (3) rad in the "
                   "robot base frame, then the gripper command (1, -1 open / +1 closed); imported recordings "
                   "(source mcap:...): 8 floats, the next frame's eef_pos (3), eef_quat (4) and gripper (1)"),
        "keystep": "index of the keystep segment this frame belongs to: the first keystep k with frame(k) >= frame",
    },
)

KEYSTEPS_SCHEMA = pa.schema(
    [
        pa.field("episode", pa.int64(), nullable=False),
        pa.field("keystep", pa.int32(), nullable=False),
        pa.field("frame", pa.int32(), nullable=False),
        pa.field("t_us", pa.int64(), nullable=False),
        pa.field("target_pos", _vec(3), nullable=False),
        pa.field("target_quat", _vec(4), nullable=False),
        pa.field("gripper_command", _f32, nullable=False),
        pa.field("segment_start_frame", pa.int32(), nullable=False),
        pa.field("segment_end_frame", pa.int32(), nullable=False),
        pa.field("segment_t0_us", pa.int64(), nullable=False),
        pa.field("segment_t1_us", pa.int64(), nullable=False),
        pa.field("event_count", pa.int64(), nullable=False),
    ],
    metadata={
        "description": "one row per keystep; row i of voxels and teacher/features belongs to row i",
        "segment": "keystep k's event segment is [t_us of keystep k-1, t_us of keystep k); keystep 0 has an empty one",
        "gripper_command": "-1 open, +1 closed",
        "event_count": "events inside the segment",
    },
)

EPISODES_SCHEMA = pa.schema(
    [
        pa.field("episode", pa.int64(), nullable=False),
        pa.field("shard", pa.string(), nullable=False),
        pa.field("task", pa.string(), nullable=False),
        pa.field("instruction", pa.string(), nullable=False),
        pa.field("ev", _f32, nullable=False),
        pa.field("seed", pa.int64(), nullable=False),
        pa.field("success", pa.bool_(), nullable=False),
        pa.field("attempts", pa.int32(), nullable=False),
        pa.field("source", pa.string(), nullable=False),
        pa.field("num_frames", pa.int64(), nullable=False),
        pa.field("num_keysteps", pa.int64(), nullable=False),
        pa.field("num_events", pa.int64(), nullable=False),
        pa.field("duration_us", pa.int64(), nullable=False),
        pa.field("frame_start", pa.int64(), nullable=False),
        pa.field("keystep_start", pa.int64(), nullable=False),
        pa.field("event_start", pa.int64(), nullable=False),
    ],
    metadata={
        "description": "one row per episode, rebuilt from the shards' own episodes.parquet",
        "frame_start": "first row of this episode in its shard's rgb, steps and frame_event_offsets",
        "keystep_start": "first row of this episode in its shard's keysteps, voxels and teacher/features",
        "event_start": "first row of this episode in its shard's events/*",
        "duration_us": "t_us of the last frame minus t_us of the first, plus one frame interval",
    },
)

TRIGGERS_SCHEMA = pa.schema(
    [
        pa.field("episode_id", pa.int64(), nullable=False),
        pa.field("t_us", pa.int64(), nullable=False),
        pa.field("channel", pa.int16(), nullable=False),
        pa.field("polarity", pa.int8(), nullable=False),
    ],
    metadata={
        "description": "one row per external trigger edge the event camera recorded (imported recordings)",
        "t_us": "microseconds from the episode start, the clock of events/t",
        "channel": "trigger input id of the camera",
        "polarity": "+1 rising edge, -1 falling edge",
    },
)

IMU_SCHEMA = pa.schema(
    [
        pa.field("episode_id", pa.int64(), nullable=False),
        pa.field("t_us", pa.int64(), nullable=False),
        pa.field("accel", _vec(3), nullable=False),
        pa.field("gyro", _vec(3), nullable=False),
        pa.field("temperature", _f32, nullable=False),
    ],
    metadata={
        "description": "one row per inertial sample of the event camera (imported recordings)",
        "t_us": "microseconds from the episode start, the clock of events/t",
        "accel": "acceleration, m/s^2, camera frame",
        "gyro": "angular velocity, rad/s, camera frame",
        "temperature": "IMU temperature, degrees C (NaN if not measured)",
    },
)

TABLE_SCHEMAS = {"steps": STEPS_SCHEMA, "keysteps": KEYSTEPS_SCHEMA, "episodes": EPISODES_SCHEMA,
                 "triggers": TRIGGERS_SCHEMA, "imu": IMU_SCHEMA}


def _fixed(values: np.ndarray, n: int) -> pa.Array:
    flat = np.ascontiguousarray(values, np.float32).reshape(-1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat, _f32), n)


def _ragged(values: np.ndarray) -> pa.Array:
    values = np.ascontiguousarray(values, np.float32)
    rows, width = values.shape
    offsets = np.arange(rows + 1, dtype=np.int32) * width  # also for width 0 (a recording without joints)
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(values.reshape(-1), _f32))


def frame_keystep_index(keystep_frame: np.ndarray, num_frames: int) -> np.ndarray:
    """(F,) int32: for each frame, the first keystep k with keystep_frame[k] >= frame (last keystep past the end)."""
    k = np.searchsorted(keystep_frame, np.arange(num_frames), side="left")
    return np.minimum(k, len(keystep_frame) - 1).astype(np.int32)


def steps_table(ep: Episode) -> pa.Table:
    n = ep.num_frames
    return pa.Table.from_arrays(
        [
            pa.array(np.full(n, ep.episode, np.int64)),
            pa.array(np.arange(n, dtype=np.int32)),
            pa.array(np.asarray(ep.t_us, np.int64)),
            _fixed(ep.eef_pos, 3),
            _fixed(ep.eef_quat, 4),
            pa.array(np.asarray(ep.gripper, np.float32)),
            _ragged(ep.joints),
            _ragged(ep.action),
            pa.array(frame_keystep_index(np.asarray(ep.keystep_frame), n)),
        ],
        schema=STEPS_SCHEMA,
    )


def keysteps_table(ep: Episode, frame_event_offsets: np.ndarray) -> pa.Table:
    """frame_event_offsets: (F+1,) this episode's offsets, relative to its first event."""
    frames = np.asarray(ep.keystep_frame, np.int64)
    t = np.asarray(ep.t_us, np.int64)
    starts = np.concatenate([frames[:1], frames[:-1]])
    n = len(frames)
    return pa.Table.from_arrays(
        [
            pa.array(np.full(n, ep.episode, np.int64)),
            pa.array(np.arange(n, dtype=np.int32)),
            pa.array(frames.astype(np.int32)),
            pa.array(t[frames]),
            _fixed(ep.keystep_target_pos, 3),
            _fixed(ep.keystep_target_quat, 4),
            pa.array(np.asarray(ep.keystep_gripper, np.float32)),
            pa.array(starts.astype(np.int32)),
            pa.array(frames.astype(np.int32)),
            pa.array(t[starts]),
            pa.array(t[frames]),
            pa.array((frame_event_offsets[frames] - frame_event_offsets[starts]).astype(np.int64)),
        ],
        schema=KEYSTEPS_SCHEMA,
    )


def triggers_table(ep: Episode) -> pa.Table:
    tr = ep.triggers
    return pa.Table.from_arrays(
        [pa.array(np.full(len(tr), ep.episode, np.int64)), pa.array(np.asarray(tr.t, np.int64)),
         pa.array(np.asarray(tr.channel, np.int16)), pa.array(np.asarray(tr.polarity, np.int8))],
        schema=TRIGGERS_SCHEMA)


def imu_table(ep: Episode) -> pa.Table:
    imu = ep.imu
    return pa.Table.from_arrays(
        [pa.array(np.full(len(imu), ep.episode, np.int64)), pa.array(np.asarray(imu.t, np.int64)),
         _fixed(imu.accel, 3), _fixed(imu.gyro, 3), pa.array(np.asarray(imu.temperature, np.float32))],
        schema=IMU_SCHEMA)


def schema_to_json(schema: pa.Schema) -> dict:
    """A plain description of an Arrow schema (what schemas/*.arrow.json hold)."""
    meta = {k.decode(): v.decode() for k, v in (schema.metadata or {}).items()}
    return {
        "description": meta.pop("description", ""),
        "fields": [
            {"name": f.name, "type": str(f.type), "nullable": f.nullable, **({"doc": meta[f.name]} if f.name in meta else {})}
            for f in schema
        ],
        "notes": {k: v for k, v in meta.items() if k not in schema.names},
    }
