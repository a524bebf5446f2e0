"""import-mcap throughput on an EVT3 recording, against merely reading the same file's messages with `mcap`.

Writes a synthetic recording (EVT3 EventPacket every 1 ms of sensor time as the metavision driver sends them,
30 Hz rgb8 images, 100 Hz joint states), then times, in this process and on the same file:
  read    `mcap.reader.make_reader(f).iter_messages()` over every message (the bare read)
  import  `import_recordings` end to end: read, decode EVT3, images and joints, build the episode, write the shard
  rosbags the event topic read by rosbags' AnyReader and decoded message by message
and prints events/s, import / read and (import - read) / read -- what decoding and writing cost on top of the
read, in units of the read -- for zstd-compressed and uncompressed chunks, with the import split into our part
(read + decode on a worker thread + building the episode) and the store's DatasetWriter.write_shard. What an
import writes is deleted after each run, outside the timing.
Usage: python bench/mcap.py [--events 8000000] [--seconds 4] [--repeats 5]
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

# `python bench/mcap.py` puts bench/ first on sys.path, where this file would shadow the mcap package.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap.writer import CompressionType  # noqa: E402
from mcap_ros2.writer import Writer  # noqa: E402

from echo_data.io import msgdefs  # noqa: E402
from echo_data.io.evt3 import Evt3Encoder  # noqa: E402
from echo_data.io.importer import ImportConfig, build_episodes, import_recordings  # noqa: E402
from echo_data.io.mcap_files import McapSource  # noqa: E402
from echo_data.io.recording import TopicChoice, read_recording  # noqa: E402
from echo_data.store import DatasetWriter  # noqa: E402
from echo_data.store.episode import EventArrays  # noqa: E402

WIDTH, HEIGHT = 640, 480
HOST0_NS = 1_700_000_000 * 10**9


def sensor_events(n: int, seconds: float, rng: np.random.Generator) -> EventArrays:
    """Events of a moving edge: a band of rows sweeps the sensor; x clustered along the edge, so rows hold runs."""
    t = np.sort(rng.integers(0, int(seconds * 1e6), n))
    edge = (t * 1e-6 * 400) % WIDTH
    x = np.clip(edge + rng.normal(0, 6, n), 0, WIDTH - 1).astype(np.uint16)
    y = rng.integers(0, HEIGHT, n).astype(np.uint16)
    p = np.where(rng.random(n) < 0.5, 1, -1).astype(np.int8)
    return EventArrays(t, x, y, p)


def header(ns: int) -> dict:
    return {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": ""}


def write_recording(path: Path, events: EventArrays, seconds: float, compression: CompressionType) -> None:
    rng = np.random.default_rng(1)
    with open(path, "wb") as f:
        writer = Writer(f, compression=compression)
        schema = {ty: writer.register_msgdef(ty, msgdefs.definition(ty))
                  for ty in (msgdefs.EVENT_PACKET, msgdefs.IMAGE, msgdefs.JOINT_STATE)}
        cuts = np.flatnonzero(np.diff(events.t // 1000)) + 1
        bounds = list(zip(np.concatenate([[0], cuts]), np.append(cuts, len(events))))
        frames = np.arange(0, int(seconds * 1e6), 33_333)
        joints = np.arange(0, int(seconds * 1e6), 10_000)
        image = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8).tobytes()
        encoder = Evt3Encoder()
        streams = sorted([(int(events.t[b - 1]), 0, (a, b)) for a, b in bounds] + [(int(t), 1, None) for t in frames]
                         + [(int(t), 2, None) for t in joints])
        for t_us, kind, span in streams:
            ns = HOST0_NS + t_us * 1000
            if kind == 0:
                a, b = span
                words = encoder.encode(EventArrays(events.t[a:b], events.x[a:b], events.y[a:b], events.p[a:b]))
                writer.write_message("/events", schema[msgdefs.EVENT_PACKET], {
                    "header": header(ns), "height": HEIGHT, "width": WIDTH, "seq": 0, "time_base": 0,
                    "encoding": "evt3", "is_bigendian": False, "events": words.tobytes()}, log_time=ns)
            elif kind == 1:
                writer.write_message("/image", schema[msgdefs.IMAGE], {
                    "header": header(ns), "height": 120, "width": 160, "encoding": "rgb8", "is_bigendian": 0,
                    "step": 480, "data": image}, log_time=ns)
            else:
                writer.write_message("/joint_states", schema[msgdefs.JOINT_STATE], {
                    "header": header(ns), "name": [f"j{i}" for i in range(7)], "position": [0.1 * t_us * 1e-6] * 7,
                    "velocity": [], "effort": []}, log_time=ns)
        writer.finish()


def bare_read(path: Path) -> int:
    n = 0
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages():
            n += len(message.data)
    return n


def rosbags_decode(path: Path) -> int:
    """The event topic read by rosbags' reader and decoded message by message (the path a bag folder in mcap
    storage would take through rosbags): the same events as ours."""
    from rosbags.highlevel import AnyReader

    from echo_data.io.event_messages import EventTopicDecoder

    with AnyReader([path]) as reader:
        connections = [c for c in reader.connections if c.msgtype == msgdefs.EVENT_PACKET]
        decoder = EventTopicDecoder(msgdefs.EVENT_PACKET, connections[0].msgcount)
        for _, log_time, data in reader.messages(connections=connections):
            decoder.add(data, log_time)
    return len(decoder.finish().events)


def best(fn, repeats: int, out: Path | None = None) -> float:
    """Shortest of `repeats` calls of fn; `out` (what fn writes) is deleted after each call, outside the timing."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
        if out is not None:
            shutil.rmtree(out)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--events", type=int, default=8_000_000)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="echo-bench-mcap-"))
    try:
        events = sensor_events(args.events, args.seconds, np.random.default_rng(0))
        warm = work / "warm.mcap"
        write_recording(warm, EventArrays(*(getattr(events, k)[:20000] for k in "txyp")), 0.2, CompressionType.NONE)
        import_recordings([warm], work / "warm", progress=False)  # compiled decoders loaded before timing
        for compression in (CompressionType.ZSTD, CompressionType.NONE):
            path = work / f"rec-{compression.name.lower()}.mcap"
            write_recording(path, events, args.seconds, compression)
            read_s = best(lambda: bare_read(path), args.repeats)
            rosbags_s = best(lambda: rosbags_decode(path), args.repeats)
            out = work / "ds"

            def run_decode():
                rec = read_recording(McapSource([path]), TopicChoice())
                return build_episodes(rec, ImportConfig(), 0, True, path)[0]

            import_s = best(lambda: import_recordings([path], out, progress=False), args.repeats, out)
            decode_s = best(run_decode, args.repeats)
            episodes = run_decode()
            write_s = best(lambda: DatasetWriter(out, {}, episodes[0].rgb.shape[1:3], (HEIGHT, WIDTH)).write_shard(
                episodes), args.repeats, out)
            mev = len(events) / 1e6
            print(f"{compression.name.lower():>5} chunks: {path.stat().st_size / 2**20:.0f} MiB, {mev:.1f} M events | "
                  f"bare mcap read {read_s:.3f} s ({mev / read_s:.0f} Mev/s) | import {import_s:.3f} s "
                  f"({mev / import_s:.1f} Mev/s) = read + decode {decode_s:.3f} s + store write {write_s:.3f} s | "
                  f"import / read = {import_s / read_s:.2f}x; decoding and writing beyond the read = "
                  f"{(import_s - read_s) / read_s:.2f}x the read (target <= 2x) | events read by rosbags and decoded "
                  f"{rosbags_s:.3f} s: ours (read + decode {decode_s:.3f} s) {rosbags_s / decode_s:.1f}x faster")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
