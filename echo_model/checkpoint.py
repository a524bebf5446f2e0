"""The files of a pretraining run directory; checkpoints in safetensors with the config in the file's metadata.

    RUN/checkpoint.safetensors   model weights ("model/<name>") + AdamW state ("optimizer/<param index>/<key>"),
                                 metadata: step, model config (JSON); what --resume reads
    RUN/encoder.safetensors      the event encoder alone, metadata: encoder config, step; what the policy loads

Both are written to a temporary name and renamed, so a crash leaves the previous checkpoint intact.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from echo_data.store import DatasetError
from echo_model.config import EncoderConfig, PretrainConfig, from_dict, to_dict
from echo_model.encoder import EventEncoder
from echo_model.pretrain import EchoPretrainModel

CHECKPOINT = "checkpoint.safetensors"
ENCODER = "encoder.safetensors"
RUN_JSON = "run.json"  # datasets, train / held-out episodes and every config of the run
METRICS = "metrics.jsonl"  # one line per logged step
HELDOUT = "heldout.json"  # the held-out report


def atomic_save(tensors: dict[str, torch.Tensor], path: Path, metadata: dict[str, str]) -> None:
    """Write a safetensors file under a temporary name and rename it: a kill never leaves a partial checkpoint."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(tmp), metadata=metadata)
    os.replace(tmp, path)


def save_checkpoint(run: Path, step: int, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                    config: PretrainConfig) -> None:
    """Write RUN/checkpoint.safetensors and RUN/encoder.safetensors for `step` completed optimizer steps."""
    run = Path(run)
    tensors = {f"model/{k}": v for k, v in model.state_dict().items()}
    for index, state in optimizer.state_dict()["state"].items():
        for key, value in state.items():
            tensors[f"optimizer/{index}/{key}"] = value if torch.is_tensor(value) else torch.tensor(value)
    meta = {"step": str(step), "config": json.dumps(to_dict(config))}
    atomic_save(tensors, run / CHECKPOINT, meta)
    encoder = {k.removeprefix("encoder."): v for k, v in model.state_dict().items() if k.startswith("encoder.")}
    atomic_save(encoder, run / ENCODER, {"step": str(step), "config": json.dumps(to_dict(config.encoder))})


def load_checkpoint(run: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer) -> int:
    """Restore model and optimizer from RUN/checkpoint.safetensors in place; returns the step it was saved at."""
    path = Path(run) / CHECKPOINT
    if not path.is_file():
        raise DatasetError(path, "no checkpoint to resume from", "start without --resume, or point --out at the run")
    try:
        with safe_open(str(path), "pt") as f:
            step = int(f.metadata()["step"])
        tensors = load_file(str(path))
    except Exception as exc:  # safetensors raises its own error types for truncated or foreign files
        raise DatasetError(path, f"unreadable checkpoint ({exc})",
                           "delete it to restart the run from scratch") from None
    model.load_state_dict({k.removeprefix("model/"): v for k, v in tensors.items() if k.startswith("model/")})
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        if key.startswith("optimizer/"):
            _, index, name = key.split("/", 2)
            state.setdefault(int(index), {})[name] = value
    optimizer.load_state_dict({"state": state, "param_groups": optimizer.state_dict()["param_groups"]})
    return step


def load_pretrain_model(run: Path | str, device: str | torch.device = "cpu") -> tuple[EchoPretrainModel, int]:
    """The encoder with its pretraining heads from RUN/checkpoint.safetensors, in eval mode, and its step."""
    path = Path(run) / CHECKPOINT
    if not path.is_file():
        raise DatasetError(path, "no checkpoint", "run echo-train pretrain --out <run> first")
    with safe_open(str(path), "pt") as f:
        meta = f.metadata()
    model = EchoPretrainModel(from_dict(PretrainConfig, json.loads(meta["config"])))
    tensors = load_file(str(path))
    model.load_state_dict({k.removeprefix("model/"): v for k, v in tensors.items() if k.startswith("model/")})
    return model.to(device).eval(), int(meta["step"])


def load_encoder(path: Path | str, device: str | torch.device = "cpu") -> EventEncoder:
    """The pretrained event encoder from RUN/encoder.safetensors (or the file itself), in eval mode."""
    path = Path(path)
    file = path / ENCODER if path.is_dir() else path
    if not file.is_file():
        raise DatasetError(file, "no pretrained encoder", "run echo-train pretrain --out <run> first")
    with safe_open(str(file), "pt") as f:
        config = from_dict(EncoderConfig, json.loads(f.metadata()["config"]))
    encoder = EventEncoder(config)
    encoder.load_state_dict(load_file(str(file)))
    return encoder.to(device).eval()
