"""uint8 RGB frames -> normalized model input, and the one-pixel shifts of that input."""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from echo_data.teacher.model import Normalization


def pixel_values(images: np.ndarray, size: int, norm: Normalization, device: torch.device) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, size, size) float32, in the DINOv3 processor's order: rescale, resize
    (bilinear, antialiased), normalize."""
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise ValueError(f"expected (B, H, W, 3) uint8 frames, got {images.shape} {images.dtype}")
    x = torch.from_numpy(np.ascontiguousarray(images)).to(device).permute(0, 3, 1, 2).float() * norm.rescale
    if x.shape[-2:] != (size, size):
        x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    mean = torch.tensor(norm.mean, dtype=x.dtype, device=device)[:, None, None]
    std = torch.tensor(norm.std, dtype=x.dtype, device=device)[:, None, None]
    return (x - mean) / std


def shift(pixels: torch.Tensor, dy: int, dx: int) -> torch.Tensor:
    """(B, C, S, S) moved dy pixels down and dx right: the top rows / left columns are replicated edge pixels,
    the bottom / right ones fall off, so the size stays S x S. Replicating commutes with the per-channel
    normalization, so shifting before or after normalizing gives the same input."""
    if dy == 0 and dx == 0:
        return pixels
    size_h, size_w = pixels.shape[-2:]
    padded = F.pad(pixels, (dx, 0, dy, 0), mode="replicate")
    return padded[..., :size_h, :size_w]
