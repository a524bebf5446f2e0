"""Synthetic episodes for tests and benchmarks: a drifting textured pattern and the events it makes.

The events follow ESIM's rule on the pattern's exact log intensity, sampled `substeps` times per frame interval:
a per-pixel reference level, one event per contrast threshold crossed, each at its linearly interpolated time.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from echo_data.store.episode import Episode, EventArrays
from echo_data.store.writer import DatasetWriter

FRAME_INTERVAL_US = 50_000  # 20 Hz, as the simulator's control rate
CONTRAST = 0.2


def pattern_log_intensity(t_us: float, height: int, width: int, velocity: np.ndarray, phase: float) -> np.ndarray:
    """(H, W) float64 log intensity of the pattern at time t_us; velocity (2,) in pixels/s (x, y)."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    s = t_us * 1e-6
    u, v = x - velocity[0] * s, y - velocity[1] * s
    intensity = 0.5 + 0.35 * np.sin(2 * np.pi * u / 17.0 + phase) * np.cos(2 * np.pi * v / 23.0) + 0.1 * np.sin(2 * np.pi * (u + v) / 9.0)
    return np.log(np.clip(intensity, 0.02, 1.0))


def esim_events(log_frames: np.ndarray, times_us: np.ndarray, contrast: float = CONTRAST) -> EventArrays:
    """Events from log intensity samples (S, H, W) at times (S,), reference level set by the first sample."""
    ref = log_frames[0].copy()
    parts = []
    for prev, cur, t0, t1 in zip(log_frames[:-1], log_frames[1:], times_us[:-1], times_us[1:]):
        delta = cur - ref
        n = np.floor(np.abs(delta) / contrast).astype(np.int64)
        ys, xs = np.nonzero(n)
        if len(ys) == 0:
            continue
        sign = np.sign(delta[ys, xs])
        slope = cur[ys, xs] - prev[ys, xs]
        counts = n[ys, xs]
        for k in range(1, counts.max() + 1):
            m = counts >= k
            level = ref[ys[m], xs[m]] + sign[m] * k * contrast
            frac = np.where(slope[m] != 0, (level - prev[ys[m], xs[m]]) / np.where(slope[m] != 0, slope[m], 1), 1.0)
            t = t0 + np.clip(frac, 0.0, 1.0) * (t1 - t0)
            parts.append((np.floor(t).astype(np.int64), xs[m], ys[m], sign[m]))
        ref[ys, xs] += sign * counts * contrast
    if not parts:
        return EventArrays.empty()
    t, x, y, p = (np.concatenate(c) for c in zip(*parts))
    order = np.lexsort((x, y, t))
    return EventArrays(t[order], x[order].astype(np.uint16), y[order].astype(np.uint16), p[order].astype(np.int8))


def synthetic_episode(episode_id: int, seed: int, num_frames: int = 40, height: int = 64, width: int = 64,
                      num_keysteps: int = 5, substeps: int = 4, task: str = "synthetic", ev: float = 0.0) -> Episode:
    """A reproducible episode: same arguments, same bytes."""
    rng = np.random.default_rng([seed, episode_id])
    velocity = rng.uniform(-40, 40, size=2)
    phase = rng.uniform(0, 2 * np.pi)
    t_us = np.arange(num_frames, dtype=np.int64) * FRAME_INTERVAL_US
    sample_t = np.arange(num_frames * substeps + 1, dtype=np.int64) * (FRAME_INTERVAL_US // substeps)
    logs = np.stack([pattern_log_intensity(t, height, width, velocity, phase) for t in sample_t])
    events = esim_events(logs, sample_t)

    gray = np.exp(logs[::substeps][:num_frames])
    tint = np.array([1.0, 0.85, 0.7])
    rgb = np.clip(gray[..., None] * tint * 255.0, 0, 255).astype(np.uint8)

    s = t_us * 1e-6
    eef_pos = np.stack([0.5 + 0.1 * np.sin(s), 0.1 * np.cos(s), 1.0 + 0.05 * s], axis=1).astype(np.float32)
    eef_quat = np.tile(np.array([0.0, 1.0, 0.0, 0.0], np.float32), (num_frames, 1))
    keystep_frame = np.linspace(0, num_frames - 1, num_keysteps).round().astype(np.int64)
    command = np.where(np.arange(num_keysteps) % 2 == 0, -1.0, 1.0).astype(np.float32)
    segment = np.searchsorted(keystep_frame, np.arange(num_frames))
    gripper = np.where(command[np.minimum(segment, num_keysteps - 1)] > 0, 0.0, 1.0).astype(np.float32)
    joints = (np.cumsum(rng.normal(0, 0.01, (num_frames, 7)), axis=0) + np.linspace(-1, 1, 7)).astype(np.float32)
    action = np.concatenate([np.diff(eef_pos, axis=0, append=eef_pos[-1:]), np.zeros((num_frames, 3)),
                             gripper[:, None] * 2 - 1], axis=1).astype(np.float32)
    return Episode(
        episode=episode_id, task=task, instruction="follow the drifting pattern", ev=ev, seed=seed, success=True,
        t_us=t_us, rgb=rgb, eef_pos=eef_pos, eef_quat=eef_quat, gripper=gripper, joints=joints, action=action,
        keystep_frame=keystep_frame, keystep_target_pos=eef_pos[keystep_frame], keystep_target_quat=eef_quat[keystep_frame],
        keystep_gripper=command, events=events, source="synthetic",
    )


def synthetic_config(seed: int, num_frames: int, height: int, width: int, num_keysteps: int) -> dict:
    return {"source": "synthetic", "task": "synthetic", "ev": 0.0, "seed": seed, "num_frames": num_frames,
            "height": height, "width": width, "num_keysteps": num_keysteps, "contrast": CONTRAST}


def synthetic_dataset(root: Path | str, num_episodes: int = 3, seed: int = 0, episodes_per_shard: int = 1,
                      num_frames: int = 40, height: int = 64, width: int = 64, num_keysteps: int = 5) -> Path:
    """Write (or resume) a synthetic dataset of episodes 0..num_episodes-1 at root and return root."""
    writer = DatasetWriter(root, synthetic_config(seed, num_frames, height, width, num_keysteps),
                           rgb_size=(height, width), event_size=(height, width), episodes_per_shard=episodes_per_shard)
    groups: dict[int, list[int]] = {}
    for e in writer.pending(list(range(num_episodes))):
        groups.setdefault(writer.shard_of(e), []).append(e)
    for ids in groups.values():
        writer.write_shard([synthetic_episode(e, seed, num_frames, height, width, num_keysteps) for e in ids])
    writer.finish()
    return Path(root)
