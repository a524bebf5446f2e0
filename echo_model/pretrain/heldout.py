"""Held-out report of a pretrained encoder: how well it explains the teacher's feature change.

On held-out episodes, for every sample (u_t, u_{t+delta}, V_anc, V_pos, V_rev) the report compares three
predictions of u_{t+delta}:

    copy        u_hat = u_t                                  (no events; the baseline to beat)
    warp only   u_hat = W = Warp(u_t, g_w(E_anc))            (the model's warp branch alone, gate forced to 1)
    model       u_hat = alpha W + (1 - alpha) Q              (the full pretraining head)

with the training objective L_rec (motion-weighted SmoothL1) and the plain per-element MSE, and gives the MDC
accuracy: the fraction of event tokens where cos(z_anc, z_pos) > cos(z_anc, z_rev), over the active set M
(the tokens L_MDC trains) and over all tokens.
"""
from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from echo_data.loader import EpisodeSelection
from echo_data.store.errors import DatasetError
from echo_model.config_dicts import from_dict
from echo_model.pretrain.config import PretrainDataConfig
from echo_model.pretrain.model import (EchoPretrainModel, active_token_mask, direction_cosines, motion_weights,
                                       reconstruction_loss)
from echo_model.pretrain.samples import PretrainSamples
from echo_model.pretrain.saved import COMMAND, RUN_KIND, load_pretrain_model
from echo_model.training.loop import StreamBatches, batch_to_device
from echo_model.training.run_dir import read_record, resolve_datasets

METHODS = ("copy", "warp only", "model")


@torch.no_grad()
def evaluate_pretrain(model: EchoPretrainModel, samples: PretrainSamples, batch_size: int, max_batches: int,
                      device: torch.device, workers: int = 0) -> dict:
    """One ordered pass over up to max_batches * batch_size held-out samples. Returns a JSON-able dict:
    samples, per-method {"rec", "mse"} means, mdc_accuracy_active, mdc_accuracy_all."""
    was_training = model.training
    model.eval()
    cfg = model.config
    n_batches = max(1, min(max_batches, len(samples) // batch_size))
    loader = DataLoader(samples, batch_sampler=StreamBatches(min(batch_size, len(samples)), 0, n_batches),
                        num_workers=workers)
    sums = {m: {"rec": 0.0, "mse": 0.0} for m in METHODS}
    n = active_hits = active_total = all_hits = all_total = 0
    for batch in loader:
        batch = batch_to_device(batch, device)
        u_t, u_next = batch["u_t"], batch["u_next"]
        b = u_t.shape[0]
        e_anc, e_pos, e_rev = model.encode_views(batch)
        pred = model.predict(e_anc, u_t)
        weights = motion_weights(u_t, u_next, cfg.loss.motion_eps)
        for method, u_hat in zip(METHODS, (u_t, pred.warped, pred.u_hat)):
            sums[method]["rec"] += b * reconstruction_loss(u_hat, u_next, weights, cfg.loss.smooth_l1_beta).item()
            sums[method]["mse"] += b * F.mse_loss(u_hat, u_next).item()
        cos_pos, cos_rev = direction_cosines(e_anc, e_pos, e_rev)
        right = cos_pos > cos_rev
        mask = active_token_mask(u_t, u_next, cfg.teacher_grid, cfg.encoder.grid, cfg.loss.mdc_top_fraction)
        active_hits += int(right[mask].sum())
        active_total += int(mask.sum())
        all_hits += int(right.sum())
        all_total += right.numel()
        n += b
    model.train(was_training)
    return {
        "samples": n,
        **{m: {k: v / n for k, v in s.items()} for m, s in sums.items()},
        "mdc_accuracy_active": active_hits / active_total,
        "mdc_accuracy_all": all_hits / all_total,
    }


def format_report(report: dict) -> str:
    """A markdown table of the report (what the README shows)."""
    copy = report["copy"]["rec"]
    lines = [f"samples: {report['samples']}", "",
             "| prediction of u_{t+delta} | L_rec (weighted SmoothL1) | vs copy | MSE |",
             "|---|---|---|---|"]
    for method in METHODS:
        r = report[method]
        lines.append(f"| {method} | {r['rec']:.4f} | {r['rec'] / copy:.3f}x | {r['mse']:.4f} |")
    lines += ["", f"MDC accuracy (cos(anc,pos) > cos(anc,rev)): {report['mdc_accuracy_active']:.3f} on the active "
                  f"10% tokens, {report['mdc_accuracy_all']:.3f} on all tokens"]
    return "\n".join(lines)


def evaluate_run(run: Path | str, roots: list[Path | str] | None = None, batch_size: int = 8, max_batches: int = 20,
                 device: str = "cpu", workers: int = 0, data: list[Path | str] | None = None) -> dict:
    """The report of a saved run: on its own held-out episodes (roots=None; its datasets where run.json says, or
    the moved copies in `data`, matched by fingerprint) or on every episode of `roots`."""
    record = read_record(run, RUN_KIND, COMMAND)
    if roots is None:
        selection = EpisodeSelection(tuple(resolve_datasets(run, record, data)),
                                     tuple(tuple(e) for e in record["heldout_episodes"]))
        if not selection.count():
            raise DatasetError(Path(run) / "run.json", "the run has no held-out episodes", "pass datasets to evaluate on")
    else:
        selection = EpisodeSelection.all(roots)
    model, _ = load_pretrain_model(run, device)
    samples = PretrainSamples(selection, from_dict(PretrainDataConfig, record["data"]), seed=record["train"]["seed"], shuffle=False)
    return evaluate_pretrain(model, samples, batch_size, max_batches, torch.device(device), workers)
