"""Where a run executes: this process's rank under torchrun, its device, CPU threads, the DDP process group."""
from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from echo_model.training.config import TrainConfig


@dataclass(frozen=True)
class Distributed:
    rank: int
    world_size: int
    local_rank: int

    @property
    def main(self) -> bool:
        return self.rank == 0


def distributed_from_env() -> Distributed:
    """Rank and world size as torchrun sets them; a plain process is rank 0 of 1."""
    env = os.environ
    return Distributed(int(env.get("RANK", 0)), int(env.get("WORLD_SIZE", 1)), int(env.get("LOCAL_RANK", 0)))


def resolve_device(device: str, dist_info: Distributed) -> torch.device:
    """'auto' -> cuda (this rank's GPU) when available, else cpu; 'cpu', 'cuda', 'cuda:N' as given."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ValueError(f"--device {device}: CUDA is not available to this torch ({torch.__version__}); "
                             f"use --device cpu")
        if device == "cuda":
            device = f"cuda:{dist_info.local_rank}"
    elif device != "cpu":
        raise ValueError(f"unknown --device {device!r}; use auto, cpu, cuda or cuda:N")
    return torch.device(device)


def cpu_threads(config: TrainConfig, dist_info: Distributed) -> int:
    """Intra-op threads of one training process on CPU. Oversubscribed cores stall torch's thread pool, so the
    default leaves a core to each loader worker."""
    if config.threads:
        return config.threads
    return max(1, (os.cpu_count() or 1) // dist_info.world_size - config.workers)


@contextlib.contextmanager
def process_group(info: Distributed, device: torch.device):
    """The DDP process group for the run (nccl on GPUs, gloo on CPU) when torchrun started several ranks and nobody
    set one up yet; nothing in a single process."""
    owns_group = info.world_size > 1 and not dist.is_initialized()
    if owns_group:
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    try:
        yield
    finally:
        if owns_group:
            dist.destroy_process_group()


def barrier(info: Distributed) -> None:
    """Wait for every DDP rank (nothing to wait for in a single process)."""
    if info.world_size > 1:
        dist.barrier()


def mean_over_ranks(terms: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The loss terms averaged over ranks (for logging; the gradients are already averaged by DDP)."""
    values = torch.stack([v.float() for v in terms.values()])
    dist.all_reduce(values)
    return dict(zip(terms, values / dist.get_world_size()))
