"""Frozen configs of the ECHO policy (paper Sec. III-A, IV-C, IV-D, V-A), its presets and the Table I variants.

A policy config is a recipe (sizes) + a variant (which ECHO blocks are on) + a mode (keystep H = 1 or chunk H = 16).
`echo_model.recipes.policy_config(recipe, variant, mode)` builds one; configs round-trip through
`echo_model.config_dicts` so a checkpoint carries the exact config it was trained with.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from echo_model.encoder.config import EncoderConfig

FORESIGHT_PLACES = ("none", "prefix", "expert")
MODES = ("keystep", "chunk")
ACTION_DIM = 10  # [delta position (3) m, rotation 6D (6), gripper command (1) -1 open / +1 closed]
STATE_DIM = 10  # [eef position (3) m, rotation 6D (6), gripper opening (1) in [0, 1]]


@dataclass(frozen=True)
class Variant:
    """Which ECHO blocks a policy has: one row of the paper's Table I.

    events: event tokens E_t in the prefix. pretrained_encoder: the encoder starts from `echo-train pretrain`
    weights (else random init). trajectory_context / event_context: the context tokens' psi(q_c) and W_e mean(E_t)
    terms. foresight: "prefix" (ECHO), "expert" (the queries sit in the action expert) or "none".
    """

    name: str = "full"
    events: bool = True
    pretrained_encoder: bool = True
    trajectory_context: bool = True
    event_context: bool = True
    foresight: str = "prefix"

    def __post_init__(self):
        if self.foresight not in FORESIGHT_PLACES:
            raise ValueError(f"foresight must be one of {', '.join(FORESIGHT_PLACES)}, got {self.foresight!r}")
        if not self.events and (self.event_context or self.foresight != "none" or self.pretrained_encoder):
            raise ValueError(f"variant {self.name!r}: event context, foresight and a pretrained encoder need events")
        if self.event_context and not self.trajectory_context:
            raise ValueError(f"variant {self.name!r}: event context tokens live in the trajectory context slots")

    @property
    def context(self) -> bool:
        """Whether the prefix has a context block."""
        return self.trajectory_context


VARIANTS: dict[str, Variant] = {v.name: v for v in (
    Variant("rgb", events=False, pretrained_encoder=False, trajectory_context=False, event_context=False,
            foresight="none"),
    Variant("rgb+event", trajectory_context=False, event_context=False, foresight="none"),
    Variant("full"),
    Variant("no-foresight", foresight="none"),
    Variant("no-context", trajectory_context=False, event_context=False),
    Variant("no-event-context", event_context=False),
    # As in the paper, the row without a pretrained encoder also drops foresight (its target is the pretrained copy).
    Variant("no-pretrained-encoder", pretrained_encoder=False, foresight="none"),
    Variant("foresight-in-expert", foresight="expert"),
)}


@dataclass(frozen=True)
class ContextConfig:
    """Off-camera trajectory memory (Sec. IV-C, V-A): cells of `cell_size_m` around the episode's first eef position,
    the first `max_cells` (K) unique cells in visiting order are kept and the first `slots` (M) read out."""

    cell_size_m: float = 0.025  # delta
    max_cells: int = 64  # K
    slots: int = 16  # M

    def __post_init__(self):
        if self.cell_size_m <= 0:
            raise ValueError(f"cell_size_m must be positive, got {self.cell_size_m}")
        if not 1 <= self.slots <= self.max_cells:
            raise ValueError(f"need 1 <= slots (M={self.slots}) <= max_cells (K={self.max_cells})")


@dataclass(frozen=True)
class ForesightConfig:
    """Event foresight queries (Sec. IV-D, V-A): N_f queries regress the frozen encoder's future event tokens,
    average-pooled from the encoder grid to `target_grid` x `target_grid` (8x8 -> 4x4, so N_f = 16)."""

    queries: int = 16  # N_f
    target_grid: int = 4
    # lambda_f is not given in the paper; ours weighs the (LayerNorm-scale) latent MSE like the unit-scale action loss.
    weight: float = 1.0

    def __post_init__(self):
        if self.queries != self.target_grid ** 2:
            raise ValueError(f"{self.queries} foresight queries cannot regress a {self.target_grid}x{self.target_grid} "
                             f"target grid: use queries = target_grid**2")


@dataclass(frozen=True)
class PolicyConfig:
    """The prefix-expert flow-matching policy.

    Prefix tokens (width `width`): wrist-image patches (image_grid^2), event tokens (encoder.num_tokens), language
    bytes (language_tokens), context slots (context.slots), foresight queries (foresight.queries). Action expert
    (width `expert_width`): the state token and `horizon` noisy action tokens. Both share `depth` layers of joint
    attention with `heads` heads of `head_dim`, pi0's mixture of two transformers.
    """

    variant: Variant = field(default_factory=Variant, metadata={"help": f"Table I row: {', '.join(VARIANTS)}"})
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    context: ContextConfig = field(default_factory=ContextConfig)
    foresight: ForesightConfig = field(default_factory=ForesightConfig)
    mode: str = field(default="keystep", metadata={"help": "keystep (H = 1: the next keystep pose) or chunk (H = 16)"})
    horizon: int = 1  # H: 1 in keystep mode (next target pose + gripper), 16 in chunk mode
    width: int = 512
    expert_width: int = 256
    depth: int = 8
    heads: int = 8
    head_dim: int = 64
    mlp_ratio: float = 4.0
    image_patch: int = 8  # conv patch embed stride, pixels; patches are then average-pooled to image_grid
    image_grid: int = 8
    language_tokens: int = 64  # UTF-8 bytes of the instruction, padded and masked
    rgb_drop: float = 0.3  # training: probability that a sample's wrist RGB tokens are pad-masked (Sec. V-A)
    # Ours (the paper drops RGB only): with the image always there beside the events, the event rows learned to
    # ignore it; a sample whose events are pad-masked can be answered from the image and context alone.
    event_drop: float = field(default=0.0, metadata={
        "help": "training: probability that a sample's event tokens (and the context's event summary) are "
                "pad-masked instead of its RGB (ours; the paper drops RGB only)"})
    # Ours (the paper trains the encoder with the policy): a diagnostic of what the policy's training does to it.
    freeze_encoder: bool = field(default=False, metadata={
        "help": "keep the event encoder at its pretrained weights while the policy trains (ours; the paper trains "
                "it jointly)"})
    # Ours: on a few demonstrations the state alone tells the policy where along a demonstrated path the arm is, and
    # it answers from that rather than from the image (bench/state_or_image.py); noise on the state's pose leaves
    # the image as the precise source. The actions stay relative to the true pose.
    state_noise_m: float = field(default=0.0, metadata={
        "help": "training: std (m) of Gaussian noise added to the state's eef position (ours; 0: none)"})
    state_noise_rot: float = field(default=0.0, metadata={
        "help": "training: std of Gaussian noise added to each entry of the state's 6D rotation, about radians "
                "(ours; 0: none)"})
    chunk_event_intervals: int = 16  # chunk mode: the event window is the last 16 RGB intervals (Sec. V-D)
    # Keystep mode, ours (the paper samples keystep frames only): every frame is a sample whose target is the next
    # keystep, with the events since the last keystep, so a policy sees the in-between states it reaches in closed
    # loop, and 20 demos give ~15x more samples.
    dense_keysteps: bool = field(default=False, metadata={"help": "keystep mode: every frame is a sample aimed at the "
                                                                  "next keystep (ours; the paper samples keystep "
                                                                  "frames only)"})
    # Ours: between keysteps the events since the last keystep show the arm already moving toward the target, a cue
    # the closed loop never has (it asks on arrival, holding the whole move that just ended).
    dense_last_segment: bool = field(default=False, metadata={
        "help": "dense keystep samples take the events of the last whole keystep segment before their frame (what "
                "closed loop holds when it asks) instead of those since the last keystep (ours)"})
    flow_steps: int = 10  # Euler steps from tau = 1 to 0 at inference
    tau_beta: tuple[float, float] = (1.5, 1.0)  # pi0: tau = 0.001 + 0.999 * Beta(1.5, 1)
    # w(step) = min(1, w0 + (1 - w0) * step / ramp). The paper leaves w open; ours lets the foresight queries and
    # context settle before the action loss takes its full weight.
    action_weight_start: float = 0.5
    action_weight_ramp_steps: int = 1000

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.mode == "keystep" and self.horizon != 1:
            raise ValueError(f"keystep mode predicts one next keystep (horizon 1), got horizon {self.horizon}")
        if self.dense_keysteps and self.mode != "keystep":
            raise ValueError("dense keystep samples exist in keystep mode only")
        if self.dense_last_segment and not self.dense_keysteps:
            raise ValueError("--dense-last-segment chooses the event window of dense keystep samples: add "
                             "--dense-keysteps")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if not 0.0 <= self.rgb_drop < 1.0:
            raise ValueError(f"rgb_drop must be in [0, 1), got {self.rgb_drop}")
        if not 0.0 <= self.event_drop < 1.0 - self.rgb_drop:
            raise ValueError(f"--event-drop must be in [0, 1 - rgb_drop = {1.0 - self.rgb_drop:g}) so that every "
                             f"sample keeps its RGB or its events, got {self.event_drop}")
        if self.state_noise_m < 0 or self.state_noise_rot < 0:
            raise ValueError(f"--state-noise-m and --state-noise-rot must be >= 0, got {self.state_noise_m}, "
                             f"{self.state_noise_rot}")
        if self.foresight.target_grid > self.encoder.grid or self.encoder.grid % self.foresight.target_grid:
            raise ValueError(f"foresight grid {self.foresight.target_grid} must divide the encoder grid {self.encoder.grid}")

    @property
    def uses_encoder(self) -> bool:
        return self.variant.events


CHUNK_HORIZON = 16


def configure(config: PolicyConfig, variant: Variant, mode: str, encoder: EncoderConfig | None = None) -> PolicyConfig:
    """`config` with a Table I variant and a mode (keystep H = 1, chunk H = 16); `encoder` (e.g. a pretrained run's)
    replaces its encoder config."""
    if mode not in MODES:
        raise ValueError(f"--mode must be one of {', '.join(MODES)}, got {mode!r}")
    # Without event tokens a masked image leaves the policy blind, so the pad masks are for event variants only.
    if not variant.events and config.event_drop:
        raise ValueError(f"--event-drop: variant {variant.name!r} has no event tokens to drop")
    if not variant.events and config.freeze_encoder:
        raise ValueError(f"--freeze-encoder: variant {variant.name!r} has no event encoder")
    return replace(config, variant=variant, mode=mode, horizon=1 if mode == "keystep" else CHUNK_HORIZON,
                   encoder=encoder or config.encoder, rgb_drop=config.rgb_drop if variant.events else 0.0)
