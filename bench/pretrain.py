"""Pretraining throughput: the sample loader (0 and 2 workers) next to training steps of the tiny and paper presets.

    python bench/pretrain.py [--batch-size 8] [--size 128] [--tiny-steps 20] [--paper-steps 2]

Builds a synthetic dataset at the simulator's event resolution (128x128 by default) with stand-in teacher
features, then times, in one process:
  - loader samples/s: PretrainSamples through a DataLoader (events read by binary search, voxelized on the fly,
    jittered positive view, reversal), with 0 workers (the baseline) and with 2 workers;
  - training samples/s: forward + backward + AdamW step of EchoPretrainModel on batches already in memory.
The ratio loader / training says which one bounds a CPU run (> 1: the model is the bottleneck). Torch runs
with the threads `echo-train pretrain` would give it next to 2 workers (oversubscribed cores stall it).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, default_collate

from echo_data.store import Dataset
from echo_data.store.stages import begin_stage, write_shard_array
from echo_data.store.synthetic import synthetic_dataset
from echo_model.recipes import recipe
from echo_model.training.config import TrainConfig
from echo_data.loader import split_episodes
from echo_model.pretrain.samples import PretrainSamples
from echo_model.training.loop import StreamBatches
from echo_model.training.loop import batch_to_device
from echo_model.pretrain.model import EchoPretrainModel
from echo_model.training.device import cpu_threads, distributed_from_env


def build_dataset(root: Path, episodes: int, size: int) -> Path:
    synthetic_dataset(root, num_episodes=episodes, height=size, width=size, num_frames=60, num_keysteps=8)
    record = begin_stage(root, "teacher", {"stand_in": "random"}, {"teacher/features": "keysteps"})
    rng = np.random.default_rng(0)
    for shard in Dataset(root).shards:
        k = shard.keysteps.num_rows
        write_shard_array(shard.path, "teacher/features", rng.normal(size=(k, 256, 256)).astype(np.float16), 16, record)
    return root


def loader_rate(samples: PretrainSamples, batch_size: int, batches: int, workers: int) -> float:
    """Samples/s through a DataLoader, the first batch (worker start-up) excluded."""
    loader = iter(DataLoader(samples, batch_sampler=StreamBatches(batch_size, 0, batches + 1), num_workers=workers))
    next(loader)
    start = time.perf_counter()
    for _ in loader:
        pass
    return batches * batch_size / (time.perf_counter() - start)


def train_rate(preset: str, batch: dict[str, torch.Tensor], steps: int) -> tuple[float, int]:
    """(training samples/s, parameters) of one preset on an in-memory batch, one warm-up step excluded."""
    torch.manual_seed(0)
    model = EchoPretrainModel(recipe("pretrain", preset).model)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)

    def step():
        loss, _ = model.compute_loss(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    elapsed = time.perf_counter() - start
    return steps * batch["u_t"].shape[0] / elapsed, sum(p.numel() for p in model.parameters())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--size", type=int, default=128, help="event sensor height = width, pixels")
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--loader-batches", type=int, default=20)
    parser.add_argument("--tiny-steps", type=int, default=20)
    parser.add_argument("--paper-steps", type=int, default=2)
    parser.add_argument("--threads", type=int, default=0,
                        help="torch threads (0: what echo-train pretrain uses next to 2 loader workers)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads or cpu_threads(TrainConfig(workers=2), distributed_from_env()))

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        root = build_dataset(Path(tmp) / "ds", args.episodes, args.size)
        train, _ = split_episodes([root], 0.0)
        samples = PretrainSamples(train, seed=0)
        print(f"dataset: {args.episodes} synthetic episodes, {len(samples)} keystep pairs, "
              f"events {args.size}x{args.size} "
              f"({time.perf_counter() - t:.1f} s to build); {os.cpu_count()} CPU cores, torch {torch.__version__}, "
              f"{torch.get_num_threads()} threads")
        b = args.batch_size
        base = loader_rate(samples, b, args.loader_batches, 0)
        two = loader_rate(samples, b, args.loader_batches, 2)
        print(f"loader, 0 workers (baseline): {base:8.1f} samples/s")
        print(f"loader, 2 workers:            {two:8.1f} samples/s   ({two / base:.2f}x the baseline)")
        batch = batch_to_device(default_collate([samples[p] for p in range(b)]), torch.device("cpu"))
        for preset, steps in (("tiny", args.tiny_steps), ("paper", args.paper_steps)):
            rate, params = train_rate(preset, batch, steps)
            bound = "training" if two > rate else "loader"
            print(f"train {preset:5s} ({params / 1e6:6.2f}M params, batch {b}): {rate:8.2f} samples/s = "
                  f"{rate / b:7.3f} steps/s;  loader(2 workers) / train = {two / rate:7.2f}x -> {bound}-bound")


if __name__ == "__main__":
    main()
