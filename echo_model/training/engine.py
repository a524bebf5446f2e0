"""The one training engine behind `echo-train pretrain` and `echo-train policy`: one process, one GPU, CPU, or DDP
under torchrun.

A trainer hands the engine a `TrainingJob` factory (its samples, model, loss, checkpoint contents, held-out report);
the engine does the rest, the same way for both models:

    run directory   RUN/run.json (training_run.run_dir), checkpoint.safetensors every `checkpoint_every` steps and
                    at the end, metrics.jsonl + TensorBoard event files, heldout.json
    device / DDP    torchrun's rank, the device, CPU threads, the process group; rank 0 alone writes files
    resume          reload the checkpoint, drop the metric lines past it, continue the same sample stream
    summary         one line: steps, episodes, samples, first -> last loss, the held-out headline, seconds, where

A killed run loses at most the steps since its last checkpoint; `resume=True` continues it, so an interrupted run
ends where an uninterrupted one would.
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from echo_data.store.errors import DatasetError
from echo_data.loader import EpisodeSelection, split_episodes
from echo_model.config_dicts import to_dict
from echo_model.training.checkpoint import CHECKPOINT, load_checkpoint, save_checkpoint
from echo_model.training.config import TrainConfig
from echo_model.training.device import (Distributed, barrier, cpu_threads, distributed_from_env, process_group,
                                        resolve_device)
from echo_model.training.loop import adamw, format_loss, run_steps
from echo_model.training.metrics import METRICS, trim_metrics
from echo_model.training.run_dir import dataset_refs, prepare_run, write_heldout


@dataclass
class TrainingJob:
    """What a trainer trains. kind: "echo-pretrain" / "echo-policy" (run.json and checkpoints); label: progress bar
    and summary ("pretrained", "trained policy 'full'"); unit: what the samples are ("keystep pairs");
    model: trained through its `optimizer_groups` (the parameters with requires_grad); data: the run.json "data"
    record (sample settings); prepared: per dataset, which prepared arrays (stored voxels, teacher features) the
    samples read; forward(ddp, batch, step) -> (loss, terms); before_step(step) before each forward; export(step)
    writes extra files after each checkpoint; evaluate() -> the held-out report; headline(report) -> its summary
    clause; describe(start) -> the line printed before training."""

    kind: str
    label: str
    unit: str
    model: torch.nn.Module
    config: object
    samples: torch.utils.data.Dataset
    data: dict
    prepared: list[dict]
    forward: Callable
    describe: Callable[[int], str]
    evaluate: Callable[[], dict] | None = None
    headline: Callable[[dict], str] | None = None
    before_step: Callable[[int], None] | None = None
    export: Callable[[int], None] | None = None


@dataclass
class TrainingResult:
    """What a finished run returns (on every rank): the trained model, steps done, last loss, held-out report (None
    without held-out episodes, and on ranks other than 0), seconds, the one-line summary."""

    model: torch.nn.Module
    step: int
    loss: float
    report: dict | None
    seconds: float
    summary: str


JobFactory = Callable[[EpisodeSelection, EpisodeSelection, torch.device, Distributed], TrainingJob]


def train(roots: list[Path | str], out: Path | str, train_config: TrainConfig, make_job: JobFactory,
          device: str = "auto", resume: bool = False, progress: bool = True,
          echo: Callable[[str], None] | None = None) -> TrainingResult:
    """Train the job `make_job(train episodes, held-out episodes, device, ranks)` builds on the datasets at `roots`,
    writing the run to `out` (see the module doc). echo: called on rank 0 with the job's description once the
    inputs are checked. Raises DatasetError for bad datasets or run directories, ValueError for bad settings."""
    started = time.perf_counter()
    info = distributed_from_env()
    if train_config.batch_size % info.world_size:
        raise ValueError(f"--batch-size {train_config.batch_size} is not divisible by the {info.world_size} ranks")
    torch_device = resolve_device(device, info)
    out = Path(out)
    with process_group(info, torch_device):
        roots = [Path(r) for r in roots]
        for root in roots:
            if not root.is_dir():
                raise DatasetError(root, "no such dataset directory", "pass directories made by echo-data generate")
        if torch_device.type == "cpu":
            torch.set_num_threads(cpu_threads(train_config, info))
        train_sel, held_sel = split_episodes(roots, train_config.holdout)
        job = make_job(train_sel, held_sel, torch_device, info)
        optimizer = adamw(job.model, train_config)
        record = json.loads(json.dumps({  # tuples as lists, as read back from run.json
            "kind": job.kind,
            "datasets": dataset_refs(roots, out),
            "train_episodes": [list(e) for e in train_sel.episodes],
            "heldout_episodes": [list(e) for e in held_sel.episodes],
            "model": to_dict(job.config),
            "data": job.data,
            "prepared": job.prepared,  # not compared on resume: stored and computed volumes are the same values
            "train": to_dict(train_config),
        }))

        def save(step: int) -> None:
            save_checkpoint(out, step, job.model, optimizer, job.kind, job.config)
            if job.export is not None:
                job.export(step)

        if info.main:
            prepare_run(out, record, resume, type(job.config))
        barrier(info)
        start = load_checkpoint(out, job.model, optimizer) if resume and (out / CHECKPOINT).is_file() else 0
        if info.main and resume:
            trim_metrics(out / METRICS, start)
        if info.main and echo is not None:
            echo(job.describe(start) + f"; {'resuming at step ' + str(start) if start else 'from scratch'} on "
                 f"{torch_device} x{info.world_size}")

        step, first_loss, loss_value = run_steps(
            job.model, optimizer, job.samples, [p for g in optimizer.param_groups for p in g["params"]], train_config,
            info, torch_device, start, out, desc=job.label, progress=progress, started=started, forward=job.forward,
            save=save, before_step=job.before_step)

        report = None
        if info.main:
            if step == start and not (out / CHECKPOINT).is_file():
                save(step)
            if job.evaluate is not None and held_sel.count():
                report = job.evaluate()
                write_heldout(out, report)
        barrier(info)
    seconds = time.perf_counter() - started
    summary = (f"{job.label} {step - start} steps (to step {step}) on {train_sel.count()} episodes, "
               f"{len(job.samples)} {job.unit}, loss {format_loss(first_loss)} -> {format_loss(loss_value)}")
    if report is not None and job.headline is not None:
        summary += "; " + job.headline(report)
    summary += f"; {seconds:.0f} s; run in {out}"
    return TrainingResult(job.model, step, loss_value, report, seconds, summary)
