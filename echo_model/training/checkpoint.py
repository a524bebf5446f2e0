"""Checkpoints of a run directory, in safetensors with the run kind, step and config in the file's metadata.

    RUN/checkpoint.safetensors   weights ("model/<name>") + AdamW state ("optimizer/<param index>/<key>"),
                                 metadata: kind (echo-pretrain / echo-policy), step, config (JSON)

Written to a temporary name and renamed, so a crash leaves the previous checkpoint intact.
"""
from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from echo_data.store.errors import DatasetError
from echo_model.config_dicts import to_dict

CHECKPOINT = "checkpoint.safetensors"


def atomic_save(tensors: dict[str, torch.Tensor], path: Path, metadata: dict[str, str]) -> None:
    """Write a safetensors file under a temporary name and rename it: a kill never leaves a partial checkpoint."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(tmp), metadata=metadata)
    os.replace(tmp, path)


def save_checkpoint(run: Path, step: int, model: torch.nn.Module, optimizer: torch.optim.Optimizer, kind: str,
                    config) -> None:
    """RUN/checkpoint.safetensors for `step` completed optimizer steps."""
    tensors = {f"model/{k}": v for k, v in model.state_dict().items()}
    for index, state in optimizer.state_dict()["state"].items():
        for key, value in state.items():
            tensors[f"optimizer/{index}/{key}"] = value if torch.is_tensor(value) else torch.tensor(value)
    atomic_save(tensors, Path(run) / CHECKPOINT, {"kind": kind, "step": str(step), "config": json.dumps(to_dict(config))})


def _read(path: Path) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    try:
        with safe_open(str(path), "pt") as f:
            meta = f.metadata() or {}
        return meta, load_file(str(path))
    except Exception as exc:  # safetensors raises its own error types for truncated or foreign files
        raise DatasetError(path, f"unreadable checkpoint ({exc})",
                           "delete it to restart the run from scratch, or retrain") from None


def load_checkpoint(run: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer) -> int:
    """Restore model and optimizer from RUN/checkpoint.safetensors in place; returns the step it was saved at."""
    path = Path(run) / CHECKPOINT
    if not path.is_file():
        raise DatasetError(path, "no checkpoint to resume from", "start without --resume, or point --out at the run")
    meta, tensors = _read(path)
    model.load_state_dict({k.removeprefix("model/"): v for k, v in tensors.items() if k.startswith("model/")})
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        if key.startswith("optimizer/"):
            _, index, name = key.split("/", 2)
            state.setdefault(int(index), {})[name] = value
    optimizer.load_state_dict({"state": state, "param_groups": optimizer.state_dict()["param_groups"]})
    return int(meta["step"])


def load_trained(run: Path | str, kind: str, build: Callable[[dict], torch.nn.Module], command: str,
                 device: str | torch.device = "cpu") -> tuple[torch.nn.Module, int]:
    """The model of a run's checkpoint, in eval mode, and its step: build(config dict) makes it, the weights follow.
    DatasetError when there is no checkpoint or it is another kind of run (`command` makes the right one)."""
    path = Path(run) / CHECKPOINT
    if not path.is_file():
        raise DatasetError(path, "no checkpoint", f"train one with {command} --out <run>")
    meta, tensors = _read(path)
    if meta.get("kind") != kind:
        raise DatasetError(path, f"is not a checkpoint of {command} (its kind is {meta.get('kind', 'not recorded')})",
                           f"pass a run directory made by {command}")
    model = build(json.loads(meta["config"]))
    model.load_state_dict({k.removeprefix("model/"): v for k, v in tensors.items() if k.startswith("model/")})
    return model.to(device).eval(), int(meta["step"])
