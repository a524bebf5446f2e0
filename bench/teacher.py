"""Teacher feature speed: frames/s of the full feature pipeline against the bare DINOv3 forward, same run.

    python bench/teacher.py [--tiny-frames 64] [--vitl-frames N] [--batch 8] [--repeats 3]

A frame costs one forward pass over its 4 shifted 256x256 copies. "ours" goes from (B, 64, 64, 3) uint8 frames
to (B, 256, 256) float32 features: resize + normalize + shift, the forward with hidden states, final norm of each
layer, PCA, LayerNorm, the mean over shifts, copy to host. The baseline is `model(pixel_values)` alone on the same
already-shifted pixels: the floor any implementation pays. ratio = ours / baseline frames/s; target >= 0.8 for
ViT-L/16, the paper's teacher. The tiny model has no target: its forward is so small that the PCA projection alone
(384 -> 256 per token) is a fifth of it.
Models: the tiny test model and a random one with DINOv3 ViT-L/16 shapes (hidden 1024, 24 layers, 16 heads,
MLP 4096, 4 registers), on CPU and, when there is one, on a CUDA GPU. ViT-L on CPU is slow: by default it runs
2 frames in one batch (8 images in the forward pass).
"""
from __future__ import annotations

import argparse
import time
from functools import partial

import numpy as np
import torch
from transformers import DINOv3ViTConfig, DINOv3ViTModel

from echo_data.teacher import FeatureExtractor, PcaBasis, Teacher, TeacherConfig
from echo_data.teacher.model import DEFAULTS_SOURCE, DINOV3_MEAN, DINOV3_STD, Normalization
from echo_data.teacher.preprocess import pixel_values, shift
from echo_data.teacher.random_model import TINY, VITL16

TARGET = 0.8


def random_teacher(shape: dict, device: torch.device) -> Teacher:
    config = DINOv3ViTConfig(patch_size=16, image_size=256, num_register_tokens=4, **shape)
    torch.manual_seed(0)
    model = DINOv3ViTModel(config).eval().requires_grad_(False).to(device)
    return Teacher(model, "random", Normalization(DINOV3_MEAN, DINOV3_STD, 1 / 255, DEFAULTS_SOURCE), device)


def random_basis(features: int, dim: int) -> PcaBasis:
    q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(features, dim)))
    return PcaBasis(np.zeros(features, np.float32), q.T.astype(np.float32), np.ones(dim, np.float32))


def timed(fn, device: torch.device) -> float:
    if device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    fn()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return time.perf_counter() - start


def bench_model(label: str, shape: dict, device: torch.device, frames: int, batch: int, repeats: int,
                target: float | None) -> bool:
    teacher = random_teacher(shape, device)
    layers = (1, 2, 3, 4) if shape["num_hidden_layers"] == 4 else (6, 12, 18, 24)
    config = TeacherConfig(layers=layers)
    extractor = FeatureExtractor(teacher, config, random_basis(len(layers) * shape["hidden_size"], config.pca_dim))
    images = np.random.default_rng(1).integers(0, 256, (frames, 64, 64, 3), dtype=np.uint8)
    batches = [images[i:i + batch] for i in range(0, frames, batch)]
    with torch.inference_mode():
        shifted = [torch.cat([shift(pixel_values(b, 256, teacher.normalization, device), dy, dx)
                              for dy, dx in config.shifts]) for b in batches]

    extractor(images[:1])  # warm-up: kernels, allocator
    # Each batch is timed for both sides back to back and the best of the repeats kept per batch, so a load burst
    # from other processes hits one sample of one side, not a whole pass.
    ours_s, base_s = [float("inf")] * len(batches), [float("inf")] * len(batches)
    with torch.inference_mode():
        for _ in range(repeats):
            for i, (b, px) in enumerate(zip(batches, shifted)):
                ours_s[i] = min(ours_s[i], timed(partial(extractor, b), device))
                base_s[i] = min(base_s[i], timed(partial(teacher.model, pixel_values=px), device))
    best_ours, best_base = sum(ours_s), sum(base_s)
    ratio = best_base / best_ours
    verdict = "no target" if target is None else f"{'ok' if ratio >= target else 'below'} target {target}"
    images_per_pass = batch * len(config.shifts)
    print(f"{label:<34}{device.type:>5}  batch {batch:>2} ({images_per_pass:>2} images)  {frames:>3} frames: "
          f"ours {frames / best_ours:8.2f} frames/s, baseline {frames / best_base:8.2f} frames/s, ratio {ratio:.2f} "
          f"({verdict})")
    return target is None or ratio >= target


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiny-frames", type=int, default=64)
    ap.add_argument("--vitl-frames", type=int, default=None, help="default: 2 on CPU, 64 on GPU")
    ap.add_argument("--batch", type=int, default=8, help="frames per forward pass (default 8; ViT-L on CPU: 2)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} CPU threads; features (B, 256, 256) from 64x64 frames")
    devices = [torch.device("cpu")]
    if torch.cuda.is_available():
        devices.append(torch.device("cuda"))
    ok = True
    for device in devices:
        gpu = device.type == "cuda"
        ok &= bench_model("tiny (hidden 96, 4 layers)", TINY, device, args.tiny_frames, args.batch, args.repeats,
                          None)
        vitl_frames = args.vitl_frames or (64 if gpu else 2)
        vitl_batch = args.batch if gpu else min(args.batch, 2)
        ok &= bench_model("ViT-L/16 shapes, random weights", VITL16, device, vitl_frames, vitl_batch,
                          args.repeats if gpu else 2, TARGET)
    if len(devices) == 1:
        print(f"GPU: skipped, no CUDA device visible to torch {torch.__version__}")
    print("ViT-L/16 meets the target" if ok else "ViT-L/16 is below the target")


if __name__ == "__main__":
    main()
