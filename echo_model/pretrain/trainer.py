"""`echo-train pretrain`: the event encoder's pretraining job for the training engine (echo_model.training.engine).

A pretraining run directory holds, beside the engine's files (run.json, checkpoint.safetensors, metrics.jsonl,
TensorBoard events, heldout.json):

    encoder.safetensors       the encoder alone, with its config (what the policy loads), at every checkpoint
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch

from echo_data.store.errors import DatasetError
from echo_model.config_dicts import to_dict
from echo_model.encoder.model import count_parameters
from echo_model.encoder.weights import save_encoder
from echo_model.pretrain.config import PretrainConfig, PretrainDataConfig
from echo_model.pretrain.heldout import evaluate_pretrain, format_report
from echo_model.pretrain.model import EchoPretrainModel
from echo_model.pretrain.samples import PretrainSamples
from echo_model.pretrain.saved import RUN_KIND
from echo_model.training.config import TrainConfig
from echo_model.training.device import distributed_from_env
from echo_model.training.engine import TrainingJob, TrainingResult, train

def pretrain(roots: list[Path | str], out: Path | str, model_config: PretrainConfig, train_config: TrainConfig,
             data_config: PretrainDataConfig = PretrainDataConfig(), device: str = "auto", resume: bool = False,
             progress: bool = True, echo: Callable[[str], None] | None = None) -> TrainingResult:
    """Pretrain the event encoder on the datasets at `roots`, writing the run to `out`.
    Raises DatasetError for bad datasets or run directories, ValueError for bad settings."""
    world = distributed_from_env().world_size
    per_rank = train_config.batch_size // world
    if train_config.batch_size % world == 0 and per_rank < 2:
        raise ValueError(f"--batch-size {train_config.batch_size} leaves {per_rank} sample(s) per rank; the variance "
                         f"floor needs at least 2 (use --batch-size {2 * world} or more)")

    def make_job(train_sel, held_sel, torch_device, info):
        samples = PretrainSamples(train_sel, data_config, seed=train_config.seed)
        expected = (model_config.teacher_grid ** 2, model_config.teacher_dim)
        if samples.teacher_shape != expected:
            raise DatasetError(train_sel.roots[0],
                               f"teacher features are {samples.teacher_shape}, the model expects {expected}",
                               "cache the teacher with a 16x16 grid and --pca-dim 256, or change the model config")
        torch.manual_seed(train_config.seed)
        model = EchoPretrainModel(model_config).to(torch_device)
        model.encoder.check_input((per_rank, data_config.bins, *samples.event_size))
        enc = model_config.encoder

        def describe(start: int) -> str:
            return (f"encoder: {count_parameters(model.encoder) / 1e6:.2f}M parameters (D={enc.dim}, "
                    f"N={enc.num_tokens} tokens), {model_config.variant} heads: {count_parameters(model) / 1e6:.2f}M "
                    f"in all; {len(samples)} keystep pairs from {train_sel.count()} episodes, {held_sel.count()} held "
                    f"out; event volumes {samples.volume_source}")

        def evaluate() -> dict:
            held = PretrainSamples(held_sel, data_config, seed=train_config.seed, shuffle=False)
            return evaluate_pretrain(model, held, per_rank, train_config.eval_batches, torch_device,
                                     train_config.workers)

        def headline(report: dict) -> str:
            return (f"held-out L_rec {report['model']['rec']:.4f} vs copy {report['copy']['rec']:.4f}, "
                    f"MDC accuracy {report['mdc_accuracy_active']:.3f}")

        return TrainingJob(kind=RUN_KIND, label="pretrained", unit="keystep pairs", model=model, config=model_config,
                           samples=samples, data=to_dict(data_config), prepared=samples.prepared(),
                           forward=lambda ddp, batch, step: ddp(batch), describe=describe, evaluate=evaluate,
                           headline=headline, export=lambda step: save_encoder(Path(out), step, model.encoder))

    return train(roots, out, train_config, make_job, device=device, resume=resume, progress=progress, echo=echo)


def report_table(result: TrainingResult) -> str:
    return format_report(result.report) if result.report is not None else "no held-out episodes (--holdout 0)"
