"""Names and paths of format v1. These names are the contract other tools rely on."""
from __future__ import annotations

import re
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


_SHARD_NAME = re.compile(r"shard-\d{5,}")


def shard_name(index: int) -> str:
    return f"shard-{index:05d}"


def shard_index(name: str) -> int:
    return int(name.split("-")[1])


def shards_dir(root: Path) -> Path:
    return Path(root) / SHARDS_DIR


def shard_path(root: Path, index: int) -> Path:
    return shards_dir(root) / shard_name(index)


def shard_dirs(root: Path) -> list[Path]:
    """The shard folders of a dataset (named shard-NNNNN), sorted."""
    d = shards_dir(root)
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if _SHARD_NAME.fullmatch(p.name) and p.is_dir())


def stray_entries(root: Path) -> list[Path]:
    """What lies in shards/ that is no shard folder (temps and locks, whose names start with a dot, aside)."""
    d = shards_dir(root)
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if not p.name.startswith(".") and not (_SHARD_NAME.fullmatch(p.name) and p.is_dir()))
