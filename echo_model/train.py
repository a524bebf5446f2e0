"""The pretraining loop behind `echo-train pretrain`: one process, one GPU, CPU, or DDP under torchrun.

A run directory holds:

    run.json                  what the run is: datasets, train / held-out episodes, model, data and train configs
    checkpoint.safetensors    weights + optimizer state every `checkpoint_every` steps and at the end (resume)
    encoder.safetensors       the encoder alone, with its config (what the policy loads)
    metrics.jsonl             one line per logged step: loss terms, lr, samples/s
    heldout.json              the held-out report at the end (see evaluate_pretrain)

A killed run loses at most the steps since its last checkpoint; `resume=True` reloads it, drops the metric
lines past it and continues the same sample stream, so an interrupted run ends where an uninterrupted one would.
Under torchrun (WORLD_SIZE > 1) every rank trains on its slice of each global batch with DDP (gloo on CPU,
nccl on GPU); rank 0 alone writes files.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader
from tqdm import tqdm

from echo_data.store import DatasetError
from echo_model.checkpoint import CHECKPOINT, HELDOUT, METRICS, RUN_JSON, load_checkpoint, save_checkpoint
from echo_model.config import PretrainConfig, PretrainDataConfig, TrainConfig, to_dict
from echo_model.data import PretrainSamples, StreamBatches, split_episodes
from echo_model.encoder import count_parameters
from echo_model.evaluate_pretrain import batch_to_device, evaluate_pretrain, format_report
from echo_model.pretrain import EchoPretrainModel

# TrainConfig fields a resumed run may change: they do not alter the samples or the updates of past steps.
RESUMABLE_CHANGES = ("steps", "workers", "threads", "log_every", "checkpoint_every", "eval_batches")


@dataclass
class PretrainResult:
    """What a finished run returns (on every rank): the trained model, steps done, last loss, held-out report
    (None without held-out episodes, and on ranks other than 0)."""

    model: EchoPretrainModel
    step: int
    loss: float
    report: dict | None
    seconds: float
    summary: str


@dataclass(frozen=True)
class Distributed:
    rank: int
    world_size: int
    local_rank: int

    @property
    def main(self) -> bool:
        return self.rank == 0


def distributed_from_env() -> Distributed:
    """Rank and world size as torchrun sets them; a plain process is rank 0 of 1."""
    env = os.environ
    return Distributed(int(env.get("RANK", 0)), int(env.get("WORLD_SIZE", 1)), int(env.get("LOCAL_RANK", 0)))


def resolve_device(device: str, dist_info: Distributed) -> torch.device:
    """'auto' -> cuda (this rank's GPU) when available, else cpu; 'cpu', 'cuda', 'cuda:N' as given."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ValueError(f"--device {device}: CUDA is not available to this torch ({torch.__version__}); "
                             f"use --device cpu")
        if device == "cuda":
            device = f"cuda:{dist_info.local_rank}"
    elif device != "cpu":
        raise ValueError(f"unknown --device {device!r}; use auto, cpu, cuda or cuda:N")
    return torch.device(device)


