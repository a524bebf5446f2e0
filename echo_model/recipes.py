"""The one registry of named recipes: a model config and the optimisation settings it was tuned with.

    recipe("pretrain", "tiny")   the CPU encoder (0.14M parameters) with the settings of the README's CPU runs
    recipe("pretrain", "paper")  the paper's encoder (58.66M) and Sec. V-A's optimisation
    recipe("policy", "tiny")     the CPU policy (0.59M trainable for `full`) and its CPU settings
    recipe("policy", "base")     the GPU policy (94.7M trainable for `full` with the paper encoder)

A flag given on the command line replaces one field of the recipe's config; everything else is the recipe's.
Unknown names raise ValueError with a "did you mean" (`lookup`).
"""
from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import TypeVar

from echo_model.encoder.config import EncoderConfig
from echo_model.policy.config import VARIANTS, PolicyConfig, configure
from echo_model.pretrain.config import HeadsConfig, PretrainConfig
from echo_model.training.config import TrainConfig

T = TypeVar("T")
KINDS = ("pretrain", "policy")
DEFAULT_RECIPE = "tiny"  # of both kinds: what runs on a CPU in minutes


def lookup(table: Mapping[str, T], name: str, what: str) -> T:
    """table[name]; ValueError "unknown <what> 'x'; did you mean 'y'? (choose from ...)" otherwise."""
    if name in table:
        return table[name]
    close = difflib.get_close_matches(name, list(table), n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ValueError(f"unknown {what} {name!r}{hint} (choose from {', '.join(table)})")


@dataclass(frozen=True)
class Recipe:
    """A named, complete starting point: `model` is a PretrainConfig or a PolicyConfig (variant `full`)."""

    kind: str
    name: str
    model: PretrainConfig | PolicyConfig
    train: TrainConfig
    doc: str


TINY_ENCODER = EncoderConfig(dim=64, stem_channels=(8, 16, 32), depth=2, heads=4, norm_groups=4)
PAPER_ENCODER = EncoderConfig()

RECIPES: dict[str, Recipe] = {f"{r.kind}/{r.name}": r for r in (
    Recipe("pretrain", "tiny", PretrainConfig(
        encoder=TINY_ENCODER,
        heads=HeadsConfig(warp_hidden=32, synth_dim=32, synth_depth=1, synth_heads=2, gate_hidden=16)),
        TrainConfig(batch_size=8, lr=1e-3, warmup_steps=100, checkpoint_every=250),
        "0.14M-parameter encoder (D = 64) for CPUs; settings of the README's CPU runs"),
    Recipe("pretrain", "paper", PretrainConfig(encoder=PAPER_ENCODER), TrainConfig(),
           "the paper's encoder (D = 1024, 58.66M) and optimisation (Sec. V-A); for GPUs"),
    Recipe("policy", "tiny", PolicyConfig(
        encoder=TINY_ENCODER, width=96, expert_width=64, depth=3, heads=4, head_dim=24, mlp_ratio=2.0,
        language_tokens=48, action_weight_ramp_steps=100),
        TrainConfig(lr=5e-4, warmup_steps=100),
        "0.35M in the experts' layers, 0.59M trainable for `full`: trains on 2 CPU cores in minutes"),
    # No pi0 weights here: both experts start at random.
    Recipe("policy", "base", PolicyConfig(encoder=PAPER_ENCODER), TrainConfig(),
           "33.6M in the two experts' layers, 94.7M trainable with the paper encoder for `full`; for GPUs"),
)}


def recipe(kind: str, name: str) -> Recipe:
    """The recipe `name` of `kind` ("pretrain" or "policy")."""
    if kind not in KINDS:
        raise ValueError(f"recipe kind must be one of {', '.join(KINDS)}, got {kind!r}")
    return lookup({r.name: r for r in RECIPES.values() if r.kind == kind}, name, f"{kind} recipe")


def recipe_names(kind: str) -> list[str]:
    return [r.name for r in RECIPES.values() if r.kind == kind]


def policy_config(name: str = DEFAULT_RECIPE, variant: str | None = None, mode: str | None = None,
                  encoder: EncoderConfig | None = None, **fields) -> PolicyConfig:
    """The policy recipe's model config with a Table I variant and a mode (`configure`); `encoder` (e.g. a
    pretrained run's) replaces the recipe's encoder config; `fields` (dense_keysteps=True, event_drop=0.3, ...)
    replace the recipe's values. None keeps the recipe's value."""
    base = replace(recipe("policy", name).model, **{k: v for k, v in fields.items() if v is not None})
    chosen = lookup(VARIANTS, variant, "variant") if variant is not None else base.variant
    return configure(base, chosen, mode if mode is not None else base.mode, encoder)
