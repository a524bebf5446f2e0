"""Sub-frame sampling: what each `generate --sampling` setting costs and how far its events are from dense sampling.

    python bench/sampling.py [--task umbrella] [--episodes 2] [--ev -4] [--preset default] [--resolution 128]

Every setting of echo_data.sensors.SAMPLINGS records the same episodes (generate's seeds for ids 0..N-1, first
attempt) through generate's own loop (run_demo + WristSensors); rendering does not touch the physics, so all settings
see the same motion. The settings take turns on each episode, so a change in the machine's load spreads over all of
them. Against `dense` (a render every 2 ms physics substep), per setting:
- count error: (events - dense events) / dense events;
- timestamp error: for each event, the distance to the nearest dense event of the same pixel and polarity (median,
  90th percentile and mean, us; events whose pixel and polarity have no dense event are counted as unmatched);
- keystep-voxel L1: sum over the keystep segments of |V - V_dense|, divided by sum |V_dense|, V the 6-bin signed
  voxel volume the voxelize stage stores;
- wall seconds per episode, split into physics, rendering and the rest (sensors and our code).
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from tqdm import tqdm

from echo_data.events.voxelize import VOXEL_BINS, voxelize
from echo_data.pipeline.generate_stage import demo_seed
from echo_data.pipeline.wrist_sensors import SensorSetup, WristSensors
from echo_data.sensors import SAMPLINGS
from echo_data.sim.demo import run_demo
from echo_data.sim.env import FRAME_US, SUBSTEP_US, WristEnv
from echo_data.sim.tasks import make_task


def record(env: WristEnv, setup: SensorSetup, seed: int, resolution: int) -> dict:
    env.timer.physics = env.timer.render = 0.0
    sensors = WristSensors(setup, resolution, SUBSTEP_US, seed)
    start = time.perf_counter()
    demo = run_demo(env, seed, sensors, target_share=False)
    wall = time.perf_counter() - start
    return {"events": sensors.events, "windows": demo.keystep_frame * FRAME_US, "frames": demo.num_frames,
            "renders": sensors.num_samples, "wall": wall, "physics": env.timer.physics, "render": env.timer.render}


def timestamp_errors(events, reference, width: int) -> tuple[np.ndarray, int]:
    """|t - t of the nearest reference event of the same pixel and polarity| (us) per event, and how many events
    had no such reference event."""
    def keyed(e):
        channel = (e.y.astype(np.int64) * width + e.x) * 2 + (e.p > 0)
        return channel, (channel << 40) + e.t

    ref_channel, ref_key = keyed(reference)
    order = np.argsort(ref_key, kind="stable")
    ref_channel, ref_key = ref_channel[order], ref_key[order]
    channel, key = keyed(events)
    right = np.searchsorted(ref_key, key)
    best = np.full(len(key), np.iinfo(np.int64).max)
    for idx in (right - 1, right):
        ok = (idx >= 0) & (idx < len(ref_key))
        same = np.zeros(len(key), bool)
        same[ok] = ref_channel[idx[ok]] == channel[ok]
        dist = np.abs(ref_key[np.clip(idx, 0, len(ref_key) - 1)] - key)
        best = np.where(same, np.minimum(best, dist), best)
    matched = best != np.iinfo(np.int64).max
    return best[matched], int((~matched).sum())


def keystep_volumes(run: dict, resolution: int) -> np.ndarray:
    e, w = run["events"], run["windows"]
    return np.stack([voxelize(e.t, e.x, e.y, e.p, t0, t1, VOXEL_BINS, resolution, resolution)
                     for t0, t1 in zip(w[:-1], w[1:])])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="umbrella")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--ev", type=float, default=-4.0)
    parser.add_argument("--preset", default="default")
    parser.add_argument("--resolution", type=int, default=128)
    args = parser.parse_args()
    env = WristEnv(make_task(args.task), resolution=args.resolution)
    seeds = [demo_seed(0, e, 0) for e in range(args.episodes)]
    runs = {name: [] for name in SAMPLINGS}
    with tqdm(total=len(seeds) * len(SAMPLINGS), desc="episodes recorded", unit="run") as bar:
        for seed in seeds:
            for name in SAMPLINGS:
                setup = SensorSetup.from_preset(args.ev, args.preset, name)
                runs[name].append(record(env, setup, seed, args.resolution))
                bar.update(1)
    dense = runs["dense"]
    ref_volumes = [keystep_volumes(r, args.resolution) for r in dense]
    print(f"{args.task}, {args.episodes} episodes, {args.ev:g} EV, {args.preset} preset, {args.resolution}x"
          f"{args.resolution}; {sum(r['frames'] for r in dense)} frames, {sum(len(r['events']) for r in dense)} "
          f"dense events; seconds per episode")
    print("| sampling | renders / frame | count error | timestamp error median / p90 / mean us | unmatched | "
          "keystep-voxel L1 | physics s | rendering s | rest s | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, rs in runs.items():
        errors, unmatched = zip(*(timestamp_errors(r["events"], d["events"], args.resolution)
                                  for r, d in zip(rs, dense)))
        errors = np.concatenate(errors)
        n, n_ref = sum(len(r["events"]) for r in rs), sum(len(d["events"]) for d in dense)
        l1 = sum(np.abs(keystep_volumes(r, args.resolution) - v).sum() for r, v in zip(rs, ref_volumes))
        l1 /= sum(np.abs(v).sum() for v in ref_volumes)
        per = {k: sum(r[k] for r in rs) / len(rs) for k in ("wall", "physics", "render")}
        print(f"| {name} | {sum(r['renders'] for r in rs) / sum(r['frames'] for r in rs):.1f} | "
              f"{100 * (n / n_ref - 1):+.1f}% | {np.median(errors):.0f} / {np.percentile(errors, 90):.0f} / "
              f"{errors.mean():.0f} | "
              f"{100 * sum(unmatched) / n:.2f}% | {l1:.3f} | {per['physics']:.1f} | {per['render']:.1f} | "
              f"{per['wall'] - per['physics'] - per['render']:.1f} | {per['wall']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
