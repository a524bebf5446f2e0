"""Teacher features of RGB frames: normed DINOv3 layers -> PCA -> per-token LayerNorm -> mean over shifts.

For each shift (dy, dx) of the resized, normalized image the chosen layers' patch tokens are concatenated,
projected with the PCA basis and LayerNormed per token (no affine parameters); the result is the mean of those
per-shift features. LayerNorm comes before the average (the paper's order), so every shifted run has per-token
mean 0 and variance 1, and the stored feature is exactly the mean of the shifted runs: per-token mean 0, variance
at most 1 (less where the shifts disagree).
"""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch
import torch.nn.functional as F

from echo_data.teacher.config import TeacherConfig
from echo_data.teacher.errors import TeacherError
from echo_data.teacher.layers import patch_tokens
from echo_data.teacher.model import Teacher
from echo_data.teacher.pca import CovarianceAccumulator, PcaBasis
from echo_data.teacher.preprocess import pixel_values, shift


def feature_width(teacher: Teacher, config: TeacherConfig) -> int:
    """F = layers x hidden size: the width the PCA basis maps from."""
    return len(config.layers) * teacher.hidden_size


def grid_size(teacher: Teacher, config: TeacherConfig) -> int:
    """Tokens per side of the feature grid (16 for 256 px and patch 16)."""
    return config.image_size // teacher.patch_size


def check_config(teacher: Teacher, config: TeacherConfig) -> None:
    """Refuse a config the model cannot run: missing layers, image size off the patch grid, PCA wider than F."""
    teacher.check_layers(config.layers)
    if config.image_size % teacher.patch_size:
        raise TeacherError("--image-size", f"--image-size {config.image_size} is not a multiple of the model's "
                                           f"patch size {teacher.patch_size}")
    width = feature_width(teacher, config)
    if config.pca_dim > width:
        raise TeacherError("--pca-dim", f"--pca-dim {config.pca_dim} exceeds the {width} features of layers "
                                        f"{','.join(map(str, config.layers))} ({teacher.hidden_size} each); "
                                        f"use at most {width} or add layers")


@torch.inference_mode()
def layer_tokens(teacher: Teacher, config: TeacherConfig, images: np.ndarray,
                 shifts: tuple[tuple[int, int], ...] = ((0, 0),)) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (len(shifts), B, T, F) float32 concatenated normed patch tokens, on the device.
    All shifts of the batch go through the model in one forward pass."""
    px = pixel_values(images, config.image_size, teacher.normalization, teacher.device)
    batch = torch.cat([shift(px, dy, dx) for dy, dx in shifts])
    tokens = patch_tokens(teacher.model, batch, config.layers, teacher.num_prefix_tokens)
    return tokens.view(len(shifts), len(images), *tokens.shape[1:])


def token_layer_norm(x: torch.Tensor, eps: float) -> torch.Tensor:
    """Per-token LayerNorm over the last axis, without affine parameters."""
    return F.layer_norm(x, (x.shape[-1],), eps=eps)


class FeatureExtractor:
    """Frames -> (B, T, pca_dim) teacher features with a fixed model, config and basis."""

    def __init__(self, teacher: Teacher, config: TeacherConfig, basis: PcaBasis):
        check_config(teacher, config)
        width = feature_width(teacher, config)
        if basis.in_features != width or basis.out_features != config.pca_dim:
            raise TeacherError("--pca", f"the PCA basis maps {basis.in_features} -> {basis.out_features} features, "
                                        f"this model and config need {width} -> {config.pca_dim}")
        self.teacher, self.config, self.basis = teacher, config, basis

    @torch.inference_mode()
    def shifted(self, images: np.ndarray) -> torch.Tensor:
        """(B, H, W, 3) uint8 -> (S, B, T, pca_dim) float32: the LayerNormed features of each shifted run."""
        tokens = layer_tokens(self.teacher, self.config, images, self.config.shifts)
        return token_layer_norm(self.basis.project(tokens), self.config.layer_norm_eps)

    def __call__(self, images: np.ndarray) -> np.ndarray:
        """(B, H, W, 3) uint8 -> (B, T, pca_dim) float32, T = grid^2 tokens in row-major (y, x) order."""
        return self.shifted(images).mean(0).cpu().numpy()


def fit_basis(teacher: Teacher, config: TeacherConfig, frame_batches: Iterable[np.ndarray]) -> PcaBasis:
    """Fit the PCA basis on unshifted frames: from each frame, `pca_tokens_per_frame` tokens drawn without
    replacement (seeded by `pca_seed`). frame_batches: (B, H, W, 3) uint8 arrays."""
    check_config(teacher, config)
    rng = np.random.default_rng(config.pca_seed)
    acc = CovarianceAccumulator(feature_width(teacher, config), teacher.device)
    for images in frame_batches:
        tokens = layer_tokens(teacher, config, images)[0]
        b, t, _ = tokens.shape
        n = min(config.pca_tokens_per_frame, t)
        picks = np.stack([rng.choice(t, n, replace=False) for _ in range(b)])
        index = torch.from_numpy(picks).to(tokens.device)
        acc.add(torch.gather(tokens, 1, index[..., None].expand(-1, -1, tokens.shape[-1])).reshape(b * n, -1))
    return acc.basis(config.pca_dim)
