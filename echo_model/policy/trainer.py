"""`echo-train policy`: the policy's training job for the training engine (echo_model.training.engine).

A policy run directory holds the engine's files: run.json (datasets, episodes, the encoder run, the policy and
train configs, which prepared arrays were read), checkpoint.safetensors (weights with the normalisation statistics
+ AdamW state; what echo-eval loads), metrics.jsonl + TensorBoard events (loss terms, action weight w(step), lr,
samples/s) and heldout.json (sampled actions against the demonstrations and against the mean action).

Resume continues the same sample stream and the same flow-matching noise (torch's generator is reseeded from
(seed, step, rank) every step), so a resumed run ends where an uninterrupted one would.
"""
from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from echo_data.store.errors import DatasetError
from echo_model.encoder.model import count_parameters
from echo_model.encoder.weights import load_encoder
from echo_model.policy.config import PolicyConfig
from echo_model.policy.heldout import evaluate_offline
from echo_model.policy.model import EchoPolicy
from echo_model.policy.samples import PolicySamples, normalization_stats
from echo_model.policy.saved import RUN_KIND
from echo_model.recipes import policy_config
from echo_model.training.config import TrainConfig
from echo_model.training.engine import TrainingJob, TrainingResult, train


def run_config(recipe: str, variant: str | None, mode: str | None, encoder_run: Path | str | None,
               **fields) -> PolicyConfig:
    """The policy config of a training run: the recipe's with the variant and mode (None: the recipe's), `fields`
    (dense_keysteps, event_drop; None: the recipe's), and the encoder architecture of `encoder_run` when one is
    given (the rows of Table I then share it, pretrained or not)."""
    encoder = load_encoder(encoder_run).config if encoder_run is not None else None
    config = policy_config(recipe, variant, mode, encoder=encoder, **fields)
    if config.variant.pretrained_encoder and encoder_run is None:
        raise ValueError(f"--encoder: variant {config.variant.name!r} starts from a pretrained encoder; pass the "
                         f"run directory of echo-train pretrain")
    return config


def build_policy(config: PolicyConfig, encoder_run: Path | str | None) -> EchoPolicy:
    """A fresh policy of `config`. Variants with a pretrained encoder take its weights (and its config, which must
    match config.encoder) from `encoder_run`."""
    v = config.variant
    if v.pretrained_encoder and encoder_run is None:
        raise ValueError(f"--encoder: variant {v.name!r} starts from a pretrained encoder; pass the run directory "
                         f"of echo-train pretrain")
    model = EchoPolicy(config)
    if v.pretrained_encoder:
        encoder = load_encoder(encoder_run)
        if encoder.config != config.encoder:
            raise DatasetError(Path(encoder_run), "its encoder config differs from the policy's",
                               "build the policy config with the encoder run's config (policy_config(encoder=...))")
        model.load_encoder(encoder.state_dict())
    return model


def train_policy(roots: list[Path | str], out: Path | str, config: PolicyConfig, train_config: TrainConfig,
                 encoder_run: Path | str | None = None, device: str = "auto", resume: bool = False,
                 progress: bool = True, echo: Callable[[str], None] | None = None) -> TrainingResult:
    """Train the policy of `config` on the datasets at `roots`, writing the run to `out` (see the module doc).
    Raises DatasetError for bad datasets, encoder runs or run directories, ValueError for bad settings."""
    encoder_run = Path(encoder_run) if encoder_run else None

    def make_job(train_sel, held_sel, torch_device, info):
        per_rank = train_config.batch_size // info.world_size
        samples = PolicySamples(train_sel, config, seed=train_config.seed)
        torch.manual_seed(train_config.seed)
        model = build_policy(config, encoder_run)
        model.set_normalization(normalization_stats(samples))
        model.image.check_input((1, *samples.rgb_size, 3))
        if config.variant.events:
            model.encoder.check_input((1, 6, *samples.event_size))
        model = model.to(torch_device)
        uses_encoder = encoder_run is not None and config.variant.pretrained_encoder

        def describe(start: int) -> str:
            trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
            return (f"policy '{config.variant.name}' ({config.mode}, H={config.horizon}): {trainable / 1e6:.2f}M "
                    f"trainable parameters of {count_parameters(model) / 1e6:.2f}M; {len(samples)} samples from "
                    f"{train_sel.count()} episodes, {held_sel.count()} held out; event volumes "
                    f"{', '.join(sorted({p['voxels'] for p in samples.prepared()}))}")

        def reseed_flow_noise(step: int) -> None:
            torch.manual_seed(int(np.random.SeedSequence([train_config.seed, step, info.rank]).generate_state(1)[0]))

        def evaluate() -> dict:
            held = PolicySamples(held_sel, config, seed=train_config.seed, shuffle=False)
            return evaluate_offline(model, held, per_rank, train_config.eval_batches, torch_device, train_config.seed)

        def headline(report: dict) -> str:
            p, m = report["policy"], report["mean action"]
            return (f"held-out position error {1000 * p['position_m']:.1f} mm vs {1000 * m['position_m']:.1f} mm for "
                    f"the mean action, gripper accuracy {p['gripper_accuracy']:.2f}")

        data = {"encoder_run": os.path.relpath(encoder_run.resolve(), Path(out).resolve()) if uses_encoder else None,
                "rgb_size": list(samples.rgb_size), "event_size": list(samples.event_size)}
        return TrainingJob(kind=RUN_KIND, label=f"trained policy '{config.variant.name}'", unit="samples",
                           model=model, config=config, samples=samples, data=data,
                           prepared=samples.prepared(), forward=lambda ddp, batch, step: ddp(batch, step),
                           describe=describe, evaluate=evaluate, headline=headline, before_step=reseed_flow_noise)

    return train(roots, out, train_config, make_job, device=device, resume=resume, progress=progress, echo=echo)
