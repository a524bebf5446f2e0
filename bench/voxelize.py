"""Voxelization speed: the compiled loop against a numpy `bincount` reference, timed in the same run.

    python bench/voxelize.py [--events 10000000] [--repeats 5]

Both sides go from raw event arrays (t int64 us sorted, x/y uint16, p int8 +-1) over a window that holds 90% of
them to the float32 (6, H, W) volume, and are checked equal. Target: >= 4x the reference on one core.
Then the reader side: an on-the-fly `episode_volume` of a keystep window against reading the stored row back.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from echo_data.events import episode_volume, keystep_window, stored_volumes, voxelize
from echo_data.pipeline.voxelize_stage import voxelize_dataset
from echo_data.store import Dataset
from echo_data.store.synthetic import synthetic_dataset

BINS = 6
TARGET = 4.0


def numpy_reference(t, x, y, p, t0, t1, bins, height, width):
    m = (t >= t0) & (t < t1)
    b = ((t[m] - t0) * bins) // (t1 - t0)
    idx = (b * height + y[m]) * width + x[m]
    counts = np.bincount(idx, weights=np.where(p[m] > 0, 1.0, -1.0), minlength=bins * height * width)
    return np.clip(counts * 0.5, -1.0, 1.0).astype(np.float32).reshape(bins, height, width)


def best_seconds(fns, repeats: int) -> list[tuple[float, object]]:
    """Best wall time and last result of each function; runs are interleaved so load changes hit all alike."""
    best, out = [float("inf")] * len(fns), [None] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            start = time.perf_counter()
            out[i] = fn()
            best[i] = min(best[i], time.perf_counter() - start)
    return list(zip(best, out))


def bench_binning(num_events: int, repeats: int) -> bool:
    rng = np.random.default_rng(0)
    duration = 1_000_000
    ok = True
    for size in (128, 256):
        t = np.sort(rng.integers(0, duration, num_events)).astype(np.int64)
        x = rng.integers(0, size, num_events).astype(np.uint16)
        y = rng.integers(0, size, num_events).astype(np.uint16)
        p = np.where(rng.random(num_events) < 0.5, 1, -1).astype(np.int8)
        t0, t1 = duration // 20, duration - duration // 20
        voxelize(t[:10], x[:10], y[:10], p[:10], t0, t1, BINS, size, size)  # compile / load the cached kernel
        (ours_s, ours), (ref_s, ref) = best_seconds(
            [lambda: voxelize(t, x, y, p, t0, t1, BINS, size, size),
             lambda: numpy_reference(t, x, y, p, t0, t1, BINS, size, size)], repeats)
        equal = np.array_equal(ours, ref)
        ratio = ref_s / ours_s
        ok &= equal and ratio >= TARGET
        print(f"{BINS}x{size}x{size}  {num_events / 1e6:.0f}M events  numba {num_events / ours_s / 1e6:7.1f} Mev/s  "
              f"numpy bincount {num_events / ref_s / 1e6:6.1f} Mev/s  ratio {ratio:4.1f}x  "
              f"(target >= {TARGET:.0f}x: {'ok' if ratio >= TARGET else 'BELOW'})  equal: {equal}")
    return ok


def bench_reader(repeats: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = synthetic_dataset(Path(tmp) / "ds", num_episodes=1, num_frames=40, height=128, width=128, num_keysteps=5)
        voxelize_dataset(root, progress=False)
        ep = Dataset(root).episode(0)
        windows = [keystep_window(ep.keysteps, k) for k in range(1, ep.num_keysteps)]
        events = sum(len(ep.events(*w)) for w in windows)
        (fly_s, _), (read_s, _) = best_seconds(
            [lambda: [episode_volume(ep, *w) for w in windows], lambda: stored_volumes(ep)], repeats)
        per = len(windows)
        print(f"reader 6x128x128  on-the-fly episode_volume {fly_s / per * 1e3:6.2f} ms/volume "
              f"({events / per:.0f} events each, {events / fly_s / 1e6:.1f} Mev/s incl. reads)  "
              f"stored_volumes {read_s / (per + 1) * 1e3:6.3f} ms/volume  (on the fly costs "
              f"{fly_s / per / (read_s / (per + 1)):.1f}x a stored read)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, default=10_000_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    ok = bench_binning(args.events, args.repeats)
    bench_reader(args.repeats)
    raise SystemExit(0 if ok else 1)


if __name__ == "__main__":
    main()
