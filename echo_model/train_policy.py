"""The policy training loop behind `echo-train policy`, on the conventions of pretraining (echo_model.train).

A policy run directory holds:

    run.json                  datasets, train / held-out episodes, the encoder run, the policy and train configs
    checkpoint.safetensors    weights (normalisation statistics included) + AdamW state, metadata: step, policy
                              config; every `checkpoint_every` steps and at the end (resume, and what echo-eval loads)
    metrics.jsonl             one line per logged step: loss terms, action weight w(step), lr, samples/s
    heldout.json              the held-out report: sampled actions against the demonstrations, and against the
                              mean action (the trivial baseline)

A killed run loses at most the steps since its last checkpoint; `resume=True` reloads it and continues the same
sample stream and the same flow-matching noise (torch's generator is reseeded from (seed, step, rank) every step),
so a resumed run ends where an uninterrupted one would. DDP under torchrun as in pretraining; rank 0 writes files.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.distributed as dist
from safetensors import safe_open
from safetensors.torch import load_file
from torch.utils.data import DataLoader

from echo_data.store import DatasetError
from echo_model.checkpoint import CHECKPOINT, atomic_save, load_encoder
from echo_model.config import TrainConfig, from_dict, to_dict
from echo_model.data import StreamBatches, split_episodes
from echo_model.encoder import count_parameters
from echo_model.evaluate_pretrain import batch_to_device
from echo_model.policy import EchoPolicy
from echo_model.policy_config import PolicyConfig, policy_config
from echo_model.policy_data import PolicySamples, normalization_stats, rot6d_to_matrix
from echo_model.train import (Distributed, adamw, cpu_threads, distributed_from_env, finish_run, format_loss,
                              open_run, resolve_device, run_steps)

RUN_KIND = "echo-policy"


# ----------------------------------------------------------------------------------------------- checkpoints


def save_policy(run: Path, step: int, model: EchoPolicy, optimizer: torch.optim.Optimizer) -> None:
    """RUN/checkpoint.safetensors for `step` completed steps: model/<name>, optimizer/<index>/<key>, the config."""
    tensors = {f"model/{k}": v for k, v in model.state_dict().items()}
    for index, state in optimizer.state_dict()["state"].items():
        for key, value in state.items():
            tensors[f"optimizer/{index}/{key}"] = value if torch.is_tensor(value) else torch.tensor(value)
    meta = {"kind": RUN_KIND, "step": str(step), "config": json.dumps(to_dict(model.config))}
    atomic_save(tensors, Path(run) / CHECKPOINT, meta)


def load_policy(run: Path | str, device: str | torch.device = "cpu") -> tuple[EchoPolicy, int]:
    """The trained policy of a run directory, in eval mode, and its step. DatasetError if it is not a policy run."""
    path = Path(run) / CHECKPOINT
    if not path.is_file():
        raise DatasetError(path, "no policy checkpoint", "train one with echo-train policy --out <run>")
    try:
        with safe_open(str(path), "pt") as f:
            meta = f.metadata() or {}
    except Exception as exc:  # safetensors raises its own error types for truncated or foreign files
        raise DatasetError(path, f"unreadable checkpoint ({exc})", "retrain or resume the run") from None
    if meta.get("kind") != RUN_KIND:
        raise DatasetError(path, "is not a policy checkpoint (an encoder pretraining run?)",
                           "pass a run directory made by echo-train policy")
    model = EchoPolicy(from_dict(PolicyConfig, json.loads(meta["config"])))
    tensors = load_file(str(path))
    model.load_state_dict({k.removeprefix("model/"): v for k, v in tensors.items() if k.startswith("model/")})
    return model.to(device).eval(), int(meta["step"])


# ----------------------------------------------------------------------------------------------- held-out report


@torch.no_grad()
def evaluate_offline(model: EchoPolicy, samples: PolicySamples, batch_size: int, max_batches: int,
                     device: torch.device, seed: int = 0) -> dict:
    """Sampled actions on held-out samples (in order) against the demonstrated ones, and the mean action against
    them. Returns samples, and per method ("policy", "mean action") the mean position error (m), rotation error
    (deg) and gripper-command accuracy, over all H steps."""
    was_training = model.training
    model.eval()
    n_batches = max(1, min(max_batches, len(samples) // batch_size))
    loader = DataLoader(samples, batch_sampler=StreamBatches(min(batch_size, len(samples)), 0, n_batches))
    generator = torch.Generator(device=device).manual_seed(seed)
    errors = {"policy": [], "mean action": []}
    for batch in loader:
        batch = batch_to_device(batch, device)
        truth = batch["actions"]
        noise = torch.randn(truth.shape, generator=generator, device=device)
        predicted = model.sample_actions(batch, noise=noise)
        errors["policy"].append(_action_errors(predicted, truth))
        errors["mean action"].append(_action_errors(model.action_mean.expand_as(truth), truth))
    model.train(was_training)
    report = {"samples": int(sum(len(e["position_m"]) for e in errors["policy"]))}
    for method, parts in errors.items():
        report[method] = {k: float(np.mean(np.concatenate([p[k] for p in parts]))) for k in parts[0]}
    return report


def _action_errors(predicted: torch.Tensor, truth: torch.Tensor) -> dict[str, np.ndarray]:
    p, t = predicted.reshape(-1, predicted.shape[-1]).cpu().double().numpy(), truth.reshape(-1, truth.shape[-1]).cpu().double().numpy()
    relative = np.einsum("nji,njk->nik", rot6d_to_matrix(p[:, 3:9]), rot6d_to_matrix(t[:, 3:9]))
    angle = np.degrees(np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    return {"position_m": np.linalg.norm(p[:, :3] - t[:, :3], axis=1), "rotation_deg": angle,
            "gripper_accuracy": ((p[:, 9] > 0) == (t[:, 9] > 0)).astype(np.float64)}


def format_offline(report: dict) -> str:
    lines = [f"held-out samples: {report['samples']}", "", "| prediction | position error (mm) | rotation error (deg) "
             "| gripper accuracy |", "|---|---|---|---|"]
    for method in ("policy", "mean action"):
        r = report[method]
        lines.append(f"| {method} | {1000 * r['position_m']:.1f} | {r['rotation_deg']:.1f} | {r['gripper_accuracy']:.3f} |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------- training


@dataclass
class PolicyResult:
    """What a finished run returns (on every rank); report is None without held-out episodes and off rank 0."""

    model: EchoPolicy
    step: int
    loss: float
    report: dict | None
    seconds: float
    summary: str


def run_config(preset: str, variant: str, mode: str, encoder_run: Path | str | None,
               dense_keysteps: bool = False) -> PolicyConfig:
    """The policy config of a training run: the preset with the variant and mode, and the encoder architecture of
    `encoder_run` when one is given (the rows of Table I then share it, pretrained or not)."""
    encoder = load_encoder(encoder_run).config if encoder_run is not None else None
    config = policy_config(preset, variant, mode, encoder=encoder, dense_keysteps=dense_keysteps)
    if config.variant.pretrained_encoder and encoder_run is None:
        raise ValueError(f"--encoder: variant {variant!r} starts from a pretrained encoder; pass the run directory "
                         f"of echo-train pretrain")
    return config


def build_policy(config: PolicyConfig, encoder_run: Path | None) -> EchoPolicy:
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
                 progress: bool = True, echo: Callable[[str], None] | None = None) -> PolicyResult:
    """Train the policy of `config` on the datasets at `roots`, writing the run to `out` (see the module doc).

    Raises DatasetError for bad datasets, encoder runs or run directories, ValueError for bad settings.
    """
    started = time.perf_counter()
    info = distributed_from_env()
    if train_config.batch_size % info.world_size:
        raise ValueError(f"--batch-size {train_config.batch_size} is not divisible by the {info.world_size} ranks")
    torch_device = resolve_device(device, info)
    owns_group = info.world_size > 1 and not dist.is_initialized()
    if owns_group:
        if torch_device.type == "cuda":
            torch.cuda.set_device(torch_device)
        dist.init_process_group("nccl" if torch_device.type == "cuda" else "gloo")
    try:
        return _train(roots, Path(out), config, train_config, Path(encoder_run) if encoder_run else None,
                      torch_device, info, resume, progress, echo, started)
    finally:
        if owns_group:
            dist.destroy_process_group()


def _train(roots, out: Path, config: PolicyConfig, train_config: TrainConfig, encoder_run: Path | None,
           torch_device: torch.device, info: Distributed, resume: bool, progress: bool,
           echo: Callable[[str], None] | None, started: float) -> PolicyResult:
    per_rank = train_config.batch_size // info.world_size
    roots = [Path(r) for r in roots]
    for root in roots:
        if not root.is_dir():
            raise DatasetError(root, "no such dataset directory", "pass directories made by echo-data generate")
    if torch_device.type == "cpu":
        torch.set_num_threads(cpu_threads(train_config, info))
    train_sel, held_sel = split_episodes(roots, train_config.holdout)
    train_samples = PolicySamples(train_sel, config, seed=train_config.seed)

    torch.manual_seed(train_config.seed)
    model = build_policy(config, encoder_run)
    model.set_normalization(normalization_stats(train_samples))
    model.image.check_input((1, *train_samples.rgb_size, 3))
    if config.variant.events:
        model.encoder.check_input((1, 6, *train_samples.event_size))
    model = model.to(torch_device)
    params = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    optimizer = adamw(params, train_config)

    record = json.loads(json.dumps({  # tuples as lists, as read back from run.json
        "kind": RUN_KIND,
        "datasets": [str(r.resolve()) for r in roots],
        "train_episodes": [list(e) for e in train_sel.episodes],
        "heldout_episodes": [list(e) for e in held_sel.episodes],
        "model": to_dict(config),
        "data": {"encoder_run": str(encoder_run.resolve()) if encoder_run and config.variant.pretrained_encoder
                 else None, "rgb_size": list(train_samples.rgb_size), "event_size": list(train_samples.event_size)},
        "train": to_dict(train_config),
    }))
    start = open_run(out, record, resume, model, optimizer, info)
    if info.main and echo is not None:
        trainable = sum(p.numel() for _, p in params)
        echo(f"policy '{config.variant.name}' ({config.mode}, H={config.horizon}): {trainable / 1e6:.2f}M trainable "
             f"parameters of {count_parameters(model) / 1e6:.2f}M; {len(train_samples)} samples from "
             f"{train_sel.count()} episodes, {held_sel.count()} held out; "
             f"{'resuming at step ' + str(start) if start else 'from scratch'} on {torch_device} x{info.world_size}")

    def reseed_flow_noise(step: int) -> None:
        torch.manual_seed(int(np.random.SeedSequence([train_config.seed, step, info.rank]).generate_state(1)[0]))

    step, first_loss, loss_value = run_steps(
        model, optimizer, train_samples, (p for _, p in params), train_config, info, torch_device, start, out,
        desc=f"policy {config.variant.name}", progress=progress, started=started,
        forward=lambda ddp, batch, step: ddp(batch, step), save=lambda step: save_policy(out, step, model, optimizer),
        before_step=reseed_flow_noise)

    def evaluate_heldout() -> dict:
        held = PolicySamples(held_sel, config, seed=train_config.seed, shuffle=False)
        return evaluate_offline(model, held, per_rank, train_config.eval_batches, torch_device, train_config.seed)

    report = finish_run(info, out, step, start, save=lambda step: save_policy(out, step, model, optimizer),
                        evaluate=evaluate_heldout if held_sel.count() else None)
    seconds = time.perf_counter() - started
    summary = (f"trained policy '{config.variant.name}' {step - start} steps (to step {step}) on "
               f"{train_sel.count()} episodes, {len(train_samples)} samples, loss {format_loss(first_loss)} -> "
               f"{format_loss(loss_value)}")
    if report is not None:
        p, m = report["policy"], report["mean action"]
        summary += (f"; held-out position error {1000 * p['position_m']:.1f} mm vs {1000 * m['position_m']:.1f} mm "
                    f"for the mean action, gripper accuracy {p['gripper_accuracy']:.2f}")
    summary += f"; {seconds:.0f} s; run in {out}"
    return PolicyResult(model, step, loss_value, report, seconds, summary)

