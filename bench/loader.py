"""The shared torch loader (echo_data.loader.FrameSamples + collate) vs a bare numpy memmap loop over the same bytes.

Both produce the same batches: for each of B random frames, the RGB frames at delta timestamps [-0.1, 0] s, the
actions at [0, 0.05, 0.1] s, and the events of the last 4 RGB intervals packed with offsets. The baseline holds
plain .npy memmaps per episode and does the index arithmetic inline, with nothing per item but numpy slicing.
Prints samples/s for both and the ratio (ours / memmap), best of --repeats, and checks the batches are equal.
Usage: python bench/loader.py [--episodes 6] [--frames 200] [--events 2000000] [--batches 40]
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from store import episode_flags, random_episodes, write_memmap  # noqa: E402

from echo_data.loader import EventWindow, FrameSamples, collate  # noqa: E402
from echo_data.store import DatasetWriter  # noqa: E402

RGB_DELTAS = np.array([-100_000, 0])
ACTION_DELTAS = np.array([0, 50_000, 100_000])
INTERVALS = 4


def memmap_batch(maps, t_us, picks) -> dict:
    """The same batch straight from memmaps: nearest frames clipped at the episode ends, events by frame offsets."""
    rgb, action, ts, xs, ys, ps = [], [], [], [], [], []
    for e, f in picks:
        m, last = maps[e], len(t_us) - 1
        rgb.append(m["rgb"][np.clip(f + RGB_DELTAS // 50_000, 0, last)])
        action.append(m["action"][np.clip(f + ACTION_DELTAS // 50_000, 0, last)])
        o = m["offsets"]
        t0, t1 = t_us[max(f - INTERVALS, 0)], t_us[f]
        lo, hi = int(o[max(f - INTERVALS, 0)]), int(o[f])
        t = m["t"][lo:hi]
        i0, i1 = lo + np.searchsorted(t, t0), lo + np.searchsorted(t, t1)
        ts.append(m["t"][i0:i1]), xs.append(m["x"][i0:i1]), ys.append(m["y"][i0:i1]), ps.append(m["p"][i0:i1])
    counts = np.array([len(t) for t in ts])
    return {"rgb": torch.from_numpy(np.stack(rgb)), "action": torch.from_numpy(np.stack(action)),
            "events": {"t": torch.from_numpy(np.concatenate(ts)), "x": torch.from_numpy(np.concatenate(xs).astype(np.int16)),
                       "y": torch.from_numpy(np.concatenate(ys).astype(np.int16)), "p": torch.from_numpy(np.concatenate(ps)),
                       "offsets": torch.from_numpy(np.concatenate([[0], np.cumsum(counts)]))}}


def main() -> None:
    ap = argparse.ArgumentParser()
    episode_flags(ap)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--batches", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    episodes = random_episodes(args, rng)
    work = Path(tempfile.mkdtemp(prefix="echo-bench-loader-"))
    try:
        writer = DatasetWriter(work / "ds", {"bench": 1}, (args.size, args.size), (args.size, args.size))
        for ep in episodes:
            writer.write_shard([ep])
        writer.finish()
        (work / "mm").mkdir()
        maps = []
        for ep in episodes:
            m = write_memmap(work / "mm", ep)
            m["action"] = np.lib.format.open_memmap(work / "mm" / f"{ep.episode}_action.npy", mode="w+",
                                                    dtype=np.float32, shape=ep.action.shape)
            m["action"][:] = ep.action
            maps.append(m)
        samples = FrameSamples([work / "ds"], delta_timestamps={"rgb": [-0.1, 0.0], "action": [0.0, 0.05, 0.1]},
                               events=EventWindow("intervals", intervals=INTERVALS))
        picks = rng.integers(0, len(samples), (args.batches, args.batch))
        t_us = episodes[0].t_us

        def ours(b):
            return collate([samples[int(i)] for i in picks[b]])

        def baseline(b):
            return memmap_batch(maps, t_us, [(int(i) // args.frames, int(i) % args.frames) for i in picks[b]])

        for b in range(3):  # same batches
            a, m = ours(b), baseline(b)
            assert torch.equal(a["rgb"], m["rgb"]) and torch.equal(a["action"], m["action"])
            assert all(torch.equal(a["events"][k], m["events"][k]) for k in m["events"]), "event batches differ"
        rates = {}
        for name, fn in (("ours", ours), ("memmap", baseline)):
            best = 0.0
            for _ in range(args.repeats):
                start = time.perf_counter()
                for b in range(args.batches):
                    fn(b)
                best = max(best, args.batches * args.batch / (time.perf_counter() - start))
            rates[name] = best
        events = np.mean([len(baseline(b)["events"]["t"]) / args.batch for b in range(3)])
        print(f"{args.size}x{args.size}, batch {args.batch}, ~{events:.0f} events per item, best of {args.repeats}:")
        print(f"ours {rates['ours']:.0f} samples/s | memmap loop {rates['memmap']:.0f} samples/s | "
              f"ratio {rates['ours'] / rates['memmap']:.2f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
