"""Small datasets the tests build themselves (LeRobot-style factories; the fixtures in tests/conftest.py wrap them).

`synthetic_dataset` (echo_data.store.synthetic) writes episodes of a drifting texture with ESIM events; the helpers
here add the two stages a trainer reads: voxels from the real `echo-data voxelize` stage, and stand-in teacher
features (patch projections that move with the image like DINOv3 features, at a fraction of the cost).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from echo_data.pipeline.voxelize_stage import voxelize_dataset
from echo_data.store import Dataset
from echo_data.store.stages import begin_stage, write_shard_array
from echo_data.store.synthetic import synthetic_dataset

TEACHER_ARRAY = "teacher/features"


def write_patch_teacher(root: Path, dim: int = 256, grid: int = 16, seed: int = 0) -> None:
    """Cache stand-in teacher features: each keystep frame's grid x grid patches projected by a fixed random matrix
    and LayerNormed per token, (K, grid^2, dim) float16 in every shard."""
    ds = Dataset(root)
    height, width = ds.rgb_size
    ph, pw = height // grid, width // grid
    projection = np.random.default_rng(seed).normal(size=(ph * pw * 3, dim))
    record = begin_stage(root, "teacher", {"stand_in": "patch projection", "seed": seed}, {TEACHER_ARRAY: "keysteps"})
    for shard in ds.shards:
        starts = {r["episode"]: r["frame_start"] for r in shard.episodes.to_pylist()}
        rows = [starts[e] + f for e, f in zip(shard.keysteps.column("episode").to_pylist(),
                                               shard.keysteps.column("frame").to_pylist())]
        images = np.stack([shard.array("rgb")[r] for r in rows]).astype(np.float64) / 255.0
        k = len(images)
        patches = images.reshape(k, grid, ph, grid, pw, 3).transpose(0, 1, 3, 2, 4, 5).reshape(k, grid * grid, -1)
        f = patches @ projection
        f = (f - f.mean(-1, keepdims=True)) / f.std(-1, keepdims=True)
        write_shard_array(shard.path, TEACHER_ARRAY, f.astype(np.float16), 16, record)


def make_dataset(root: Path, num_episodes: int = 4, seed: int = 0, size: int = 64, teacher: bool = True,
                 voxels: bool = False, **synthetic) -> Path:
    """A synthetic dataset at root (size x size, 40 frames, 5 keysteps unless given), with stand-in teacher
    features and, with `voxels`, the voxelize stage's stored keystep volumes."""
    synthetic_dataset(root, num_episodes=num_episodes, seed=seed, height=size, width=size, **synthetic)
    if teacher:
        write_patch_teacher(root)
    if voxels:
        voxelize_dataset(root, progress=False)
    return Path(root)
