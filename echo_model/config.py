"""Frozen configs of the ECHO models with the paper's defaults, and a named registry of presets.

Every model has a `tiny` preset (builds in milliseconds, trains on CPU in tests) and a `paper` preset
(Sec. V-A of the paper). Configs round-trip through plain dicts (`to_dict` / `from_dict`) so a checkpoint
carries the exact config it was trained with.
"""
from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field


@dataclass(frozen=True)
class EncoderConfig:
    """Event encoder f_theta: (B, in_channels, H, W) voxel volume -> (B, grid*grid, dim) tokens (Sec. IV-B).

    The conv stem halves the resolution `len(stem_channels)` times (stride 2**len), then adaptive average
    pooling brings any remaining resolution to `grid x grid`: H, W must be divisible by the stem stride and
    H / stride, W / stride at least `grid` (so pooling only ever averages, never replicates).
    The paper fixes C, D, N and "about 60M parameters"; the stem widths and the depth are ours (58.66M).
    """

    in_channels: int = 6  # C = 6 temporal bins
    dim: int = 1024  # D
    grid: int = 8  # N = grid * grid = 64 tokens, row-major
    stem_channels: tuple[int, ...] = (128, 256, 512)
    depth: int = 4  # attention blocks after the stem
    heads: int = 16
    mlp_ratio: float = 4.0
    norm_groups: int = 32  # GroupNorm groups in the conv stem

    @property
    def num_tokens(self) -> int:
        return self.grid * self.grid

    @property
    def stem_stride(self) -> int:
        return 2 ** len(self.stem_channels)


@dataclass(frozen=True)
class HeadsConfig:
    """Pretraining heads: warp head g_w, synthesis branch g_s and the gate (Sec. IV-B).

    The paper gives no widths for the heads; these are ours. They are dropped after pretraining.
    """

    warp_hidden: int = 512  # MLP width of g_w (per-token 2-D displacement)
    synth_dim: int = 512  # token width inside g_s
    synth_depth: int = 2  # attention blocks of g_s, event features injected before each
    synth_heads: int = 8
    gate_hidden: int = 256  # MLP width of the gate on [u_t, W, Q]
    max_displacement: float = 4.0  # bound on |displacement| in teacher-grid cells (tanh-scaled)


@dataclass(frozen=True)
class LossConfig:
    """L_pre = L_rec + L_rec^rev + lambda_var L_var + lambda_MDC L_MDC (Eq. 14) and its constants (Sec. V-A)."""

    smooth_l1_beta: float = 0.1
    lambda_var: float = 1.0
    var_tau: float = 0.5  # variance floor on std_b of the encoder outputs, before l2 normalisation
    # The paper leaves lambda_MDC and the margin m open; these are our choices.
    lambda_mdc: float = 1.0
    mdc_margin: float = 0.2
    mdc_top_fraction: float = 0.1  # |M| = top 10% most active event tokens of each sample
    motion_eps: float = 1e-6  # keeps w_i = d_i / mean d finite when the two frames are identical


BRANCHES = ("warp+synthesis", "warp")


@dataclass(frozen=True)
class PretrainConfig:
    """Encoder + pretraining heads + loss, on a teacher grid of `teacher_grid^2` tokens of `teacher_dim`."""

    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    heads: HeadsConfig = field(default_factory=HeadsConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    teacher_grid: int = 16  # DINOv3-ViT-L/16 at 256x256 -> 16x16 tokens
    teacher_dim: int = 256  # PCA dimension of the cached teacher features
    # "warp+synthesis" is ECHO; "warp" drops the synthesis branch and the gate (u_hat = W), the ablation.
    branches: str = "warp+synthesis"

    def __post_init__(self):
        if self.branches not in BRANCHES:
            raise ValueError(f"--variant must be one of {', '.join(BRANCHES)}, got {self.branches!r}")
        if self.teacher_grid % self.encoder.grid:
            raise ValueError(f"the teacher grid {self.teacher_grid} is not a multiple of the event grid "
                             f"{self.encoder.grid}")


@dataclass(frozen=True)
class PretrainDataConfig:
    """How pretraining samples are drawn from keystep pairs (Sec. V-A)."""

    deltas: tuple[int, ...] = (1, 2, 3)  # keystep segments spanned by (u_t, u_{t+delta})
    bins: int = 6
    max_jitter: float = 0.2  # positive view: window duration jittered by up to 20%
    teacher_array: str = "teacher/features"


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and bookkeeping of `echo-train pretrain`."""

    steps: int = 20_000
    batch_size: int = 32  # global; split evenly over DDP ranks
    lr: float = 1e-4
    weight_decay: float = 0.05
    warmup_steps: int = 500
    grad_clip: float = 1.0
    seed: int = 0
    workers: int = 2
    threads: int = 0  # torch threads per process on CPU; 0: the cores left by the ranks' loader workers
    holdout: float = 0.2  # fraction of each dataset's episodes (the last ids) kept for evaluation
    log_every: int = 1
    checkpoint_every: int = 500
    eval_batches: int = 20  # held-out batches in the final report

    def __post_init__(self):
        checks = (
            (self.steps >= 0, f"--steps must be >= 0, got {self.steps}"),
            (self.batch_size >= 2,
             f"--batch-size must be >= 2 (the variance floor is a batch statistic), got {self.batch_size}"),
            (self.lr > 0, f"--lr must be > 0, got {self.lr}"),
            (self.warmup_steps >= 0, f"--warmup-steps must be >= 0, got {self.warmup_steps}"),
            (self.workers >= 0, f"--workers must be >= 0, got {self.workers}"),
            (self.threads >= 0, f"--threads must be >= 0, got {self.threads}"),
            (0.0 <= self.holdout < 1.0, f"--holdout must be in [0, 1), got {self.holdout}"),
            (self.log_every >= 1, f"--log-every must be >= 1, got {self.log_every}"),
            (self.checkpoint_every >= 1, f"--checkpoint-every must be >= 1, got {self.checkpoint_every}"),
            (self.eval_batches >= 1, f"--eval-batches must be >= 1, got {self.eval_batches}"),
        )
        for ok, message in checks:
            if not ok:
                raise ValueError(message)


PRETRAIN_PRESETS: dict[str, PretrainConfig] = {
    "paper": PretrainConfig(),
    "tiny": PretrainConfig(
        encoder=EncoderConfig(dim=64, stem_channels=(8, 16, 32), depth=2, heads=4, norm_groups=4),
        heads=HeadsConfig(warp_hidden=32, synth_dim=32, synth_depth=1, synth_heads=2, gate_hidden=16),
    ),
}


def pretrain_preset(name: str) -> PretrainConfig:
    """The named pretraining preset; ValueError lists the known names."""
    try:
        return PRETRAIN_PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(sorted(PRETRAIN_PRESETS))}") from None


def to_dict(config) -> dict:
    """A nested frozen dataclass as plain JSON-able dicts (tuples become lists)."""
    return dataclasses.asdict(config)


def from_dict(cls, data: dict):
    """Inverse of `to_dict`: rebuilds nested dataclasses and tuples; unknown keys raise TypeError."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise TypeError(f"{cls.__name__} has no field(s) {', '.join(sorted(unknown))}")
    kwargs = {}
    for key, value in data.items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint):
            value = from_dict(hint, value)
        elif typing.get_origin(hint) is tuple:
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)
