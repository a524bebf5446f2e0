"""Encoder pretraining (paper Sec. IV-B, Eqs. 7-14): warp head, synthesis branch, gate and the loss terms.

Shapes: B batch, T = 16*16 = 256 teacher tokens (row-major) of width C = 256, N = 8*8 = 64 event tokens of
width D. Teacher features are the cached DINOv3 features u (B, T, C); event volumes V (B, 6, H_e, W_e).

    E       = f_theta(V)                                      (B, N, D)
    E_grid  = nearest replication of E onto the 16x16 grid    (B, T, D), each event token covers 2x2
    W       = Warp(u_t, g_w(E_grid))                          backward warp, bilinear (grid_sample)
    Q       = g_s(E_grid, u_t)                                attention over u_t, E injected at every block
    alpha   = softmax(gate([u_t, W, Q]))[0]                   (B, T, 1)
    u_hat   = alpha * W + (1 - alpha) * Q
    L_pre   = L_rec + L_rec^rev + lambda_var L_var + lambda_MDC L_MDC
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from echo_model.encoder.model import Block, EventEncoder, adamw_groups
from echo_model.pretrain.config import HeadsConfig, PretrainConfig

# Added to the batch variance before the square root: keeps d std / d var finite for collapsed channels.
VAR_EPS = 1e-4


# ----------------------------------------------------------------------------------------------- grids


def to_teacher_grid(tokens: torch.Tensor, grid: int, teacher_grid: int) -> torch.Tensor:
    """Nearest replication of (B, grid*grid, D) row-major tokens onto (B, teacher_grid**2, D)."""
    b, n, d = tokens.shape
    r = teacher_grid // grid
    x = tokens.view(b, grid, grid, d).repeat_interleave(r, dim=1).repeat_interleave(r, dim=2)
    return x.reshape(b, teacher_grid * teacher_grid, d)


def backward_warp(features: torch.Tensor, displacement: torch.Tensor, grid: int) -> torch.Tensor:
    """W_i = u(p_i + delta_i), bilinear, border padding.

    features (B, T, C) on a row-major grid x grid; displacement (B, T, 2) as (dx, dy) in grid cells.
    Returns (B, T, C). A displacement of (1, 0) reads each token's right-hand neighbour.
    """
    b, t, c = features.shape
    u = features.transpose(1, 2).reshape(b, c, grid, grid)
    centers = (torch.arange(grid, dtype=features.dtype, device=features.device) * 2 + 1) / grid - 1
    yy, xx = torch.meshgrid(centers, centers, indexing="ij")
    base = torch.stack([xx, yy], dim=-1).view(1, t, 2)  # grid_sample wants (x, y) in [-1, 1]
    sample_at = (base + displacement * (2.0 / grid)).view(b, grid, grid, 2)
    warped = F.grid_sample(u, sample_at, mode="bilinear", padding_mode="border", align_corners=False)
    return warped.flatten(2).transpose(1, 2)


# ----------------------------------------------------------------------------------------------- heads


class WarpHead(nn.Module):
    """g_w: per-token 2-D displacement (B, T, D) -> (B, T, 2) in teacher-grid cells, |delta| < max_displacement.

    The output layer starts at zero, so an untrained head warps by zero and W = u_t (the copy baseline).
    """

    def __init__(self, event_dim: int, config: HeadsConfig):
        super().__init__()
        self.max_displacement = config.max_displacement
        self.net = nn.Sequential(nn.LayerNorm(event_dim), nn.Linear(event_dim, config.warp_hidden), nn.GELU(),
                                 nn.Linear(config.warp_hidden, 2))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(self, events: torch.Tensor) -> torch.Tensor:
        return self.max_displacement * torch.tanh(self.net(events) / self.max_displacement)


class SynthesisBranch(nn.Module):
    """g_s(E, u_t): self-attention over the u_t tokens with event features added before every block.

    events (B, T, D), teacher (B, T, C) -> Q (B, T, C).
    """

    def __init__(self, event_dim: int, teacher_dim: int, num_tokens: int, config: HeadsConfig):
        super().__init__()
        width = config.synth_dim
        self.embed = nn.Linear(teacher_dim, width)
        self.pos = nn.Parameter(torch.randn(1, num_tokens, width) * 0.02)
        self.inject = nn.ModuleList(nn.Linear(event_dim, width) for _ in range(config.synth_depth))
        self.blocks = nn.ModuleList(Block(width, config.synth_heads, 4.0) for _ in range(config.synth_depth))
        self.ln = nn.LayerNorm(width)
        self.out = nn.Linear(width, teacher_dim)

    def forward(self, events: torch.Tensor, teacher: torch.Tensor) -> torch.Tensor:
        x = self.embed(teacher) + self.pos
        for inject, block in zip(self.inject, self.blocks):
            x = block(x + inject(events))
        return self.out(self.ln(x))


class Gate(nn.Module):
    """[u_t, W, Q] (B, T, 3C) -> alpha (B, T, 1), the warp branch's share of a two-way softmax per token."""

    def __init__(self, teacher_dim: int, config: HeadsConfig):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(3 * teacher_dim, config.gate_hidden), nn.GELU(),
                                 nn.Linear(config.gate_hidden, 2))

    def forward(self, teacher: torch.Tensor, warped: torch.Tensor, synthesized: torch.Tensor) -> torch.Tensor:
        logits = self.net(torch.cat([teacher, warped, synthesized], dim=-1))
        return logits.softmax(dim=-1)[..., :1]


