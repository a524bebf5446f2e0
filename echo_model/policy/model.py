"""The ECHO policy (paper Sec. III-A, IV): a prefix-expert flow-matching transformer in the pi0 style.

Read top to bottom: the attention mask, one layer of the two-expert transformer, the token embedders, the policy.

Tokens, in order (B batch; W prefix width, E expert width; segment starts marked |):

    prefix  | image (G^2)  event (N = 64)  language (L)  | context (M = 16)  | foresight (N_f = 16)
    expert  | state (1)  [foresight (N_f), variant foresight-in-expert]  noisy actions (H)

Every token is processed by the weights of its expert (prefix tokens by the prefix transformer, expert tokens by
the action expert) and all tokens meet in one joint attention per layer, as pi0's PaliGemma + Gemma expert. Masks
follow pi0's cumulative-sum rule: bidirectional inside a segment, every segment attends to all earlier ones, padded
tokens (masked RGB, language padding, unused context slots) are neither attended to nor attend.

Flow matching (pi0): x_tau = tau eps + (1 - tau) a, the expert regresses v = eps - a with tau drawn from a Beta
distribution; `sample_actions` integrates 10 Euler steps from tau = 1 to 0, computing the prefix once per query
and reusing its keys and values (a KV cache) for every step.

Batch keys (see echo_model.policy.samples and .conventions): rgb (B, H, W, 3) uint8; events, future_events (B, 6, He, We) float32;
future_valid (B,) bool; language (B, L) int64 bytes + 1, 0 = padding; state (B, 10) float32; context_centres
(B, M, 3) float32 m; context_mask (B, M) bool; actions (B, H, 10) float32 (training only).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from echo_model.encoder.model import MLP, EventEncoder, adamw_groups
from echo_model.policy.config import ACTION_DIM, STATE_DIM, PolicyConfig
from echo_model.policy.context import ContextBlock
from echo_model.policy.foresight import ForesightQueries, ForesightReadout, foresight_loss, pool_targets

LANGUAGE_VOCAB = 257  # UTF-8 bytes + 1; id 0 is padding
STD_FLOOR = 1e-3  # normalisation never divides by less (a constant dimension stays constant)


# ----------------------------------------------------------------------------------------------- attention mask


def make_attn_mask(input_mask: torch.Tensor, mask_ar: torch.Tensor) -> torch.Tensor:
    """pi0's block mask. input_mask (B, T) bool: the token is real. mask_ar (B, T) or (T,) bool: a new segment
    starts at this token. Returns (B, T, T) bool, True where query i may attend key j: both are real and j's
    segment (the running count of starts) is not after i's."""
    mask_ar = mask_ar.expand_as(input_mask)
    segment = torch.cumsum(mask_ar.long(), dim=1)
    causal = segment[:, None, :] <= segment[:, :, None]
    valid = input_mask[:, None, :] & input_mask[:, :, None]
    return causal & valid


