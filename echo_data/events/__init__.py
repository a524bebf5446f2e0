"""Event windows and signed voxel volumes (paper Sec. III-B): binning, time reversal, windows, stored volumes."""
from echo_data.events.reverse import reverse
from echo_data.events.volumes import episode_counts, episode_volume, stored_volumes
from echo_data.events.voxelize import (
    VOXEL_BINS,
    counts_to_stored,
    counts_to_volume,
    stored_to_volume,
    voxel_counts,
    voxelize,
)
from echo_data.events.windows import (
    MAX_DURATION_JITTER,
    RECENT_INTERVALS,
    interval_windows,
    jittered_window,
    keystep_window,
    keystep_windows,
    recent_intervals_window,
    span_window,
)

__all__ = [
    "MAX_DURATION_JITTER", "RECENT_INTERVALS", "VOXEL_BINS", "counts_to_stored", "counts_to_volume",
    "episode_counts", "episode_volume", "interval_windows", "jittered_window", "keystep_window", "keystep_windows",
    "recent_intervals_window", "reverse", "span_window", "stored_to_volume", "stored_volumes", "voxel_counts",
    "voxelize",
]
