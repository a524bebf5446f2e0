"""Policy inference speed: `sample_actions` (prefix run once, its keys and values cached for the 10 Euler steps)
against the same integration recomputing the whole prefix + expert sequence at every step, timed in one run.

    python bench/policy_sampling.py [--preset tiny] [--variant full] [--batch 1] [--repeats 5]

Both give the same actions (checked). Target: >= 3x for the tiny preset at batch 1, the closed-loop setting.
"""
from __future__ import annotations

import argparse
import time

import torch

from echo_model.policy.model import EchoPolicy, make_attn_mask
from echo_model.policy.config import ACTION_DIM
from echo_model.recipes import policy_config

TARGET = 3.0


def observation(config, batch: int, size: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {
        "rgb": torch.randint(0, 256, (batch, size, size, 3), dtype=torch.uint8, generator=g),
        "events": torch.randint(-2, 3, (batch, 6, size, size), generator=g) * 0.5,
        "language": torch.randint(1, 257, (batch, config.language_tokens), generator=g),
        "state": torch.randn(batch, 10, generator=g),
        "context_centres": torch.randn(batch, config.context.slots, 3, generator=g),
        "context_mask": torch.ones(batch, config.context.slots, dtype=torch.bool),
    }


@torch.no_grad()
def recompute_everything(model: EchoPolicy, batch: dict, noise: torch.Tensor) -> torch.Tensor:
    """The baseline: every Euler step embeds and runs the full sequence, prefix included."""
    c = model.config
    x, dt = noise, -1.0 / c.flow_steps
    for i in range(c.flow_steps):
        tau = torch.full((noise.shape[0],), 1.0 + i * dt)
        prefix, p_mask, p_starts = model.embed_prefix(batch, None)
        suffix, s_mask, s_starts = model.embed_suffix(batch["state"], x, tau)
        mask = make_attn_mask(torch.cat([p_mask, s_mask], 1), torch.cat([p_starts, s_starts]))
        xs = [prefix, suffix]
        for layer in model.layers:
            xs, _ = layer(xs, mask)
        x = x + dt * model.action_out(model.ln_expert(xs[1])[:, -c.horizon:])
    return x * model.action_std + model.action_mean


def best(fn, repeats: int) -> tuple[float, torch.Tensor]:
    out, seconds = None, float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        seconds = min(seconds, time.perf_counter() - start)
    return seconds, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--variant", default="full")
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--size", type=int, default=64, help="wrist image and event sensor side, px")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.manual_seed(0)
    config = policy_config(args.preset, args.variant)
    model = EchoPolicy(config).eval()
    batch = observation(config, args.batch, args.size)
    noise = torch.randn(args.batch, config.horizon, ACTION_DIM)
    t_cached, cached = best(lambda: model.sample_actions(batch, noise=noise), args.repeats)
    t_full, full = best(lambda: recompute_everything(model, batch, noise), args.repeats)
    torch.testing.assert_close(cached, full, rtol=1e-4, atol=1e-4)
    ratio = t_full / t_cached
    print(f"policy '{args.preset}' / {args.variant}, batch {args.batch}, {args.size}x{args.size}, "
          f"{config.flow_steps} Euler steps, {torch.get_num_threads()} threads")
    print("| sampler | ms per query | ratio |")
    print("|---|---|---|")
    print(f"| prefix cached (sample_actions) | {1000 * t_cached:.1f} | {ratio:.2f}x |")
    print(f"| prefix recomputed every step | {1000 * t_full:.1f} | 1.00x |")
    print(f"{'PASS' if ratio >= TARGET else 'FAIL'}: {ratio:.2f}x (target >= {TARGET:.0f}x)")


if __name__ == "__main__":
    main()
