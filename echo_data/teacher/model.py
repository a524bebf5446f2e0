"""Loading a DINOv3 ViT through transformers, with the image normalization its processor uses.

`weights` is a local directory written by `save_pretrained` (loaded with local_files_only, no network) or a
Hugging Face hub id such as facebook/dinov3-vitl16-pretrain-lvd1689m (needs a network and the accepted license).
The DINOv3 image processor needs torchvision, which the toolkit does not depend on, so its preprocessor_config.json
is read directly (mean, std, rescale factor); without one the DINOv3 defaults (ImageNet mean/std) are used and the
stage record says so.
"""
from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import transformers
from safetensors import SafetensorError
from transformers import DINOv3ViTConfig, DINOv3ViTModel
from transformers.utils import cached_file

from echo_data.teacher.errors import TeacherError

DINOV3_MEAN = (0.485, 0.456, 0.406)
DINOV3_STD = (0.229, 0.224, 0.225)
PROCESSOR_CONFIG = "preprocessor_config.json"
DEFAULTS_SOURCE = "DINOv3 defaults (ImageNet mean/std): the weights have no preprocessor_config.json"

WHERE_TO_GET = (
    "DINOv3 weights are needed: accept the license at https://huggingface.co/facebook/dinov3-vitl16-pretrain-lvd1689m, "
    "download it (`hf download facebook/dinov3-vitl16-pretrain-lvd1689m --local-dir weights/dinov3-vitl16`) and pass "
    "--weights weights/dinov3-vitl16 (or the hub id itself when this machine has a network)"
)
_HUB_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")


@dataclass(frozen=True)
class Normalization:
    """pixels = (uint8 * rescale - mean) / std per RGB channel; source says where the numbers came from."""

    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    rescale: float
    source: str


@dataclass
class Teacher:
    """A loaded DINOv3 ViT in eval mode on `device`. name: the weights as the user gave them (a directory resolved
    to its absolute path)."""

    model: DINOv3ViTModel
    name: str
    normalization: Normalization
    device: torch.device

    @property
    def config(self) -> DINOv3ViTConfig:
        return self.model.config

    @property
    def num_layers(self) -> int:
        return int(self.config.num_hidden_layers)

    @property
    def hidden_size(self) -> int:
        return int(self.config.hidden_size)

    @property
    def patch_size(self) -> int:
        size = self.config.patch_size
        return int(size if isinstance(size, int) else size[0])

    @property
    def num_prefix_tokens(self) -> int:
        """CLS + register tokens, which come before the patch tokens in every hidden state."""
        return 1 + int(self.config.num_register_tokens)

    def check_layers(self, layers: tuple[int, ...]) -> None:
        """Refuse layers this model does not have, listing the valid ones."""
        bad = [layer for layer in layers if not 1 <= layer <= self.num_layers]
        if bad:
            valid = ",".join(str(i) for i in range(1, self.num_layers + 1))
            raise TeacherError("--layers", f"{self.name} has {self.num_layers} layers, so layer(s) "
                                           f"{','.join(map(str, bad))} do not exist; valid layers: {valid}")

    def describe(self) -> dict:
        """What identifies the model in a stage record."""
        c = self.config
        return {"name": self.name, "hidden_size": self.hidden_size, "num_layers": self.num_layers,
                "num_heads": int(c.num_attention_heads), "num_register_tokens": int(c.num_register_tokens),
                "patch_size": self.patch_size, "transformers": transformers.__version__,
                "normalization": asdict(self.normalization)}


def resolve_device(device: str) -> torch.device:
    if device not in ("cpu", "cuda") and not device.startswith("cuda:"):
        raise TeacherError("--device", f"unknown device {device!r}; use cpu or cuda")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise TeacherError("--device", f"CUDA is not available to this torch ({torch.__version__}); use --device cpu")
    return torch.device(device)


