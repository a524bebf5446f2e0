"""Names and paths of format v1. These names are the contract other tools rely on."""
from __future__ import annotations

from pathlib import Path

FORMAT_NAME = "echo-dataset"
FORMAT_VERSION = 1

DATASET_JSON = "dataset.json"
EPISODES_PARQUET = "episodes.parquet"
SHARDS_DIR = "shards"
ARRAYS_ZARR = "arrays.zarr"
STEPS_PARQUET = "steps.parquet"
KEYSTEPS_PARQUET = "keysteps.parquet"
SHARD_EPISODES_PARQUET = "episodes.parquet"
SHARD_JSON = "shard.json"
TRIGGERS_PARQUET = "triggers.parquet"  # recordings with external triggers
IMU_PARQUET = "imu.parquet"  # recordings with inertial samples

RGB = "rgb"
EVENTS_T, EVENTS_X, EVENTS_Y, EVENTS_P = "events/t", "events/x", "events/y", "events/p"
FRAME_EVENT_OFFSETS = "frame_event_offsets"

# Chunk sizes along the first axis. Chunks are stored raw (no compression) so that
# readers can memory-map them; see schemas/README.md.
RGB_CHUNK_FRAMES = 16
EVENT_CHUNK = 1 << 18


def shard_name(index: int) -> str:
    return f"shard-{index:05d}"


def shard_index(name: str) -> int:
    return int(name.split("-")[1])


def shards_dir(root: Path) -> Path:
    return Path(root) / SHARDS_DIR


def shard_path(root: Path, index: int) -> Path:
    return shards_dir(root) / shard_name(index)
