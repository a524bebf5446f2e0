"""A finished policy run read back: the trained policy of its checkpoint (what echo-eval loads)."""
from __future__ import annotations

from pathlib import Path

import torch

from echo_model.config_dicts import from_dict
from echo_model.policy.config import PolicyConfig
from echo_model.policy.model import EchoPolicy
from echo_model.training.checkpoint import load_trained

RUN_KIND = "echo-policy"
COMMAND = "echo-train policy"


def load_policy(run: Path | str, device: str | torch.device = "cpu") -> tuple[EchoPolicy, int]:
    """The trained policy of a run directory, in eval mode, and its step. DatasetError if it is not a policy run."""
    return load_trained(run, RUN_KIND, lambda config: EchoPolicy(from_dict(PolicyConfig, config)), COMMAND, device)