# ----------------------------------------------------------------------------------------------- losses


def motion_weights(u_from: torch.Tensor, u_to: torch.Tensor, eps: float) -> torch.Tensor:
    """Detached w_i = d_i / mean_j d_j with d_i = ||u_to_i - u_from_i||_2. (B, T, C) x2 -> (B, T)."""
    with torch.no_grad():
        d = torch.linalg.vector_norm(u_to.float() - u_from.float(), dim=-1)
        return d / (d.mean(dim=-1, keepdim=True) + eps)


def reconstruction_loss(pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor, beta: float) -> torch.Tensor:
    """Eq. 11: mean over tokens i of w_i SmoothL1_beta(pred_i, target_i), SmoothL1 averaged over channels.

    pred, target (B, T, C); weights (B, T). Returns the batch mean, a scalar.
    """
    per_token = F.smooth_l1_loss(pred.float(), target.float(), beta=beta, reduction="none").mean(dim=-1)
    return (weights * per_token).mean()


def variance_loss(tokens: torch.Tensor, tau: float) -> torch.Tensor:
    """Eq. 13: (1 / ND) sum_{i,c} [tau - std_b(E_{b,i,c})]_+ on (B, N, D) encoder outputs, B >= 2."""
    std = torch.sqrt(tokens.float().var(dim=0) + VAR_EPS)
    return F.relu(tau - std).mean()


