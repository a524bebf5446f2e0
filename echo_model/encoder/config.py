"""The event encoder's frozen config with the paper's defaults (Sec. IV-B, V-A)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EncoderConfig:
    """Event encoder f_theta: (B, in_channels, H, W) voxel volume -> (B, grid*grid, dim) tokens (Sec. IV-B).

    The conv stem halves the resolution `len(stem_channels)` times (stride 2**len), then adaptive average
    pooling brings any remaining resolution to `grid x grid`: H, W must be divisible by the stem stride and
    H / stride, W / stride at least `grid` (so pooling only ever averages, never replicates).
    The paper fixes C, D, N and "about 60M parameters"; the stem widths and the depth are ours (58.66M).
    """

    in_channels: int = 6  # C = 6 temporal bins
    dim: int = 1024  # D
    grid: int = 8  # N = grid * grid = 64 tokens, row-major
    stem_channels: tuple[int, ...] = (128, 256, 512)
    depth: int = 4  # attention blocks after the stem
    heads: int = 16
    mlp_ratio: float = 4.0
    norm_groups: int = 32  # GroupNorm groups in the conv stem

    @property
    def num_tokens(self) -> int:
        return self.grid * self.grid

    @property
    def stem_stride(self) -> int:
        return 2 ** len(self.stem_channels)