def cpu_threads(config: TrainConfig, dist_info: Distributed) -> int:
    """Intra-op threads of one training process on CPU. Oversubscribed cores stall torch's thread pool, so the
    default leaves a core to each loader worker."""
    if config.threads:
        return config.threads
    return max(1, (os.cpu_count() or 1) // dist_info.world_size - config.workers)


def learning_rate(step: int, config: TrainConfig) -> float:
    """Linear warmup to `lr` over `warmup_steps`, then constant (so a run can be extended on resume)."""
    return config.lr * min(1.0, (step + 1) / max(1, config.warmup_steps))


def _run_record(roots: list[Path], train_sel, held_sel, model_cfg: PretrainConfig, data_cfg: PretrainDataConfig,
                train_cfg: TrainConfig) -> dict:
    record = {
        "kind": "echo-pretrain",
        "datasets": [str(Path(r).resolve()) for r in roots],
        "train_episodes": [list(e) for e in train_sel.episodes],
        "heldout_episodes": [list(e) for e in held_sel.episodes],
        "model": to_dict(model_cfg),
        "data": to_dict(data_cfg),
        "train": to_dict(train_cfg),
    }
    return json.loads(json.dumps(record))  # tuples as lists, as read back from run.json


def _check_resumable(path: Path, old: dict, new: dict) -> None:
    """DatasetError naming what differs when a run is resumed with other settings or other data."""
    changed = [k for k in ("datasets", "train_episodes", "heldout_episodes", "model", "data") if old.get(k) != new[k]]
    changed += [f"train.{k}" for k, v in new["train"].items()
                if k not in RESUMABLE_CHANGES and old.get("train", {}).get(k) != v]
    if changed:
        raise DatasetError(path, f"the run was made with other settings ({', '.join(changed)} differ)",
                           "resume with the original flags and datasets, or pass another --out for a new run")


def _prepare_run(out: Path, record: dict, resume: bool) -> None:
    """Create the run directory and write `record` as its run.json; a directory holding a run is continued only with
    `resume`, and only if `record` matches it. Raises DatasetError naming the directory."""
    run_json = out / RUN_JSON
    if out.exists() and not out.is_dir():
        raise DatasetError(out, "is a file, not a run directory", "pass a directory to --out")
    if run_json.is_file():
        if not resume:
            raise DatasetError(out, "already holds a run", "pass --resume to continue it, or choose another --out")
        _check_resumable(run_json, json.loads(run_json.read_text()), record)
    elif out.exists() and any(out.iterdir()):
        raise DatasetError(out, f"is not empty and has no {RUN_JSON}, so it is not a run directory",
                           "choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    tmp = run_json.with_name(f".{RUN_JSON}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    os.replace(tmp, run_json)


def _trim_metrics(path: Path, last_step: int) -> None:
    """Keep the metric lines of steps <= last_step: those past the checkpoint are recomputed on resume."""
    if not path.is_file():
        return
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    kept = []
    for ln in lines:
        try:
            if json.loads(ln)["step"] <= last_step:
                kept.append(ln)
        except (json.JSONDecodeError, KeyError):  # a line cut short by a crash
            break
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text("".join(ln + "\n" for ln in kept))
    os.replace(tmp, path)


def pretrain(roots: list[Path | str], out: Path | str, model_config: PretrainConfig, train_config: TrainConfig,
             data_config: PretrainDataConfig = PretrainDataConfig(), device: str = "auto", resume: bool = False,
             progress: bool = True, echo: Callable[[str], None] | None = None) -> PretrainResult:
    """Pretrain the event encoder on the datasets at `roots`, writing the run to `out` (see the module doc).

    echo: called on rank 0 with a one-line description of the run once the inputs are checked.
    Raises DatasetError for bad datasets or run directories, ValueError for bad settings.
    """
    started = time.perf_counter()
    info = distributed_from_env()
    if train_config.batch_size % info.world_size:
        raise ValueError(f"--batch-size {train_config.batch_size} is not divisible by the {info.world_size} ranks")
    per_rank = train_config.batch_size // info.world_size
    if per_rank < 2:
        raise ValueError(f"--batch-size {train_config.batch_size} leaves {per_rank} sample(s) per rank; the variance "
                         f"floor needs at least 2 (use --batch-size {2 * info.world_size} or more)")
    torch_device = resolve_device(device, info)
    if torch_device.type == "cpu":
        torch.set_num_threads(cpu_threads(train_config, info))
    owns_group = info.world_size > 1 and not dist.is_initialized()
    if owns_group:
        if torch_device.type == "cuda":
            torch.cuda.set_device(torch_device)
        dist.init_process_group("nccl" if torch_device.type == "cuda" else "gloo")
    try:
        return _pretrain(roots, Path(out), model_config, train_config, data_config, torch_device, info, resume,
                         progress, echo, started)
    finally:
        if owns_group:
            dist.destroy_process_group()


def _pretrain(roots, out: Path, model_config: PretrainConfig, train_config: TrainConfig,
              data_config: PretrainDataConfig, torch_device: torch.device, info: Distributed, resume: bool,
              progress: bool, echo: Callable[[str], None] | None, started: float) -> PretrainResult:
    per_rank = train_config.batch_size // info.world_size
    roots = [Path(r) for r in roots]
    for root in roots:
        if not root.is_dir():
            raise DatasetError(root, "no such dataset directory", "pass directories made by echo-data generate")
    train_sel, held_sel = split_episodes(roots, train_config.holdout)
    train_samples = PretrainSamples(train_sel, data_config, seed=train_config.seed)
    expected = (model_config.teacher_grid ** 2, model_config.teacher_dim)
    if train_samples.teacher_shape != expected:
        raise DatasetError(roots[0],
                           f"teacher features are {train_samples.teacher_shape}, the model expects {expected}",
                           "cache the teacher with a 16x16 grid and --pca-dim 256, or change the model config")

    torch.manual_seed(train_config.seed)
    model = EchoPretrainModel(model_config).to(torch_device)
    model.encoder.check_input((per_rank, data_config.bins, *train_samples.event_size))
    optimizer = adamw(list(model.named_parameters()), train_config)

    record = _run_record(roots, train_sel, held_sel, model_config, data_config, train_config)
    start = open_run(out, record, resume, model, optimizer, info)
    if info.main and echo is not None:
        enc = model_config.encoder
        echo(f"encoder: {count_parameters(model.encoder) / 1e6:.2f}M parameters (D={enc.dim}, N={enc.num_tokens} "
             f"tokens), {model_config.branches} heads: {count_parameters(model) / 1e6:.2f}M in all; "
             f"{len(train_samples)} keystep pairs from {train_sel.count()} episodes, {held_sel.count()} held out; "
             f"{'resuming at step ' + str(start) if start else 'from scratch'} on {torch_device} x{info.world_size}")

    step, first_loss, loss_value = run_steps(
        model, optimizer, train_samples, model.parameters(), train_config, info, torch_device, start, out,
        desc="pretrain", progress=progress, started=started,
        forward=lambda ddp, batch, step: ddp(batch),
        save=lambda step: save_checkpoint(out, step, model, optimizer, model_config))

    def evaluate_heldout() -> dict:
        held_samples = PretrainSamples(held_sel, data_config, seed=train_config.seed, shuffle=False)
        return evaluate_pretrain(model, held_samples, per_rank, train_config.eval_batches, torch_device,
                                 train_config.workers)

    report = finish_run(info, out, step, start, save=lambda step: save_checkpoint(out, step, model, optimizer,
                                                                                  model_config),
                        evaluate=evaluate_heldout if held_sel.count() else None)
    seconds = time.perf_counter() - started
    summary = (f"pretrained {step - start} steps (to step {step}) on {train_sel.count()} episodes, "
               f"{len(train_samples)} keystep pairs, loss {format_loss(first_loss)} -> {format_loss(loss_value)}")
    if report is not None:
        summary += (f"; held-out L_rec {report['model']['rec']:.4f} vs copy {report['copy']['rec']:.4f}, "
                    f"MDC accuracy {report['mdc_accuracy_active']:.3f}")
    summary += f"; {seconds:.0f} s; run in {out}"
    return PretrainResult(model, step, loss_value, report, seconds, summary)


def report_table(result: PretrainResult) -> str:
    return format_report(result.report) if result.report is not None else "no held-out episodes (--holdout 0)"


def format_loss(value: float | None) -> str:
    return "n/a" if value is None or math.isnan(value) else f"{value:.4f}"


def _mean_over_ranks(terms: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The loss terms averaged over ranks (for logging; the gradients are already averaged by DDP)."""
    values = torch.stack([v.float() for v in terms.values()])
    dist.all_reduce(values)
    return dict(zip(terms, values / dist.get_world_size()))


def _barrier(info: Distributed) -> None:
    """Wait for every DDP rank (nothing to wait for in a single process)."""
    if info.world_size > 1:
        dist.barrier()


def adamw(named_params: list[tuple[str, torch.nn.Parameter]], config: TrainConfig) -> torch.optim.AdamW:
    """AdamW over (name, parameter) pairs; biases, norms (ndim < 2) and learned positions (names ending in "pos") get
    no weight decay."""
    decay = [p for n, p in named_params if p.ndim >= 2 and not n.endswith("pos")]
    no_decay = [p for n, p in named_params if p.ndim < 2 or n.endswith("pos")]
    return torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                              {"params": no_decay, "weight_decay": 0.0}], lr=config.lr)


def open_run(out: Path, record: dict, resume: bool, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
             info: Distributed) -> int:
    """Create (or, with `resume`, check and continue) the run directory on rank 0, load its checkpoint into every
    rank and drop metric lines past it; returns the step to start from."""
    if info.main:
        _prepare_run(out, record, resume)
    _barrier(info)
    start = load_checkpoint(out, model, optimizer) if resume and (out / CHECKPOINT).is_file() else 0
    if info.main and resume:
        _trim_metrics(out / METRICS, start)
    return start


def finish_run(info: Distributed, out: Path, step: int, start: int, save: Callable[[int], None],
               evaluate: Callable[[], dict] | None) -> dict | None:
    """After the last step: rank 0 saves a checkpoint if the run wrote none, and writes `evaluate()`'s held-out
    report to heldout.json (None without held-out episodes); every rank waits for it."""
    report = None
    if info.main:
        if step == start and not (out / CHECKPOINT).is_file():
            save(step)
        if evaluate is not None:
            report = evaluate()
            (out / HELDOUT).write_text(json.dumps(report, indent=2) + "\n")
    _barrier(info)
    return report


def run_steps(model: torch.nn.Module, optimizer: torch.optim.Optimizer, samples, clip_params, train_config: TrainConfig,
              info: "Distributed", torch_device: torch.device, start: int, out: Path, desc: str, progress: bool,
              started: float, forward: Callable, save: Callable[[int], None],
              before_step: Callable[[int], None] | None = None) -> tuple[int, float | None, float]:
    """The optimisation loop shared by every trainer: steps start..train_config.steps over the sample stream.

    forward(ddp_model, batch, step) -> (loss, terms with "loss"); save(step) writes a checkpoint (main rank only);
    before_step(step) runs before each forward (e.g. to reseed noise). Returns (step, first loss, last loss).
    """
    per_rank = train_config.batch_size // info.world_size
    ddp = DistributedDataParallel(model) if info.world_size > 1 else model
    loader = DataLoader(samples, batch_sampler=StreamBatches(per_rank, start, train_config.steps, info.rank,
                                                             info.world_size),
                        num_workers=train_config.workers, pin_memory=torch_device.type == "cuda")
    amp = torch.autocast("cuda", dtype=torch.bfloat16) if torch_device.type == "cuda" else contextlib.nullcontext()
    bar = tqdm(total=train_config.steps, initial=start, desc=desc, unit="step", disable=not (progress and info.main))
    metrics_file = open(out / METRICS, "a") if info.main else None
    clip_params = list(clip_params)
    step, loss_value, first_loss, tick = start, math.nan, None, time.perf_counter()
    try:
        model.train()
        for batch in loader:
            lr = learning_rate(step, train_config)
            for group in optimizer.param_groups:
                group["lr"] = lr
            batch = batch_to_device(batch, torch_device)
            if before_step is not None:
                before_step(step)
            with amp:
                loss, terms = forward(ddp, batch, step)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(clip_params, train_config.grad_clip)
            optimizer.step()
            step += 1
            if info.world_size > 1:
                terms = _mean_over_ranks(terms)
            loss_value = float(terms["loss"])
            first_loss = loss_value if first_loss is None else first_loss
            if not math.isfinite(loss_value):
                raise FloatingPointError(f"loss became {loss_value} at step {step}; lower --lr")
            now = time.perf_counter()
            if metrics_file is not None and step % train_config.log_every == 0:
                line = {"step": step, **{k: float(v) for k, v in terms.items()}, "lr": lr,
                        "samples_per_s": train_config.batch_size / max(now - tick, 1e-9), "time_s": now - started}
                metrics_file.write(json.dumps(line) + "\n")
                metrics_file.flush()
            tick = now
            bar.update(1)
            bar.set_postfix(loss=f"{loss_value:.4f}")
            if info.main and (step % train_config.checkpoint_every == 0 or step == train_config.steps):
                save(step)
    finally:
        bar.close()
        if metrics_file is not None:
            metrics_file.close()
    return step, first_loss, loss_value
