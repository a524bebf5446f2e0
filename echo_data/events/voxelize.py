"""Signed voxel volumes: events of a half-open time window binned into equal-duration slices (paper Sec. III-B).

A volume holds, per bin and pixel, the signed event count (ON minus OFF) halved and clipped to [-1, 1]. The format
stores it as int8 holding twice the value (the count clipped to [-2, 2]), which is lossless.
"""
from __future__ import annotations

import numba
import numpy as np

VOXEL_BINS = 6  # C in the paper


@numba.njit(cache=True, nogil=True)
def _accumulate(t, x, y, p, t_start, duration, bins, height, width, out):
    """Add each event of [t_start, t_start + duration) to out (bins*height*width,) int32; returns off-sensor count."""
    plane = height * width
    off_sensor = 0
    # Unsigned offsets: an event before t_start wraps to a huge offset and fails the one range test, and the
    # unsigned division is markedly cheaper than numba's floor division of signed integers.
    span = np.uint64(duration)
    ubins = np.uint64(bins)
    for i in range(t.shape[0]):
        dt = np.uint64(t[i] - t_start)
        if dt >= span:
            continue
        xi = np.int64(x[i])
        yi = np.int64(y[i])
        if xi < 0 or yi < 0 or xi >= width or yi >= height:
            off_sensor += 1
            continue
        cell = np.int64(dt * ubins // span) * plane + yi * width + xi
        out[cell] += np.int32(p[i] > 0) * 2 - 1
    return off_sensor


def _as_polarity(p: np.ndarray) -> np.ndarray:
    """Polarity as a numeric array: int8 +-1, or bool / uint8 0-1 (0 = OFF). Anything > 0 counts as ON."""
    p = np.ascontiguousarray(p)
    return p.view(np.uint8) if p.dtype == np.bool_ else p


def voxel_counts(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray, t_start: int, t_end: int,
                 bins: int, height: int, width: int) -> np.ndarray:
    """Raw signed event counts (ON minus OFF) of the window [t_start, t_end) in `bins` equal-duration bins.

    t: (N,) integer us, in any order; x, y: (N,) integer pixels; p: (N,) int8 +-1 or bool / uint8 0-1 (0 = OFF).
    An event falls in bin ((t - t_start) * bins) // (t_end - t_start); events outside the window are ignored.
    Returns (bins, height, width) int32. Raises ValueError for an empty or reversed window, mismatched lengths,
    non-integer times or events outside the height x width sensor.
    """
    t_start, t_end, bins, height, width = int(t_start), int(t_end), int(bins), int(height), int(width)
    if t_end <= t_start:
        raise ValueError(f"event window [{t_start}, {t_end}) us is empty or reversed: t_end must be > t_start")
    if bins < 1 or height < 1 or width < 1:
        raise ValueError(f"volume shape ({bins}, {height}, {width}) must be positive in every axis")
    t, x, y, p = np.ascontiguousarray(t), np.ascontiguousarray(x), np.ascontiguousarray(y), _as_polarity(p)
    if not (t.shape == x.shape == y.shape == p.shape and t.ndim == 1):
        raise ValueError(f"event arrays must be 1-D of equal length, got t{t.shape} x{x.shape} y{y.shape} p{p.shape}")
    if not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"event times must be integer microseconds, got dtype {t.dtype}")
    out = np.zeros(bins * height * width, np.int32)
    off_sensor = _accumulate(t.astype(np.int64, copy=False), x, y, p, t_start, t_end - t_start, bins, height,
                             width, out)
    if off_sensor:
        raise ValueError(f"{off_sensor} events in [{t_start}, {t_end}) us lie outside the {width}x{height} sensor")
    return out.reshape(bins, height, width)


def voxelize(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray, t_start: int, t_end: int,
             bins: int, height: int, width: int) -> np.ndarray:
    """The signed voxel volume of [t_start, t_end): (bins, height, width) float32, values in {-1, -0.5, 0, 0.5, 1}.

    Arguments as in `voxel_counts`; the counts are halved and clipped to [-1, 1].
    """
    return counts_to_volume(voxel_counts(t, x, y, p, t_start, t_end, bins, height, width))


def counts_to_volume(counts: np.ndarray) -> np.ndarray:
    """Signed integer counts -> float32 volume: halved and clipped to [-1, 1]. Same shape."""
    return np.clip(counts, -2, 2).astype(np.float32) * np.float32(0.5)


def counts_to_stored(counts: np.ndarray) -> np.ndarray:
    """Signed integer counts -> the stored int8 form (2x the volume value, i.e. the count clipped to [-2, 2])."""
    return np.clip(counts, -2, 2).astype(np.int8)


def stored_to_volume(stored: np.ndarray) -> np.ndarray:
    """The stored int8 form (any shape) -> float32 volume values."""
    return np.asarray(stored, np.int8).astype(np.float32) * np.float32(0.5)
