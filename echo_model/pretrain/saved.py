"""A finished pretraining run read back: its encoder with the pretraining heads."""
from __future__ import annotations

from pathlib import Path

import torch

from echo_model.config_dicts import from_dict
from echo_model.pretrain.config import PretrainConfig
from echo_model.pretrain.model import EchoPretrainModel
from echo_model.training.checkpoint import load_trained

RUN_KIND = "echo-pretrain"
COMMAND = "echo-train pretrain"


def load_pretrain_model(run: Path | str, device: str | torch.device = "cpu") -> tuple[EchoPretrainModel, int]:
    """The encoder with its pretraining heads from RUN/checkpoint.safetensors, in eval mode, and its step."""
    return load_trained(run, RUN_KIND, lambda config: EchoPretrainModel(from_dict(PretrainConfig, config)), COMMAND,
                        device)
