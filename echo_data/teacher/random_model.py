"""Randomly initialised DINOv3 ViTs saved like a real checkpoint, for tests and benchmarks without the weights.

`--weights` accepts the saved directory like any other: the real loading path runs, offline.
"""
from __future__ import annotations

from pathlib import Path

import torch
from transformers import DINOv3ViTConfig, DINOv3ViTModel

# 4 layers x 96 = 384 concatenated features, so a 256-dim PCA really projects.
TINY = dict(hidden_size=96, intermediate_size=192, num_hidden_layers=4, num_attention_heads=2)
# DINOv3 ViT-L/16 shapes (facebook/dinov3-vitl16-pretrain-lvd1689m).
VITL16 = dict(hidden_size=1024, intermediate_size=4096, num_hidden_layers=24, num_attention_heads=16)


def save_random_dinov3(path: Path | str, shape: dict = TINY, seed: int = 0) -> Path:
    """Write a random DINOv3ViTModel (patch 16, 4 register tokens, 256 px) with `save_pretrained`; same seed,
    same weights. Returns path."""
    config = DINOv3ViTConfig(patch_size=16, image_size=256, num_register_tokens=4, **shape)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = DINOv3ViTModel(config)
    model.save_pretrained(str(path))
    return Path(path)