def _source(weights: str | Path | None) -> tuple[str, bool]:
    """(name, is_local): an existing directory, or a hub id."""
    if weights is None or str(weights).strip() == "":
        raise TeacherError("--weights", WHERE_TO_GET)
    path = Path(weights).expanduser()
    if path.is_dir():
        if not (path / "config.json").is_file():
            raise TeacherError("--weights", f"{path}: no config.json, not a transformers model directory "
                                            f"(save one with save_pretrained or download a DINOv3 checkpoint)")
        return str(path.resolve()), True
    if path.exists():
        raise TeacherError("--weights", f"{path}: is a file; pass the model directory that holds config.json "
                                        f"and the weights")
    if not _HUB_ID.match(str(weights)):
        raise TeacherError("--weights", f"{weights}: no such directory (and not a hub id like owner/name)")
    return str(weights), False


def _normalization(name: str, local: bool) -> Normalization:
    if local:
        file = Path(name) / PROCESSOR_CONFIG
        file = file if file.is_file() else None
    else:
        file = cached_file(name, PROCESSOR_CONFIG, _raise_exceptions_for_missing_entries=False,
                           _raise_exceptions_for_connection_errors=False)
    if file is None:
        return Normalization(DINOV3_MEAN, DINOV3_STD, 1 / 255, DEFAULTS_SOURCE)
    try:
        cfg = json.loads(Path(file).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise TeacherError("--weights", f"{file}: unreadable processor config ({exc})")
    mean = tuple(float(v) for v in cfg.get("image_mean", DINOV3_MEAN))
    std = tuple(float(v) for v in cfg.get("image_std", DINOV3_STD))
    if not cfg.get("do_normalize", True):
        mean, std = (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)
    rescale = float(cfg.get("rescale_factor", 1 / 255)) if cfg.get("do_rescale", True) else 1.0
    if len(mean) != 3 or len(std) != 3 or min(std) <= 0:
        raise TeacherError("--weights", f"{file}: image_mean/image_std must hold 3 values with std > 0")
    return Normalization(mean, std, rescale, PROCESSOR_CONFIG)


def load_teacher(weights: str | Path | None, device: str = "cpu") -> Teacher:
    """Load DINOv3 (eval mode, float32) from a local directory (offline) or a hub id. Raises TeacherError."""
    name, local = _source(weights)
    torch_device = resolve_device(device)
    where = "the directory" if local else "the hub (check the id, your network and that the license is accepted)"
    try:
        model_type = DINOv3ViTConfig.get_config_dict(name, local_files_only=local)[0].get("model_type")
        dinov3 = model_type == DINOv3ViTConfig.model_type
        config = DINOv3ViTConfig.from_pretrained(name, local_files_only=local) if dinov3 else None
    except (OSError, TypeError, ValueError) as exc:
        raise TeacherError("--weights", f"{name}: could not read a DINOv3 config from {where}: "
                                        f"{str(exc).splitlines()[0]}")
    if config is None:
        raise TeacherError("--weights", f"{name}: is a '{model_type}' model, not DINOv3 ViT "
                                        f"('{DINOv3ViTConfig.model_type}')")
    try:
        model, info = DINOv3ViTModel.from_pretrained(name, config=config, local_files_only=local,
                                                     dtype=torch.float32, output_loading_info=True)
    except (OSError, ValueError, SafetensorError) as exc:  # SafetensorError: a truncated or garbage weights file
        raise TeacherError("--weights", f"{name}: could not load the weights ({str(exc).splitlines()[0]}); the file "
                                        "is truncated or not a checkpoint: download it again")
    # transformers fills missing weights with random values: a silently random teacher. The mask token is only
    # used for masked pretraining, never here.
    missing = [k for k in info.get("missing_keys") or [] if not k.endswith("mask_token")]
    if missing:
        raise TeacherError("--weights", f"{name}: the checkpoint lacks {len(missing)} weights "
                                        f"(e.g. {sorted(missing)[0]}); it is not a complete DINOv3 ViT")
    model.eval().requires_grad_(False).to(torch_device)
    return Teacher(model, name, _normalization(name, local), torch_device)