def attention_bias(mask: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """(B, Tq, Tk) bool -> (B, 1, Tq, Tk) additive bias. A finite minimum (not -inf) keeps the rows of padded
    queries, which may attend to nothing, finite: their outputs are never read."""
    return torch.zeros((), dtype=dtype, device=mask.device).masked_fill(~mask, torch.finfo(dtype).min)[:, None]


# ----------------------------------------------------------------------------------------------- joint transformer


class ExpertWeights(nn.Module):
    """One expert's weights in one layer: pre-norm attention projections and MLP at this expert's width."""

    def __init__(self, width: int, attn_dim: int, mlp_ratio: float):
        super().__init__()
        self.ln1 = nn.LayerNorm(width)
        self.qkv = nn.Linear(width, 3 * attn_dim)
        self.proj = nn.Linear(attn_dim, width)
        self.ln2 = nn.LayerNorm(width)
        self.mlp = MLP(width, mlp_ratio)


class JointLayer(nn.Module):
    """One layer of the mixture of experts: per-expert projections, one attention over all tokens.

    forward(xs, mask, past): xs a list with one (B, T_i, width_i) tensor per expert, or None for an expert that has
    no tokens in this call; mask (B, sum T_i, T_past + sum T_i) bool; past: (k, v) cached from an earlier call
    (its tokens come first in the key order). Returns (outputs, list like xs), (k, v) of this call's tokens.
    """

    def __init__(self, widths: tuple[int, ...], heads: int, head_dim: int, mlp_ratio: float):
        super().__init__()
        self.heads, self.head_dim = heads, head_dim
        self.experts = nn.ModuleList(ExpertWeights(w, heads * head_dim, mlp_ratio) for w in widths)

    def forward(self, xs: list[torch.Tensor | None], mask: torch.Tensor,
                past: tuple[torch.Tensor, torch.Tensor] | None = None):
        qs, ks, vs, lengths = [], [], [], []
        for x, expert in zip(xs, self.experts):
            if x is None:
                continue
            b, t, _ = x.shape
            q, k, v = expert.qkv(expert.ln1(x)).view(b, t, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
            qs.append(q), ks.append(k), vs.append(v), lengths.append(t)
        q, k, v = torch.cat(qs, dim=2), torch.cat(ks, dim=2), torch.cat(vs, dim=2)  # (B, heads, T, head_dim)
        new_kv = (k, v)
        if past is not None:
            k, v = torch.cat([past[0], k], dim=2), torch.cat([past[1], v], dim=2)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=attention_bias(mask, q.dtype))
        y = y.transpose(1, 2).flatten(2).split(lengths, dim=1)  # per expert (B, T_i, heads * head_dim)
        outs, i = [], 0
        for x, expert in zip(xs, self.experts):
            if x is None:
                outs.append(None)
                continue
            h = x + expert.proj(y[i])
            outs.append(h + expert.mlp(expert.ln2(h)))
            i += 1
        return outs, new_kv


# ----------------------------------------------------------------------------------------------- embedders


class ImageEmbed(nn.Module):
    """Wrist RGB (B, H, W, 3) uint8 -> (B, grid^2, width) tokens: a patch conv, average pooling to grid x grid
    (one set of weights for 64x64 and 128x128 images), learned 2-D positions, row-major."""

    def __init__(self, width: int, patch: int, grid: int):
        super().__init__()
        self.patch, self.grid = patch, grid
        self.conv = nn.Conv2d(3, width, patch, stride=patch)
        self.pos = nn.Parameter(torch.randn(grid * grid, width) * 0.02)

    def check_input(self, shape: tuple[int, ...]) -> None:
        """ValueError unless `shape` is (B, H, W, 3) with H, W multiples of the patch giving >= grid patches."""
        ok = len(shape) == 4 and shape[3] == 3
        if ok:
            h, w = shape[1:3]
            ok = not (h % self.patch or w % self.patch or h // self.patch < self.grid or w // self.patch < self.grid)
        if not ok:
            raise ValueError(f"wrist RGB {tuple(shape[1:])} does not fit the image embed: (H, W, 3) with H, W "
                             f"multiples of {self.patch} and at least {self.patch * self.grid}")

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        self.check_input(tuple(rgb.shape))
        x = rgb.permute(0, 3, 1, 2).float() / 127.5 - 1.0
        x = F.adaptive_avg_pool2d(self.conv(x), self.grid)
        return x.flatten(2).transpose(1, 2) + self.pos


def time_embedding(tau: torch.Tensor, dim: int, min_period: float = 4e-3, max_period: float = 4.0) -> torch.Tensor:
    """pi0's sine-cosine embedding of the flow time tau (B,) -> (B, dim), periods geometric in [min, max]."""
    fraction = torch.linspace(0.0, 1.0, dim // 2, device=tau.device, dtype=torch.float32)
    period = min_period * (max_period / min_period) ** fraction
    angle = tau.float()[:, None] * (2 * math.pi / period)[None]
    return torch.cat([torch.sin(angle), torch.cos(angle)], dim=-1)


# ----------------------------------------------------------------------------------------------- policy


class EchoPolicy(nn.Module):
    """The policy of `config`. Public: `compute_loss(batch, step)` and `sample_actions(batch)`.

    Actions and states enter and leave in physical units; inside they are normalised with the dataset statistics
    held as buffers (set by `set_normalization`, saved in the checkpoint).
    """

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.config = c = config
        v = c.variant
        d_enc = c.encoder.dim
        # prefix embedders
        self.image = ImageEmbed(c.width, c.image_patch, c.image_grid)
        if v.events:
            self.encoder = EventEncoder(c.encoder).requires_grad_(not c.freeze_encoder)
            self.event_proj = nn.Linear(d_enc, c.width)
        self.language = nn.Embedding(LANGUAGE_VOCAB, c.width)
        self.language_pos = nn.Parameter(torch.randn(c.language_tokens, c.width) * 0.02)
        if v.context:
            self.context = ContextBlock(c.width, d_enc if v.event_context else None)
        if v.foresight != "none":
            q_width = c.width if v.foresight == "prefix" else c.expert_width
            self.foresight_queries = ForesightQueries(c.foresight.queries, q_width)
            self.foresight_readout = ForesightReadout(q_width, d_enc)
            # The frozen copy that makes the targets; `load_encoder` refreshes it with the pretrained weights.
            self.foresight_target = EventEncoder(c.encoder).requires_grad_(False)
        # action expert embedders (pi0: action and flow time fused by an MLP)
        self.state_proj = nn.Linear(STATE_DIM, c.expert_width)
        self.action_in = nn.Linear(ACTION_DIM, c.expert_width)
        self.action_time = nn.Sequential(nn.Linear(2 * c.expert_width, c.expert_width), nn.SiLU(),
                                         nn.Linear(c.expert_width, c.expert_width))
        self.action_pos = nn.Parameter(torch.randn(c.horizon, c.expert_width) * 0.02)
        # the two experts' layers and heads
        self.layers = nn.ModuleList(JointLayer((c.width, c.expert_width), c.heads, c.head_dim, c.mlp_ratio)
                                    for _ in range(c.depth))
        self.ln_prefix = nn.LayerNorm(c.width)
        self.ln_expert = nn.LayerNorm(c.expert_width)
        self.action_out = nn.Linear(c.expert_width, ACTION_DIM)
        for name, size in (("state", STATE_DIM), ("action", ACTION_DIM)):
            self.register_buffer(f"{name}_mean", torch.zeros(size))
            self.register_buffer(f"{name}_std", torch.ones(size))
        self.apply(_init_weights)
        if v.foresight != "none":
            self.foresight_target.load_state_dict(self.encoder.state_dict())

    # --- set-up ----------------------------------------------------------------------------------------------

    def load_encoder(self, state_dict: dict[str, torch.Tensor]) -> None:
        """Start the event encoder (and the frozen foresight copy) from pretrained weights."""
        self.encoder.load_state_dict(state_dict)
        if self.config.variant.foresight != "none":
            self.foresight_target.load_state_dict(state_dict)

    def set_normalization(self, stats: dict[str, torch.Tensor]) -> None:
        """stats: state_mean, state_std (10,), action_mean, action_std (10,) in physical units."""
        for key, value in stats.items():
            value = torch.as_tensor(value, dtype=torch.float32)
            getattr(self, key).copy_(value.clamp(min=STD_FLOOR) if key.endswith("_std") else value)

    def optimizer_groups(self, weight_decay: float) -> list[dict]:
        """AdamW groups of the trainable parameters (adamw_groups): the position tables of the image, event,
        language and action tokens and of the foresight queries are not decayed."""
        tables = [self.image.pos, self.language_pos, self.action_pos]
        if self.config.variant.events:
            tables.append(self.encoder.pos)
        if self.config.variant.foresight != "none":
            tables.append(self.foresight_queries.pos)
        return adamw_groups(self, weight_decay, tables)

    # --- tokens ----------------------------------------------------------------------------------------------

    def embed_prefix(self, batch: dict[str, torch.Tensor], image_keep: torch.Tensor | None,
                     event_keep: torch.Tensor | None = None):
        """Prefix tokens (B, Tp, W), input mask (B, Tp) bool, segment starts (Tp,) bool.
        image_keep, event_keep (B,) bool: False pad-masks that sample's RGB / its event tokens and zeroes the
        context's event summary (training; None keeps all)."""
        c, v = self.config, self.config.variant
        image = self.image(batch["rgb"])
        b, device = image.shape[0], image.device
        keep = torch.ones(b, dtype=torch.bool, device=device) if image_keep is None else image_keep
        tokens, masks = [image], [keep[:, None].expand(-1, image.shape[1])]
        events = None
        if v.events:
            events = self.encoder(batch["events"])
            tokens.append(self.event_proj(events))
            if event_keep is None:
                masks.append(torch.ones(events.shape[:2], dtype=torch.bool, device=device))
            else:
                masks.append(event_keep[:, None].expand(-1, events.shape[1]))
                events = events * event_keep[:, None, None].to(events.dtype)  # the summary below sees none either
        language = batch["language"]
        tokens.append(self.language(language) + self.language_pos[: language.shape[1]])
        masks.append(language != 0)
        first = [True] + [False] * (sum(t.shape[1] for t in tokens) - 1)  # image + event + language: one segment
        if v.context:
            summary = events.mean(dim=1) if v.event_context else None
            tokens.append(self.context(batch["context_centres"], batch["context_mask"], summary))
            masks.append(batch["context_mask"])
            first += [True] + [False] * (tokens[-1].shape[1] - 1)
        if v.foresight == "prefix":
            tokens.append(self.foresight_queries(b))
            masks.append(torch.ones(b, c.foresight.queries, dtype=torch.bool, device=device))
            first += [True] + [False] * (c.foresight.queries - 1)
        starts = torch.tensor(first, device=device)
        return torch.cat(tokens, dim=1), torch.cat(masks, dim=1), starts

    def embed_suffix(self, state: torch.Tensor, x_tau: torch.Tensor, tau: torch.Tensor):
        """Expert tokens (B, Ts, E): the normalised state, [foresight queries], the H noisy action tokens fused
        with the flow time; input mask (B, Ts); segment starts (Ts,): the whole expert is one segment."""
        c = self.config
        state_tok = self.state_proj((state - self.state_mean) / self.state_std)[:, None]
        time = time_embedding(tau, c.expert_width).to(x_tau.dtype)[:, None].expand(-1, c.horizon, -1)
        actions = self.action_time(torch.cat([self.action_in(x_tau), time], dim=-1)) + self.action_pos
        parts = [state_tok]
        if c.variant.foresight == "expert":
            parts.append(self.foresight_queries(state.shape[0]))
        parts.append(actions)
        tokens = torch.cat(parts, dim=1)
        starts = torch.zeros(tokens.shape[1], dtype=torch.bool, device=tokens.device)
        starts[0] = True
        return tokens, torch.ones(tokens.shape[:2], dtype=torch.bool, device=tokens.device), starts

    def _normalize_actions(self, actions: torch.Tensor) -> torch.Tensor:
        return (actions - self.action_mean) / self.action_std

    # --- training --------------------------------------------------------------------------------------------

    def action_weight(self, step: int) -> float:
        """w(step): the action loss weight, ramping linearly from action_weight_start to 1."""
        c = self.config
        if c.action_weight_ramp_steps <= 0:
            return 1.0
        return min(1.0, c.action_weight_start + (1.0 - c.action_weight_start) * step / c.action_weight_ramp_steps)

    def compute_loss(self, batch: dict[str, torch.Tensor], step: int = 0) -> tuple[torch.Tensor, dict]:
        """L = w(step) L_action + lambda_f L_foresight. Returns (L, terms detached). Draws the flow noise, tau,
        the RGB pad mask and the state noise from torch's global generator (seeded by the training loop)."""
        c, v = self.config, self.config.variant
        actions = self._normalize_actions(batch["actions"])
        b = actions.shape[0]
        noise = torch.randn_like(actions)
        beta = torch.distributions.Beta(*(torch.tensor(p, device=actions.device) for p in c.tau_beta))
        tau = beta.sample((b,)) * 0.999 + 0.001
        x_tau = tau[:, None, None] * noise + (1 - tau[:, None, None]) * actions
        image_keep = event_keep = None
        if self.training:  # one draw per sample: RGB dropped below rgb_drop, events in the next event_drop
            u = torch.rand(b, device=actions.device)
            image_keep = u >= c.rgb_drop
            event_keep = (u < c.rgb_drop) | (u >= c.rgb_drop + c.event_drop) if c.event_drop else None

        state = batch["state"]
        if self.training and (c.state_noise_m or c.state_noise_rot):
            scale = state.new_tensor([c.state_noise_m] * 3 + [c.state_noise_rot] * 6 + [0.0])
            state = state + scale * torch.randn_like(state)
        prefix, p_mask, p_starts = self.embed_prefix(batch, image_keep, event_keep)
        suffix, s_mask, s_starts = self.embed_suffix(state, x_tau, tau)
        mask = make_attn_mask(torch.cat([p_mask, s_mask], dim=1), torch.cat([p_starts, s_starts]))
        xs = [prefix, suffix]
        for layer in self.layers:
            xs, _ = layer(xs, mask)
        p_out, s_out = self.ln_prefix(xs[0]), self.ln_expert(xs[1])
        velocity = self.action_out(s_out[:, -c.horizon:])
        action_loss = F.mse_loss(velocity.float(), (noise - actions).float())
        weight = self.action_weight(step)
        loss = weight * action_loss
        terms = {"action": action_loss, "action_weight": torch.tensor(weight, device=loss.device)}
        if v.foresight != "none":
            n_f = c.foresight.queries
            queries = p_out[:, -n_f:] if v.foresight == "prefix" else s_out[:, 1:1 + n_f]
            with torch.no_grad():
                target = pool_targets(self.foresight_target(batch["future_events"]), c.encoder.grid,
                                      c.foresight.target_grid)
            f_loss = foresight_loss(self.foresight_readout(queries), target, batch["future_valid"])
            loss = loss + c.foresight.weight * f_loss
            terms["foresight"] = f_loss
        terms["loss"] = loss
        return loss, {k: t.detach() for k, t in terms.items()}

    forward = compute_loss

    # --- inference -------------------------------------------------------------------------------------------

    @torch.no_grad()
    def sample_actions(self, batch: dict[str, torch.Tensor], noise: torch.Tensor | None = None,
                       num_steps: int | None = None, image_keep: torch.Tensor | None = None,
                       event_keep: torch.Tensor | None = None) -> torch.Tensor:
        """(B, H, 10) actions in physical units: Euler integration of the learned velocity from tau = 1 (noise) to
        tau = 0 in `num_steps` (config.flow_steps) steps. The prefix runs once; each step runs the expert only,
        attending to the cached prefix keys and values. image_keep, event_keep (B,) bool: False pad-masks that
        sample's RGB / its events, as training's RGB and event drops do (None keeps them all)."""
        c = self.config
        prefix, p_mask, p_starts = self.embed_prefix(batch, image_keep, event_keep)
        b, tp = prefix.shape[:2]
        xs, cache = [prefix, None], []
        prefix_mask = make_attn_mask(p_mask, p_starts)
        for layer in self.layers:
            xs, kv = layer(xs, prefix_mask)
            cache.append(kv)
        x = torch.randn(b, c.horizon, ACTION_DIM, device=prefix.device) if noise is None else noise
        steps = num_steps or c.flow_steps
        dt, rows = -1.0 / steps, None
        for i in range(steps):
            tau = torch.full((b,), 1.0 + i * dt, device=prefix.device)
            suffix, s_mask, s_starts = self.embed_suffix(batch["state"], x, tau)
            if rows is None:  # the expert's mask rows are the same at every step
                rows = make_attn_mask(torch.cat([p_mask, s_mask], dim=1), torch.cat([p_starts, s_starts]))[:, tp:]
            ys = [None, suffix]
            for layer, kv in zip(self.layers, cache):
                ys, _ = layer(ys, rows, past=kv)
            x = x + dt * self.action_out(self.ln_expert(ys[1])[:, -c.horizon:])
        return x * self.action_std + self.action_mean


def _init_weights(module: nn.Module) -> None:
    if isinstance(module, (nn.Linear, nn.Embedding)):
        nn.init.normal_(module.weight, std=0.02)
    if isinstance(module, nn.Linear):
        nn.init.zeros_(module.bias)
