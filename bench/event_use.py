"""How much a trained policy leans on its events, measured offline on datasets it never trained on.

For each run: the next-target error of sampled actions against the demonstrations (position mm, rotation deg,
gripper sign accuracy) with the events as recorded, zeroed, taken from another sample of the batch (shuffled), or
pad-masked (the mask training's event drop uses: no event tokens, no event summary in the context), and with the RGB
kept or pad-masked (the mask training's RGB drop uses); and, with everything as recorded, the share
of attention the last action token gives each prefix segment (image, event, language, context, foresight) per layer,
averaged over heads, flow steps and samples. Same samples and the same flow noise in every mode; `--noise-scale S`
multiplies that noise (as `echo-eval run --noise-scale`; 0: every flow starts at the Gaussian's mean).
`--keystep-frames` measures a `--dense-keysteps` run on keystep frames only (the paper's samples, the moments at
which echo-eval's keystep loop asks), instead of on every frame its training sampled.

    python bench/event_use.py runs/rgb runs/rgb+event runs/full --data val/*_ev-4 [--batches 20] [--noise-scale S]
        [--keystep-frames] [--out use.json]
"""
from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from echo_data.loader import EpisodeSelection
from echo_model.policy import model as policy_model
from echo_model.policy.heldout import action_errors
from echo_model.policy.samples import PolicySamples
from echo_model.policy.saved import load_policy
from echo_model.training.loop import StreamBatches, batch_to_device

BATCH = 32
MODES = (("recorded", "kept"), ("zero", "kept"), ("shuffled", "kept"), ("masked", "kept"), ("recorded", "masked"),
         ("zero", "masked"))


class AttentionRecorder:
    """Wraps the policy module's scaled_dot_product_attention; while `on`, keeps the weights of every call whose
    queries are fewer than its keys (the action expert attending to prefix + expert), (B, heads, Tq, Tk) each."""

    def __init__(self):
        self.on, self.weights, self.inner = False, [], F.scaled_dot_product_attention

    def __call__(self, q, k, v, attn_mask=None, **kw):
        if self.on and attn_mask is not None and q.shape[2] < k.shape[2]:
            logits = q @ k.transpose(-1, -2) / q.shape[-1] ** 0.5 + attn_mask
            self.weights.append(torch.softmax(logits, dim=-1))
        return self.inner(q, k, v, attn_mask=attn_mask, **kw)


def prefix_segments(config) -> dict[str, tuple[int, int]]:
    """Token ranges of the prefix segments, in the order embed_prefix lays them out."""
    v, out, at = config.variant, {}, 0
    for name, n, present in (("image", config.image_grid ** 2, True), ("event", config.encoder.num_tokens, v.events),
                             ("language", config.language_tokens, True), ("context", config.context.slots, v.context),
                             ("foresight", config.foresight.queries, v.foresight == "prefix")):
        if present:
            out[name], at = (at, at + n), at + n
    return out


@torch.no_grad()
def measure(model, samples, batches: int, events: str, rgb: str, recorder: AttentionRecorder | None,
            noise_scale: float = 1.0) -> dict:
    loader = DataLoader(samples, batch_sampler=StreamBatches(BATCH, 0, batches))
    noise_gen, perm_gen = torch.Generator().manual_seed(0), torch.Generator().manual_seed(1)
    errors = []
    if recorder:
        recorder.weights.clear()
        recorder.on = True
    for batch in loader:
        batch = batch_to_device(batch, torch.device("cpu"))
        if "events" in batch and events == "zero":
            batch["events"] = torch.zeros_like(batch["events"])
        elif "events" in batch and events == "shuffled":
            batch["events"] = batch["events"][torch.randperm(len(batch["events"]), generator=perm_gen)]
        none = torch.zeros(len(batch["actions"]), dtype=torch.bool)
        noise = noise_scale * torch.randn(batch["actions"].shape, generator=noise_gen)
        actions = model.sample_actions(batch, noise=noise, image_keep=none if rgb == "masked" else None,
                                       event_keep=none if events == "masked" else None)
        errors.append(action_errors(actions, batch["actions"]))
    result = {k: float(np.mean(np.concatenate([e[k] for e in errors]))) for k in errors[0]}
    result["position_mm"] = 1000 * result.pop("position_m")
    if recorder:
        recorder.on = False
        depth, share = model.config.depth, {}
        for name, (a, b) in prefix_segments(model.config).items():
            share[name] = [float(torch.cat([w.mean(1)[:, -1, a:b].sum(-1) for w in recorder.weights[layer::depth]])
                                 .mean()) for layer in range(depth)]
        result["attention"] = share
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", help="echo-train policy run directories")
    ap.add_argument("--data", nargs="+", required=True, help="datasets none of the runs trained on")
    ap.add_argument("--batches", type=int, default=20, help=f"batches of {BATCH} samples per mode")
    ap.add_argument("--noise-scale", type=float, default=1.0, help="flow noise x S (0: from the Gaussian's mean)")
    ap.add_argument("--keystep-frames", action="store_true", help="samples at keystep frames only")
    ap.add_argument("--out", help="write the report as JSON here")
    a = ap.parse_args()
    torch.set_num_threads(1)
    recorder = AttentionRecorder()
    policy_model.F.scaled_dot_product_attention = recorder
    report = {}
    for run in a.runs:
        model, _ = load_policy(run)
        config = (dataclasses.replace(model.config, dense_keysteps=False, dense_last_segment=False) if a.keystep_frames
                  else model.config)
        samples = PolicySamples(EpisodeSelection.all(a.data), config, seed=0, shuffle=True)
        batches = min(a.batches, len(samples) // BATCH)
        modes = MODES if model.config.variant.events else MODES[:1]
        report[run] = {}
        for i, (events, rgb) in enumerate(modes):
            r = measure(model, samples, batches, events, rgb, recorder if i == 0 else None, a.noise_scale)
            report[run][f"events {events}, rgb {rgb}"] = r
            print(f"{run}  events {events:8s} rgb {rgb:6s}  position {r['position_mm']:6.1f} mm  rotation "
                  f"{r['rotation_deg']:5.1f} deg  gripper {r['gripper_accuracy']:.3f}", flush=True)
            if "attention" in r:
                print("    attention share of the last action token per layer: "
                      + ", ".join(f"{k} {' / '.join(f'{x:.2f}' for x in v)}" for k, v in r["attention"].items()))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
