"""The held-out report of a policy run: actions sampled on held-out samples against the demonstrated ones, and the
mean action (the trivial baseline) against them."""
from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import DataLoader

from echo_model.policy.conventions import rot6d_to_matrix
from echo_model.policy.model import EchoPolicy
from echo_model.policy.samples import PolicySamples
from echo_model.training.loop import StreamBatches, batch_to_device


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
        errors["policy"].append(action_errors(predicted, truth))
        errors["mean action"].append(action_errors(model.action_mean.expand_as(truth), truth))
    model.train(was_training)
    report = {"samples": int(sum(len(e["position_m"]) for e in errors["policy"]))}
    for method, parts in errors.items():
        report[method] = {k: float(np.mean(np.concatenate([p[k] for p in parts]))) for k in parts[0]}
    return report


def action_errors(predicted: torch.Tensor, truth: torch.Tensor) -> dict[str, np.ndarray]:
    """Per action of (..., 10) predictions against the truth: position error (m), rotation error (deg) between the
    6D rotations, and whether the gripper command has the same sign (1.0 / 0.0)."""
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
