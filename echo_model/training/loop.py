"""The optimisation loop both trainers run: AdamW with linear warmup, a stream of batches, DDP, bf16 autocast on
GPUs, gradient clipping, metric lines and checkpoints, a progress bar with the time left."""
from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader
from tqdm import tqdm

from echo_model.training.config import TrainConfig
from echo_model.training.device import Distributed, mean_over_ranks
from echo_model.training.metrics import MetricsLog


class StreamBatches:
    """Batch sampler of stream positions for steps [start_step, stop_step) of one rank.

    Step s covers the global positions [s * B * world, (s + 1) * B * world); rank r takes its r-th block of B.
    """

    def __init__(self, batch_size: int, start_step: int, stop_step: int, rank: int = 0, world_size: int = 1):
        self.batch_size, self.start, self.stop = batch_size, start_step, stop_step
        self.rank, self.world = rank, world_size

    def __len__(self) -> int:
        return max(0, self.stop - self.start)

    def __iter__(self):
        b = self.batch_size
        for step in range(self.start, self.stop):
            first = (step * self.world + self.rank) * b
            yield list(range(first, first + b))


def learning_rate(step: int, config: TrainConfig) -> float:
    """Linear warmup to `lr` over `warmup_steps`, then constant (so a run can be extended on resume)."""
    return config.lr * min(1.0, (step + 1) / max(1, config.warmup_steps))


def adamw(model: torch.nn.Module, config: TrainConfig) -> torch.optim.AdamW:
    """AdamW at `config.lr` over the groups the model gives (`model.optimizer_groups(weight_decay)`: the model
    decides which of its parameters decay)."""
    return torch.optim.AdamW(model.optimizer_groups(config.weight_decay), lr=config.lr)


def batch_to_device(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    """Float tensors to float32 on `device` (teacher features arrive as stored, float16)."""
    return {k: (v.to(device, torch.float32, non_blocking=True) if v.is_floating_point() else v.to(device))
            for k, v in batch.items()}


def format_loss(value: float | None) -> str:
    return "n/a" if value is None or math.isnan(value) else f"{value:.4f}"


def run_steps(model: torch.nn.Module, optimizer: torch.optim.Optimizer, samples, clip_params, train_config: TrainConfig,
              info: Distributed, torch_device: torch.device, start: int, out: Path, desc: str, progress: bool,
              started: float, forward: Callable, save: Callable[[int], None],
              before_step: Callable[[int], None] | None = None) -> tuple[int, float | None, float]:
    """Steps start..train_config.steps over the sample stream.

    forward(ddp_model, batch, step) -> (loss, terms with "loss"); save(step) writes a checkpoint (main rank only);
    before_step(step) runs before each forward (e.g. to reseed noise). Returns (step, first loss, last loss).
    """
    per_rank = train_config.batch_size // info.world_size
    ddp = DistributedDataParallel(model) if info.world_size > 1 else model
    loader = DataLoader(samples, batch_sampler=StreamBatches(per_rank, start, train_config.steps, info.rank,
                                                             info.world_size),
                        num_workers=train_config.workers, pin_memory=torch_device.type == "cuda")
    amp = torch.autocast("cuda", dtype=torch.bfloat16) if torch_device.type == "cuda" else contextlib.nullcontext()
    bar = tqdm(total=train_config.steps, initial=start, desc=desc, unit="step", disable=not (progress and info.main))
    metrics = MetricsLog(out) if info.main else None
    clip_params = list(clip_params)
    step, loss_value, first_loss, tick = start, math.nan, None, time.perf_counter()
    try:
        model.train()
        for batch in loader:
            lr = learning_rate(step, train_config)
            for group in optimizer.param_groups:
                group["lr"] = lr
            batch = batch_to_device(batch, torch_device)
            if before_step is not None:
                before_step(step)
            with amp:
                loss, terms = forward(ddp, batch, step)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(clip_params, train_config.grad_clip)
            optimizer.step()
            step += 1
            if info.world_size > 1:
                terms = mean_over_ranks(terms)
            loss_value = float(terms["loss"])
            first_loss = loss_value if first_loss is None else first_loss
            if not math.isfinite(loss_value):
                raise FloatingPointError(f"loss became {loss_value} at step {step}; lower --lr")
            now = time.perf_counter()
            if metrics is not None and step % train_config.log_every == 0:
                metrics.write({"step": step, **{k: float(v) for k, v in terms.items()}, "lr": lr,
                               "samples_per_s": train_config.batch_size / max(now - tick, 1e-9),
                               "time_s": now - started})
            tick = now
            bar.update(1)
            bar.set_postfix(loss=f"{loss_value:.4f}")
            if info.main and (step % train_config.checkpoint_every == 0 or step == train_config.steps):
                save(step)
    finally:
        bar.close()
        if metrics is not None:
            metrics.close()
    return step, first_loss, loss_value