def active_token_mask(u_from: torch.Tensor, u_to: torch.Tensor, teacher_grid: int, grid: int,
                      top_fraction: float) -> torch.Tensor:
    """The set M: per sample, the ceil(top_fraction * N) event tokens of largest teacher change.

    The change ||u_to - u_from|| (B, T) is max-pooled from the teacher grid onto the event grid. Returns
    (B, N) bool, row-major like the encoder's tokens.
    """
    b = u_from.shape[0]
    with torch.no_grad():
        change = torch.linalg.vector_norm(u_to.float() - u_from.float(), dim=-1).view(b, 1, teacher_grid, teacher_grid)
        pooled = F.max_pool2d(change, teacher_grid // grid).view(b, grid * grid)
        k = max(1, math.ceil(top_fraction * grid * grid))
        mask = torch.zeros_like(pooled, dtype=torch.bool)
        mask.scatter_(1, pooled.topk(k, dim=1).indices, True)
    return mask


def direction_cosines(anc: torch.Tensor, pos: torch.Tensor, rev: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """cos(z_anc, z_pos) and cos(z_anc, z_rev) per token, z = E / ||E||. (B, N, D) x3 -> (B, N) x2."""
    z_anc, z_pos, z_rev = (F.normalize(e.float(), dim=-1) for e in (anc, pos, rev))
    return (z_anc * z_pos).sum(-1), (z_anc * z_rev).sum(-1)


def mdc_loss(anc: torch.Tensor, pos: torch.Tensor, rev: torch.Tensor, mask: torch.Tensor,
             margin: float) -> torch.Tensor:
    """Eq. 12: mean over i in M of [cos(z_anc_i, z_rev_i) - cos(z_anc_i, z_pos_i) + m]_+. mask (B, N) bool."""
    cos_pos, cos_rev = direction_cosines(anc, pos, rev)
    return F.relu(cos_rev - cos_pos + margin)[mask].mean()


# ----------------------------------------------------------------------------------------------- model


@dataclass
class Prediction:
    """One branch's output for a batch: u_hat, W, Q (B, T, C) and alpha (B, T, 1); Q and alpha are None
    for the warp-only model."""

    u_hat: torch.Tensor
    warped: torch.Tensor
    synthesized: torch.Tensor | None
    alpha: torch.Tensor | None


class EchoPretrainModel(nn.Module):
    """The event encoder with its pretraining heads. `compute_loss(batch)` (also `forward`, so DDP sees it)
    returns (L_pre, terms) where terms holds each loss term detached.

    batch: u_t, u_next (B, T, C) float teacher features of keystep k and k + delta; v_anc, v_pos, v_rev
    (B, 6, H_e, W_e) float event volumes (anchor, duration-jittered positive, reversed anchor).
    """

    def __init__(self, config: PretrainConfig):
        super().__init__()
        self.config = config
        d, c, t = config.encoder.dim, config.teacher_dim, config.teacher_grid ** 2
        self.encoder = EventEncoder(config.encoder)
        self.warp = WarpHead(d, config.heads)
        if config.variant == "warp+synthesis":
            self.synthesis = SynthesisBranch(d, c, t, config.heads)
            self.gate = Gate(c, config.heads)

    def optimizer_groups(self, weight_decay: float) -> list[dict]:
        """AdamW groups (adamw_groups): the encoder's and the synthesis branch's position tables are not decayed."""
        tables = [self.encoder.pos] + ([self.synthesis.pos] if self.config.variant == "warp+synthesis" else [])
        return adamw_groups(self, weight_decay, tables)

    def predict(self, tokens: torch.Tensor, u_from: torch.Tensor) -> Prediction:
        """u_hat of the other frame from event tokens (B, N, D) and the current teacher features (B, T, C)."""
        cfg = self.config
        events = to_teacher_grid(tokens, cfg.encoder.grid, cfg.teacher_grid)
        warped = backward_warp(u_from, self.warp(events), cfg.teacher_grid)
        if cfg.variant == "warp":
            return Prediction(warped, warped, None, None)
        synthesized = self.synthesis(events, u_from)
        alpha = self.gate(u_from, warped, synthesized)
        return Prediction(alpha * warped + (1 - alpha) * synthesized, warped, synthesized, alpha)

    def encode_views(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """E_anc, E_pos, E_rev (B, N, D), the three views in one encoder pass."""
        b = batch["v_anc"].shape[0]
        tokens = self.encoder(torch.cat([batch["v_anc"], batch["v_pos"], batch["v_rev"]]))
        return tokens[:b], tokens[b:2 * b], tokens[2 * b:]

    def loss_terms(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The four terms of L_pre, each still attached to the graph: rec, rec_rev, var, mdc."""
        cfg, lc = self.config, self.config.loss
        u_t, u_next = batch["u_t"], batch["u_next"]
        e_anc, e_pos, e_rev = self.encode_views(batch)
        weights = motion_weights(u_t, u_next, lc.motion_eps)  # symmetric in the two frames: shared by both branches
        mask = active_token_mask(u_t, u_next, cfg.teacher_grid, cfg.encoder.grid, lc.mdc_top_fraction)
        return {
            "rec": reconstruction_loss(self.predict(e_anc, u_t).u_hat, u_next, weights, lc.smooth_l1_beta),
            "rec_rev": reconstruction_loss(self.predict(e_rev, u_next).u_hat, u_t, weights, lc.smooth_l1_beta),
            "var": variance_loss(e_anc, lc.var_tau),
            "mdc": mdc_loss(e_anc, e_pos, e_rev, mask, lc.mdc_margin),
        }

    def compute_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """(L_pre, terms): Eq. 14, and every term detached (plus "loss") for logging."""
        lc = self.config.loss
        terms = self.loss_terms(batch)
        loss = terms["rec"] + terms["rec_rev"] + lc.lambda_var * terms["var"] + lc.lambda_mdc * terms["mdc"]
        return loss, {"loss": loss.detach(), **{k: v.detach() for k, v in terms.items()}}

    forward = compute_loss
