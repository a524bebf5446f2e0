"""The ECHO event encoder f_theta (paper Sec. III-B, IV-B, V-A): a convolution-attention network

    V_t (B, 6, H_e, W_e) signed voxel volume  ->  E_t (B, N=64, D) event latent tokens on an 8x8 grid, row-major.

Read top to bottom: conv stem (ConvStage x len(stem_channels), each halving the resolution), a 1x1 projection
to width D, adaptive average pooling to the 8x8 token grid, learned position embeddings, `depth` pre-norm
attention blocks, final LayerNorm. The `paper` recipe has about 60M parameters at D=1024.

Resolution: H_e and W_e must be divisible by the stem stride (8 for three stages) and give at least an 8x8
map after the stem; sim volumes (128x128) give 16x16 which pooling averages 2x2 to 8x8, synthetic ones
(64x64) give 8x8 directly. Pooling rather than a resolution-specific stride keeps one set of weights for both.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from echo_model.encoder.config import EncoderConfig


class ConvStage(nn.Module):
    """Stride-2 3x3 conv, then one pre-activation residual block. (B, C_in, H, W) -> (B, C_out, H/2, W/2)."""

    def __init__(self, c_in: int, c_out: int, groups: int):
        super().__init__()
        self.down = nn.Conv2d(c_in, c_out, 3, stride=2, padding=1)
        self.norm1 = nn.GroupNorm(min(groups, c_out), c_out)
        self.conv1 = nn.Conv2d(c_out, c_out, 3, padding=1)
        self.norm2 = nn.GroupNorm(min(groups, c_out), c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.down(x)
        h = self.conv1(F.gelu(self.norm1(x)))
        return x + self.conv2(F.gelu(self.norm2(h)))


class SelfAttention(nn.Module):
    """Bidirectional multi-head self-attention over tokens. (B, T, D) -> (B, T, D)."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        assert dim % heads == 0, f"width {dim} is not divisible by {heads} heads"
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, d = x.shape
        q, k, v = self.qkv(x).view(b, t, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v)  # (B, heads, T, D/heads)
        return self.proj(y.transpose(1, 2).reshape(b, t, d))


class MLP(nn.Module):
    def __init__(self, dim: int, ratio: float):
        super().__init__()
        hidden = int(dim * ratio)
        self.fc = nn.Linear(dim, hidden)
        self.proj = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(F.gelu(self.fc(x)))


class Block(nn.Module):
    """Pre-norm transformer block: x + Attn(LN(x)), then x + MLP(LN(x))."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float):
        super().__init__()
        self.ln1 = nn.LayerNorm(dim)
        self.attn = SelfAttention(dim, heads)
        self.ln2 = nn.LayerNorm(dim)
        self.mlp = MLP(dim, mlp_ratio)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.ln1(x))
        return x + self.mlp(self.ln2(x))


class EventEncoder(nn.Module):
    """f_theta: (B, C, H_e, W_e) float voxel volume in [-1, 1] -> (B, grid*grid, dim) tokens, row-major grid."""

    def __init__(self, config: EncoderConfig):
        super().__init__()
        self.config = config
        channels = (config.in_channels,) + tuple(config.stem_channels)
        self.stem = nn.Sequential(*(ConvStage(a, b, config.norm_groups) for a, b in zip(channels[:-1], channels[1:])))
        self.to_tokens = nn.Conv2d(channels[-1], config.dim, 1)
        self.pos = nn.Parameter(torch.zeros(1, config.num_tokens, config.dim))
        self.blocks = nn.ModuleList(Block(config.dim, config.heads, config.mlp_ratio) for _ in range(config.depth))
        self.ln_f = nn.LayerNorm(config.dim)
        self.apply(_init_linear)
        nn.init.normal_(self.pos, std=0.02)

    def check_input(self, shape: tuple[int, ...]) -> None:
        """ValueError unless `shape` is (B, in_channels, H, W) with H, W the encoder can pool to its grid."""
        c = self.config
        if len(shape) != 4 or shape[1] != c.in_channels:
            raise ValueError(f"event volume must be (B, {c.in_channels}, H, W), got {tuple(shape)}")
        h, w = shape[2:]
        s = c.stem_stride
        if h % s or w % s or h // s < c.grid or w // s < c.grid:
            raise ValueError(
                f"event volume {h}x{w} does not fit the encoder: H and W must be multiples of the stem stride {s} "
                f"and at least {s * c.grid}"
            )

    def forward(self, volume: torch.Tensor) -> torch.Tensor:
        self.check_input(tuple(volume.shape))
        x = self.stem(volume)  # (B, C_stem, H/s, W/s)
        x = self.to_tokens(x)  # (B, D, H/s, W/s)
        x = F.adaptive_avg_pool2d(x, self.config.grid)  # (B, D, 8, 8)
        x = x.flatten(2).transpose(1, 2) + self.pos  # (B, 64, D), row-major
        for block in self.blocks:
            x = block(x)
        return self.ln_f(x)


def _init_linear(module: nn.Module) -> None:
    if isinstance(module, nn.Linear):
        nn.init.normal_(module.weight, std=0.02)
        nn.init.zeros_(module.bias)


def adamw_groups(module: nn.Module, weight_decay: float, tables: list[nn.Parameter]) -> list[dict]:
    """AdamW parameter groups over `module`'s trainable parameters, each in registration order: weight matrices
    decay; biases, norm gains (ndim < 2) and the learned position `tables` do not (decay pulls a position to 0)."""
    kept = {id(p) for p in tables}
    params = [p for p in module.parameters() if p.requires_grad]
    return [{"params": [p for p in params if p.ndim >= 2 and id(p) not in kept], "weight_decay": weight_decay},
            {"params": [p for p in params if p.ndim < 2 or id(p) in kept], "weight_decay": 0.0}]


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
