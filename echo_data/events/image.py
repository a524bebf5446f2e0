"""A voxel volume as a picture, for `echo-data view` and figures."""
from __future__ import annotations

import numpy as np

from echo_data import viz

# The palette of event frames, so voxel pictures and event frames read the same.
ON_RGB, OFF_RGB, BACKGROUND_RGB = (c.astype(np.float32) for c in (viz.ON_RGB, viz.OFF_RGB, viz.BACKGROUND_RGB))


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
    target = np.where(v > 0, ON_RGB, OFF_RGB)
    rgb = BACKGROUND_RGB + np.abs(v) * (target - BACKGROUND_RGB)  # (bins, H, W, 3)
    return np.round(rgb.transpose(1, 0, 2, 3).reshape(height, bins * width, 3)).astype(np.uint8)
