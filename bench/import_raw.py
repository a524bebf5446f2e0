"""EVT3 `.raw` decoding and import speed, against the PyPI decoders of the same file (faery, evlib, expelliarmus).

Writes a Prophesee RAW file of a moving edge (EVT 3.0 words from our encoder: vectors where a row's events share a
time, as a sensor sends them; 1280x720), then times, on that file, best of --repeats:
  ours decode     read the file and decode every word (echo_data.io.raw_files.read_raw: mmap + compiled decoder)
  bare read       the file's bytes into memory (numpy.fromfile)
  import          `import_recordings` end to end (event-only, --frame-rate 30): detect, read, decode, frame clock,
                  write the shard
  faery / evlib / expelliarmus   each decoder's file-to-arrays call
and prints events/s and the ratios: the fastest PyPI decode / ours (target >= 1) and import / (bare read + ours
decode) (target <= 2). The PyPI decoders need numpy 2 and are no dependency of the toolkit: they run in the
interpreter given by --baseline-python (a side venv with `pip install faery evlib expelliarmus`), in a child
process timed from inside, on the same file in the same run.
Usage: python bench/import_raw.py [--events 8000000] [--repeats 5] [--baseline-python PATH]
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# `python bench/import_raw.py` puts bench/ first on sys.path, where bench/mcap.py would shadow the mcap package.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from echo_data.io.evt3 import Evt3Encoder  # noqa: E402
from echo_data.io.importer import ImportConfig, import_recordings  # noqa: E402
from echo_data.io.raw_files import read_raw  # noqa: E402
from echo_data.store.episode import EventArrays  # noqa: E402

WIDTH, HEIGHT = 1280, 720

BASELINES = r'''
import json, sys, time
import numpy as np
path, repeats = sys.argv[1], int(sys.argv[2])
def best(fn):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter(); n = fn(); times.append(time.perf_counter() - t0)
    return min(times), n
out = {}
try:
    import faery
    out["faery"] = best(lambda: sum(len(p) for p in faery.events_stream_from_file(path)))
except ImportError:
    pass
try:
    import evlib
    out["evlib"] = best(lambda: len(evlib.load_events(path).collect()))
except ImportError:
    pass
try:
    import expelliarmus
    out["expelliarmus"] = best(lambda: len(expelliarmus.Wizard(encoding="evt3").read(path)))
except ImportError:
    pass
print(json.dumps(out))
'''


def edge_events(n: int, seconds: float, rng: np.random.Generator) -> EventArrays:
    """A vertical edge sweeping the sensor: events in short runs along rows, sorted by time."""
    t = np.sort(rng.integers(0, int(seconds * 1e6), n))
    edge = (t * 1e-6 * 600) % WIDTH
    x = np.clip(edge + rng.normal(0, 4, n), 0, WIDTH - 1).astype(np.uint16)
    y = rng.integers(0, HEIGHT, n).astype(np.uint16)
    order = np.lexsort((x, y, t))  # a sensor reads a row out left to right
    p = np.where(rng.random(n) < 0.5, 1, -1).astype(np.int8)
    return EventArrays(t[order], x[order], y[order], p)


def write_raw(path: Path, events: EventArrays) -> None:
    header = (f"% camera_integrator_name Prophesee\n% evt 3.0\n% format EVT3;height={HEIGHT};width={WIDTH}\n"
              f"% geometry {WIDTH}x{HEIGHT}\n% end\n")
    with open(path, "wb") as f:
        f.write(header.encode())
        encoder = Evt3Encoder()
        for i in range(0, len(events), 1 << 20):
            part = EventArrays(*(getattr(events, k)[i: i + (1 << 20)] for k in "txyp"))
            f.write(encoder.encode(part).astype("<u2").tobytes())


def best(fn, repeats: int, cleanup: Path | None = None) -> float:
    times = []
    for _ in range(repeats):
        if cleanup is not None:
            shutil.rmtree(cleanup, ignore_errors=True)
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, default=8_000_000)
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline-python", default=sys.executable,
                        help="interpreter with faery / evlib / expelliarmus installed")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        raw = work / "edge.raw"
        events = edge_events(args.events, args.seconds, np.random.default_rng(0))
        write_raw(raw, events)
        mb = raw.stat().st_size / 2**20
        _, stream, _ = read_raw(raw)  # compiled decoder loaded, file in the page cache
        n = len(stream.events)
        assert n == len(events) and np.array_equal(stream.events.t, events.t)
        decode_s = best(lambda: read_raw(raw), args.repeats)
        read_s = best(lambda: np.fromfile(raw, np.uint8), args.repeats)
        out = work / "ds"
        cfg = ImportConfig(frame_rate=30.0)
        import_recordings([raw], work / "warm", cfg, progress=False)
        import_s = best(lambda: import_recordings([raw], out, cfg, progress=False), args.repeats, out)
        child = subprocess.run([args.baseline_python, "-c", BASELINES, str(raw), str(args.repeats)],
                               capture_output=True, text=True, check=True)
        baselines = json.loads(child.stdout.strip().splitlines()[-1])
        print(f"{raw.name}: {mb:.0f} MiB, {n / 1e6:.1f} M events, {(raw.stat().st_size - 100) / 2 / n:.2f} words/event")
        print(f"  ours decode     {decode_s:.3f} s  {n / decode_s / 1e6:6.1f} Mev/s")
        for name, (seconds, count) in baselines.items():
            print(f"  {name:<15} {seconds:.3f} s  {count / seconds / 1e6:6.1f} Mev/s  ({count} events)  "
                  f"ours {seconds / decode_s:.2f}x faster")
        print(f"  bare read       {read_s:.3f} s")
        print(f"  import          {import_s:.3f} s  {n / import_s / 1e6:6.1f} Mev/s")
        if baselines:
            fastest = min(s for s, _ in baselines.values())
            print(f"fastest PyPI decode / ours = {fastest / decode_s:.2f} (target >= 1); "
                  f"import / (bare read + ours decode) = {import_s / (read_s + decode_s):.2f} (target <= 2)")
        else:
            print(f"no PyPI decoder in {args.baseline_python}: pip install faery evlib expelliarmus in a side venv "
                  f"and pass --baseline-python; import / (bare read + decode) = {import_s / (read_s + decode_s):.2f}")


if __name__ == "__main__":
    main()
