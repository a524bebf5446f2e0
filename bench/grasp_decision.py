"""Where a trained policy decides to close the gripper, measured offline on a grasp task's demonstrations.

For every dense sample whose fingers are still open (opening > 0.9) before the episode's first closing keystep,
the distance from the eef to that keystep's target (the grasp pose) puts it in a bin; the report is, per bin, the
share of samples whose sampled action closes the gripper. A policy that grasps where the demonstrations do says
"close" within the follower's arrival tolerance (10 mm, where closed loop asks it again) and "open" farther out.

    python bench/grasp_decision.py runs/rgb-umbrella --data val/umbrella_ev0 [--per-bin 64]
"""
from __future__ import annotations

import argparse

import numpy as np
import torch
from torch.utils.data import default_collate

from echo_data.loader import EpisodeSelection
from echo_model.policy.samples import PolicySamples
from echo_model.policy.saved import load_policy

BINS_MM = (0, 10, 20, 40, 80, 160)
OPEN = 0.9  # gripper opening in [0, 1]: above this the fingers have not started to close


def first_closing_keystep(tables) -> int | None:
    """The first keystep that closes the gripper after an open one (the grasp), or None."""
    closing = np.flatnonzero((tables.keystep_gripper[1:] > 0) & (tables.keystep_gripper[:-1] < 0)) + 1
    return int(closing[0]) if len(closing) else None


def grasp_distances(samples: PolicySamples) -> tuple[np.ndarray, np.ndarray]:
    """(stream positions, distance to the grasp pose in mm) of the open-finger dense samples before each episode's
    first closing keystep (shuffle=False: position = index)."""
    positions, distances = [], []
    for p, (d, e, f) in enumerate(samples.index.tolist()):
        t = samples.tables[(d, e)]
        closing = first_closing_keystep(t)
        if closing is None or f > t.keystep_frame[closing] or t.gripper[f] <= OPEN:
            continue
        positions.append(p)
        distances.append(1000 * np.linalg.norm(t.eef_pos[f] - t.target_pos[closing]))
    return np.asarray(positions, np.int64), np.asarray(distances)


@torch.no_grad()
def close_share(model, samples: PolicySamples, positions: np.ndarray) -> float:
    """Share of `positions` whose sampled action (fixed flow noise) closes the gripper."""
    batch = default_collate([samples[int(p)] for p in positions])
    noise = torch.randn(batch["actions"].shape, generator=torch.Generator().manual_seed(0))
    return float((model.sample_actions(batch, noise=noise)[..., -1] > 0).double().mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="echo-train policy run directories (keystep mode, dense samples)")
    ap.add_argument("--data", nargs="+", required=True, help="datasets of a task with a grasp")
    ap.add_argument("--per-bin", type=int, default=64, help="samples per distance bin, evenly spaced")
    a = ap.parse_args()
    torch.set_num_threads(1)
    bins = list(zip(BINS_MM[:-1], BINS_MM[1:]))
    print(f"{'run':40s} " + " ".join(f"{f'{lo}-{hi} mm':>12s}" for lo, hi in bins))
    for run in a.runs:
        model, _ = load_policy(run)
        samples = PolicySamples(EpisodeSelection.all(a.data), model.config, shuffle=False)
        positions, distances = grasp_distances(samples)
        cells = []
        for lo, hi in bins:
            inside = positions[(distances >= lo) & (distances < hi)]
            chosen = inside[np.linspace(0, len(inside) - 1, min(a.per_bin, len(inside))).astype(int)]
            cells.append(f"{close_share(model, samples, chosen):6.2f} ({len(chosen):3d})" if len(chosen) else "-")
        print(f"{run:40s} " + " ".join(f"{c:>12s}" for c in cells), flush=True)
    print("share of open-finger samples whose action closes the gripper (samples), by distance to the grasp pose")


if __name__ == "__main__":
    main()
