"""Voxel volumes of a stored episode: voxelized on the fly from its events, or read back from the `voxels` stage."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from echo_data.events.voxelize import VOXEL_BINS, counts_to_volume, stored_to_volume, voxel_counts

if TYPE_CHECKING:  # the store's reader may call back into these functions, so no import cycle at run time
    from echo_data.store import EpisodeReader

VOXELS_ARRAY = "voxels"


def episode_counts(ep: EpisodeReader, t0_us: int, t1_us: int, bins: int = VOXEL_BINS) -> np.ndarray:
    """(bins, He, We) int32 signed event counts of the episode's window [t0_us, t1_us).

    Only the window's events are read (the reader binary-searches them). An empty window (t0 == t1, e.g. keystep 0)
    gives all zeros, as the stored row does; a reversed one raises ValueError.
    """
    t0_us, t1_us = int(t0_us), int(t1_us)
    height, width = ep.dataset.event_size
    if t1_us == t0_us:
        return np.zeros((bins, height, width), np.int32)
    if t1_us < t0_us:
        raise ValueError(f"event window [{t0_us}, {t1_us}) us of episode {ep.episode} is reversed")
    ev = ep.events(t0_us, t1_us)
    return voxel_counts(ev.t, ev.x, ev.y, ev.p, t0_us, t1_us, bins, height, width)


def episode_volume(ep: EpisodeReader, t0_us: int, t1_us: int, bins: int = VOXEL_BINS) -> np.ndarray:
    """(bins, He, We) float32 voxel volume of the episode's window [t0_us, t1_us), values in [-1, 1].

    Cheap enough for a DataLoader worker: cost is proportional to the window's events (bench/voxelize.py).
    """
    return counts_to_volume(episode_counts(ep, t0_us, t1_us, bins))


def stored_volumes(ep: EpisodeReader) -> np.ndarray:
    """(R, bins, He, We) float32: the episode's rows of the `voxels` stage array (R = keysteps or frames, per the
    stage record), decoded from the stored int8 (2x the value)."""
    return stored_to_volume(ep.stage_rows(VOXELS_ARRAY))
