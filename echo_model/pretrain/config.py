"""Frozen configs of encoder pretraining with the paper's defaults (Sec. IV-B, V-A): heads, loss, data.

Named settings (the `tiny` CPU recipe, the `paper` one) are in echo_model.recipes.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from echo_model.encoder.config import EncoderConfig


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


VARIANTS = ("warp+synthesis", "warp")  # ECHO; the ablation without synthesis branch and gate (u_hat = W)


@dataclass(frozen=True)
class PretrainConfig:
    """Encoder + pretraining heads + loss, on a teacher grid of `teacher_grid^2` tokens of `teacher_dim`."""

    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    heads: HeadsConfig = field(default_factory=HeadsConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    teacher_grid: int = 16  # DINOv3-ViT-L/16 at 256x256 -> 16x16 tokens
    teacher_dim: int = 256  # PCA dimension of the cached teacher features
    variant: str = field(default="warp+synthesis", metadata={"help": "warp+synthesis (ECHO) or warp (the ablation: "
                                                                     "warp head only, no synthesis branch, no gate)"})

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"--variant must be one of {', '.join(VARIANTS)}, got {self.variant!r}")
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
