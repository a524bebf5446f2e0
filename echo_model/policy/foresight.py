"""Event foresight (outlook, paper Sec. IV-D): learnable queries that regress the future event latent.

    F_t        = Q + P + tau_type                     (N_f, width) learnable queries, position and type embeddings
    f_t        = AvgPool_2x2(f_frozen(V_future))      (B, N_f = 16, D) the frozen encoder's 8x8 tokens pooled to 4x4
    L_foresight = mean over valid samples of || Readout(F_t out) - sg(f_t) ||^2 / (N_f D)

V_future is the event volume of the window the predicted action spans (keystep k -> k+1, or the H RGB intervals
of a chunk); samples without one (the end of an episode) are masked out of the loss.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def pool_targets(tokens: torch.Tensor, grid: int, target_grid: int) -> torch.Tensor:
    """Average-pool row-major event tokens (B, grid^2, D) to (B, target_grid^2, D), row-major."""
    b, n, d = tokens.shape
    if n != grid * grid or grid % target_grid:
        raise ValueError(f"cannot pool {n} tokens on a {grid}x{grid} grid to {target_grid}x{target_grid}")
    x = tokens.transpose(1, 2).reshape(b, d, grid, grid)
    return F.avg_pool2d(x, grid // target_grid).flatten(2).transpose(1, 2)


class ForesightQueries(nn.Module):
    """N_f learnable tokens F_t = Q + P + tau_type, the same for every sample. forward(batch) -> (B, N_f, width)."""

    def __init__(self, queries: int, width: int):
        super().__init__()
        self.query = nn.Parameter(torch.randn(queries, width) * 0.02)  # Q
        self.pos = nn.Parameter(torch.randn(queries, width) * 0.02)  # P
        self.type_embedding = nn.Parameter(torch.zeros(width))  # tau_type: sets the block apart from other tokens

    def forward(self, batch: int) -> torch.Tensor:
        return (self.query + self.pos + self.type_embedding).expand(batch, -1, -1)


class ForesightReadout(nn.Module):
    """The readout shared by all queries: (B, N_f, width) transformer outputs -> (B, N_f, D) predicted latents."""

    def __init__(self, width: int, event_dim: int):
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, event_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def foresight_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Masked MSE with stop-gradient on the target: pred, target (B, N_f, D), valid (B,) bool. 0 if none valid."""
    per_sample = (pred.float() - target.detach().float()).pow(2).mean(dim=(1, 2))
    weights = valid.to(per_sample.dtype)
    return (per_sample * weights).sum() / weights.sum().clamp(min=1.0)
