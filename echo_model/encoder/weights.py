"""The pretrained encoder as the policy loads it: RUN/encoder.safetensors, its config in the file's metadata."""
from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import load_file

from echo_data.store.errors import DatasetError
from echo_model.config_dicts import from_dict, to_dict
from echo_model.encoder.config import EncoderConfig
from echo_model.encoder.model import EventEncoder
from echo_model.training.checkpoint import atomic_save

ENCODER = "encoder.safetensors"


def save_encoder(run: Path, step: int, encoder: EventEncoder) -> None:
    """RUN/encoder.safetensors: the encoder's weights, metadata: its config and the step."""
    atomic_save(encoder.state_dict(), Path(run) / ENCODER,
                {"step": str(step), "config": json.dumps(to_dict(encoder.config))})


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
