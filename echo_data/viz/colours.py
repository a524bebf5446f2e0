"""Events and voxel volumes as colours: ON red, OFF blue, white where nothing happened.

Every picture of events in the toolkit (contact sheets, videos, MCAP event frames, rerun recordings) takes its
colours from here, so they all read the same.
"""
from __future__ import annotations

import numpy as np

from echo_data.store.episode import EventArrays

ON_RGB = np.array([230, 40, 40], np.uint8)
OFF_RGB = np.array([40, 80, 230], np.uint8)
BACKGROUND_RGB = np.array([255, 255, 255], np.uint8)
FULL_COLOUR_PERCENTILE = 99.0  # of |net| over the pixels with events: the densest 1% are drawn in full colour


def net_polarity(events: EventArrays, height: int, width: int) -> np.ndarray:
    """(H, W) int64: per pixel, its ON events minus its OFF events."""
    flat = events.y.astype(np.int64) * width + events.x.astype(np.int64)
    net = np.bincount(flat, weights=np.sign(events.p.astype(np.int64)), minlength=height * width)
    return np.rint(net).astype(np.int64).reshape(height, width)


def full_colour_count(net: np.ndarray) -> int:
    """The |net| at which a pixel reaches its full colour: the FULL_COLOUR_PERCENTILE of |net| over the pixels with
    events, at least 1. A sparse window (every |net| = 1) is drawn in full colours, and a dense one (hundreds of
    thousands of events, most pixels firing many times) is shaded by density instead of saturating."""
    active = np.abs(net[net != 0])
    if active.size == 0:
        return 1
    return max(1, int(np.ceil(np.percentile(active, FULL_COLOUR_PERCENTILE))))


def shade(net: np.ndarray, full_at: int) -> np.ndarray:
    """(..., 3) uint8 colours of net polarities: white at 0, towards ON_RGB / OFF_RGB with sqrt(|net| / full_at),
    full colour from |net| >= full_at (the square root keeps single events visible beside dense pixels)."""
    strength = np.sqrt(np.minimum(np.abs(net) / float(full_at), 1.0))[..., None]
    target = np.where((net > 0)[..., None], ON_RGB.astype(np.float32), OFF_RGB.astype(np.float32))
    background = BACKGROUND_RGB.astype(np.float32)
    return np.rint(background + strength * (target - background)).astype(np.uint8)


def event_frame(events: EventArrays, height: int, width: int, full_at: int | None = None) -> np.ndarray:
    """(H, W, 3) uint8: each pixel shaded by its net polarity (`shade`); full_at None scales by the window's own
    density (`full_colour_count`)."""
    net = net_polarity(events, height, width)
    return shade(net, full_colour_count(net) if full_at is None else full_at)


def voxel_image(volume: np.ndarray) -> np.ndarray:
    """(bins, H, W) volume in [-1, 1] -> (H, W * bins, 3) uint8 RGB, the bins side by side in time order.

    White where a bin nets to zero; ON (positive) shades towards red and OFF (negative) towards blue in proportion
    to |value|, reaching the full colour at |value| = 1.
    """
    volume = np.asarray(volume, np.float32)
    if volume.ndim != 3:
        raise ValueError(f"a voxel volume is (bins, H, W), got shape {volume.shape}")
    bins, height, width = volume.shape
    v = np.clip(volume, -1.0, 1.0)[..., None]
    on, off, background = (c.astype(np.float32) for c in (ON_RGB, OFF_RGB, BACKGROUND_RGB))
    rgb = background + np.abs(v) * (np.where(v > 0, on, off) - background)  # (bins, H, W, 3)
    return np.round(rgb.transpose(1, 0, 2, 3).reshape(height, bins * width, 3)).astype(np.uint8)


def event_colours(p: np.ndarray) -> np.ndarray:
    """(N, 3) uint8: ON_RGB for p > 0, OFF_RGB otherwise (for drawing single events as points)."""
    return np.where((np.asarray(p) > 0)[:, None], ON_RGB, OFF_RGB)
