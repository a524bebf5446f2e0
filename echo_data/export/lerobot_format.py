"""LeRobotDataset v3.0 on disk, as LeRobot 0.4 reads it: paths, features, meta/info.json, meta/tasks.parquet.

    meta/info.json                          codebase_version "v3.0", fps, features, totals, path templates
    meta/stats.json                         per feature: min, max, mean, std, count, q01, q10, q50, q90, q99
    meta/tasks.parquet                      one row per task string (the pandas index `task`) and its task_index
    meta/episodes/chunk-000/file-000.parquet  one row per episode: length, tasks, file indices, stats/*
    data/chunk-000/file-000.parquet         one row per frame: the non-video features
    videos/<key>/chunk-000/file-000.mp4     the video features, episodes one after the other
    events/chunk-000/file-000.parquet       (ours) the raw events: episode_index, t_us, x, y, p

File k of the data, video, events and episodes folders holds the same episodes (chunk = k // 1000,
file = k % 1000), so an export written part by part resumes at the first part without its episodes file.
"""
from __future__ import annotations

import json

import pyarrow as pa

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # files per chunk folder (LeRobot's default)
DATA_FILE_MB = 100  # a part is closed once its data file, events file or video reaches these sizes (LeRobot's)
VIDEO_FILE_MB = 200
_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = f"data/{_FILE}.parquet"
VIDEO_PATH = "videos/{video_key}/" + _FILE + ".mp4"
EPISODES_PATH = f"meta/episodes/{_FILE}.parquet"
EVENTS_PATH = f"events/{_FILE}.parquet"
INFO_PATH, STATS_PATH, TASKS_PATH, CARD_PATH = "meta/info.json", "meta/stats.json", "meta/tasks.parquet", "README.md"

WRIST = "observation.images.wrist"
STATE = "observation.state"
ACTION = "action"
EVENTS = "observation.events"
T_US = "t_us"
INDEX_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")

EVENTS_SCHEMA = pa.schema([
    pa.field("episode_index", pa.int64(), nullable=False),
    pa.field("t_us", pa.int64(), nullable=False),
    pa.field("x", pa.uint16(), nullable=False),
    pa.field("y", pa.uint16(), nullable=False),
    pa.field("p", pa.int8(), nullable=False),
])


def part_indices(part: int) -> dict:
    """{'chunk_index', 'file_index'} of part k."""
    return {"chunk_index": part // CHUNKS_SIZE, "file_index": part % CHUNKS_SIZE}


def state_names(num_joints: int) -> list[str]:
    """The floats of observation.state, in order."""
    return (["eef_x", "eef_y", "eef_z", "eef_qx", "eef_qy", "eef_qz", "eef_qw", "gripper_opening"]
            + [f"joint_{j + 1}" for j in range(num_joints)])


STATE_DOC = ("eef_x/y/z: grip-site position in the robot base frame, m; eef_qx/qy/qz/qw: its orientation, unit "
             "quaternion xyzw in the base frame; gripper_opening: 0 closed .. 1 fully open; joint_J: arm joint "
             "positions, rad. NaN where the recording had no such stream.")

# What the action floats are, by the source of the dataset (dataset.json config.source) and their count.
_ACTIONS = {
    ("sim", 7): (["target_x", "target_y", "target_z", "target_rx", "target_ry", "target_rz", "gripper_command"],
                 "the OSC_POSE command sent after this frame: absolute grip-site target position (m) and orientation "
                 "(axis-angle, rad) in the robot base frame, gripper -1 open / +1 close"),
    ("synthetic", 7): (["dx", "dy", "dz", "drx", "dry", "drz", "gripper_command"],
                       "synthetic test data: the eef position change to the next frame (m), zero rotation, "
                       "gripper -1 open / +1 closed"),
}
_NEXT_STATE_ACTION = (["next_eef_x", "next_eef_y", "next_eef_z", "next_eef_qx", "next_eef_qy", "next_eef_qz",
                       "next_eef_qw", "next_gripper_opening"],
                      "recorded robot: the next frame's eef pose (base frame, m and quaternion xyzw) and gripper "
                      "opening (the last frame repeats its own)")


def action_names(source: str, width: int) -> tuple[list[str], str]:
    """The names of the action floats and what they mean, for a dataset of this source and action width."""
    if (source, width) in _ACTIONS:
        return _ACTIONS[(source, width)]
    if width == len(_NEXT_STATE_ACTION[0]) and source not in ("sim", "synthetic"):
        return _NEXT_STATE_ACTION
    return [f"action_{i}" for i in range(width)], f"the {width} action values the {source} dataset stored"


def features(rgb_size: tuple[int, int], event_size: tuple[int, int], num_joints: int, actions: list[str],
             bins: int, fps: int, video_info: dict) -> dict:
    """The `features` of meta/info.json. observation.events is left out when bins is 0."""
    height, width = rgb_size
    out = {
        WRIST: {"dtype": "video", "shape": [height, width, 3], "names": ["height", "width", "channels"],
                "info": video_info},
        STATE: {"dtype": "float32", "shape": [len(state_names(num_joints))], "names": state_names(num_joints)},
        ACTION: {"dtype": "float32", "shape": [len(actions)], "names": actions},
    }
    if bins:
        out[EVENTS] = {"dtype": "float32", "shape": [bins, *event_size], "names": ["bins", "height", "width"]}
    out[T_US] = {"dtype": "int64", "shape": [1], "names": None}
    out["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    for name in INDEX_FEATURES[1:]:
        out[name] = {"dtype": "int64", "shape": [1], "names": None}
    return out


def video_info(height: int, width: int, fps: int) -> dict:
    """The `info` of a video feature, as LeRobot's get_video_info reports an H.264 file."""
    return {"video.height": height, "video.width": width, "video.codec": "h264", "video.pix_fmt": "yuv420p",
            "video.is_depth_map": False, "video.fps": fps, "video.channels": 3, "has_audio": False}


def info_json(fps: int, feature_dict: dict, total_episodes: int, total_frames: int, total_tasks: int,
              robot_type: str | None, echo: dict) -> dict:
    """meta/info.json. `echo` describes what LeRobot does not know about: the raw events and the source."""
    return {
        "codebase_version": CODEBASE_VERSION, "robot_type": robot_type,
        "total_episodes": total_episodes, "total_frames": total_frames, "total_tasks": total_tasks,
        "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": DATA_FILE_MB, "video_files_size_in_mb": VIDEO_FILE_MB,
        "fps": fps, "splits": {"train": f"0:{total_episodes}"},
        "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": feature_dict,
        "events_path": EVENTS_PATH, "echo": echo,
    }


def tasks_table(tasks: list[str]) -> pa.Table:
    """meta/tasks.parquet: columns task, task_index, with pandas metadata making `task` the index (LeRobot reads
    the file with pandas and looks task strings up in the index)."""
    pandas_meta = {
        "index_columns": ["task"], "column_indexes": [],
        "columns": [{"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None},
                    {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
                     "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3",
    }
    schema = pa.schema([pa.field("task", pa.string()), pa.field("task_index", pa.int64())],
                       metadata={b"pandas": json.dumps(pandas_meta).encode()})
    return pa.table({"task": tasks, "task_index": list(range(len(tasks)))}, schema=schema)
