"""Time reversal of a voxel volume: V_rev = -Flip(V) (paper Sec. IV-A, motion-direction contrast)."""
from __future__ import annotations

import numpy as np


def reverse(volume):
    """The time-reversed twin of a volume: bins in reverse order, polarity negated.

    volume: (..., bins, H, W), a numpy array or any array type with `.flip(dim)` (e.g. a torch tensor, so the model
    can reverse batches on the device). Returns a new array of the same shape and dtype; reverse(reverse(v)) == v.
    """
    if isinstance(volume, np.ndarray):
        if volume.ndim < 3:
            raise ValueError(f"a voxel volume is (..., bins, H, W), got shape {volume.shape}")
        return -np.flip(volume, axis=-3)
    return -volume.flip(-3)
