"""Format v1 store vs a plain numpy memmap over the same bytes, in the same run.

Prints episode write MB/s, random event-window reads/s (~100k events each) and random RGB frame reads/s for both,
and their ratio (ours / memmap). Then what integrity costs: the CRC-32C of every chunk against the whole write
(and what sha256, the usual manifest hash, would cost instead), and `echo-data validate` in both depths against
reading every file of the dataset once. Usage: python bench/store.py [--episodes 6] [--frames 200] [--events 2000000]
"""
from __future__ import annotations

import argparse
import hashlib
import shutil
import tempfile
import time
from pathlib import Path

import google_crc32c
import numpy as np

from echo_data.store import Dataset, DatasetWriter, Episode, EventArrays
from echo_data.store.validate import validate_dataset


def random_episode(eid: int, frames: int, n_events: int, size: int, rng: np.random.Generator) -> Episode:
    t_us = np.arange(frames, dtype=np.int64) * 50_000
    t = np.sort(rng.integers(0, frames * 50_000, n_events))
    events = EventArrays(t, rng.integers(0, size, n_events).astype(np.uint16),
                         rng.integers(0, size, n_events).astype(np.uint16), rng.choice(np.array([-1, 1], np.int8), n_events))
    z = lambda *s: np.zeros(s, np.float32)  # noqa: E731
    k = np.array([0, frames // 2, frames - 1])
    return Episode(eid, "bench", "bench", 0.0, eid, True, t_us, rng.integers(0, 256, (frames, size, size, 3), dtype=np.uint8),
                   z(frames, 3), z(frames, 4), z(frames), z(frames, 7), z(frames, 7), k, z(3, 3), z(3, 4), z(3), events)


def write_memmap(root: Path, ep: Episode) -> dict[str, np.memmap]:
    offsets = np.append(np.searchsorted(ep.events.t, ep.t_us), len(ep.events)).astype(np.int64)
    out = {}
    for name, data in (("rgb", ep.rgb), ("t", ep.events.t), ("x", ep.events.x), ("y", ep.events.y),
                       ("p", ep.events.p), ("offsets", offsets)):
        mm = np.lib.format.open_memmap(root / f"{ep.episode}_{name}.npy", mode="w+", dtype=data.dtype, shape=data.shape)
        mm[:] = data
        mm.flush()
        out[name] = mm
    return out


def timed(fn, n: int) -> float:
    start = time.perf_counter()
    for i in range(n):
        fn(i)
    return n / (time.perf_counter() - start)


def best_seconds(fn, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def integrity_costs(root: Path, write_s: float) -> list[tuple[str, float, float]]:
    """(measure, ours, baseline) rows: checksums within the write, and validate against one read of every file."""
    files = [p for p in sorted(root.rglob("*")) if p.is_file()]
    chunks = [p.read_bytes() for p in files if "/c/" in p.as_posix()]
    crc = best_seconds(lambda: [google_crc32c.value(c) for c in chunks])
    sha = best_seconds(lambda: [hashlib.sha256(c).digest() for c in chunks])
    read = best_seconds(lambda: [p.read_bytes() for p in files])
    full = best_seconds(lambda: validate_dataset(root))
    quick = best_seconds(lambda: validate_dataset(root, quick=True))
    mib = sum(p.stat().st_size for p in files) / 2**20
    return [("CRC-32C s / write s", crc, write_s), ("sha256 s / CRC-32C s", sha, crc),
            ("validate MB/s / read all", mib / full, mib / read), ("validate --quick s / read all", quick, read)]


def episode_flags(ap: argparse.ArgumentParser) -> None:
    """The flags of the random episodes a bench writes (random_episodes)."""
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--events", type=int, default=2_000_000)
    ap.add_argument("--size", type=int, default=128)


def random_episodes(args: argparse.Namespace, rng: np.random.Generator) -> list[Episode]:
    """The episodes of episode_flags."""
    return [random_episode(e, args.frames, args.events, args.size, rng) for e in range(args.episodes)]


def main() -> None:
    ap = argparse.ArgumentParser()
    episode_flags(ap)
    ap.add_argument("--reads", type=int, default=2000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    episodes = random_episodes(args, rng)
    nbytes = sum(ep.rgb.nbytes + len(ep.events) * 13 for ep in episodes)
    work = Path(tempfile.mkdtemp(prefix="echo-bench-store-"))
    try:
        start = time.perf_counter()
        writer = DatasetWriter(work / "ds", {"bench": 1}, (args.size, args.size), (args.size, args.size))
        for ep in episodes:
            writer.write_shard([ep])
        write_s = time.perf_counter() - start
        ours_write = nbytes / 2**20 / write_s
        (work / "mm").mkdir()
        start = time.perf_counter()
        maps = [write_memmap(work / "mm", ep) for ep in episodes]
        base_write = nbytes / 2**20 / (time.perf_counter() - start)

        ds = Dataset(work / "ds")
        readers = [ds.episode(e) for e in range(args.episodes)]
        span = int(100_000 / args.events * args.frames * 50_000)  # ~100k events per window
        picks = [(int(rng.integers(args.episodes)), int(rng.integers(0, args.frames * 50_000 - span))) for _ in range(args.reads)]
        frames = [(int(rng.integers(args.episodes)), int(rng.integers(args.frames))) for _ in range(args.reads * 5)]

        def ours_window(i):
            e, t0 = picks[i]
            return readers[e].events(t0, t0 + span)

        def base_window(i):
            e, t0 = picks[i]
            m = maps[e]
            a, b = np.searchsorted(m["t"], [t0, t0 + span])
            return [np.array(m[k][a:b]) for k in "txyp"]

        ours_win, base_win = timed(ours_window, args.reads), timed(base_window, args.reads)
        assert all(np.array_equal(ours_window(i).x, base_window(i)[1]) for i in range(20))
        ours_frame = timed(lambda i: readers[frames[i][0]].frame(frames[i][1]), len(frames))
        base_frame = timed(lambda i: np.array(maps[frames[i][0]]["rgb"][frames[i][1]]), len(frames))
        window_events = np.mean([len(ours_window(i)) for i in range(50)])
        writer.finish()
        integrity = integrity_costs(work / "ds", write_s)
    finally:
        shutil.rmtree(work, ignore_errors=True)

    print(f"{args.episodes} episodes x {args.frames} frames {args.size}x{args.size}, {args.events} events each "
          f"({nbytes / 2**20:.0f} MiB); windows of ~{window_events:.0f} events")
    print(f"{'measure':<28}{'ours':>12}{'memmap':>12}{'ratio':>8}")
    for name, ours, base in (("episode write MB/s", ours_write, base_write),
                             ("event windows /s", ours_win, base_win),
                             ("rgb frames /s", ours_frame, base_frame)):
        print(f"{name:<28}{ours:>12.1f}{base:>12.1f}{ours / base:>8.2f}")
    print(f"{'integrity':<28}{'ours':>12}{'baseline':>12}{'ratio':>8}")
    for name, ours, base in integrity:
        print(f"{name:<28}{ours:>12.3f}{base:>12.3f}{ours / base:>8.2f}")


if __name__ == "__main__":
    main()
