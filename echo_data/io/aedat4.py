"""iniVation AEDAT 4.0 recordings (DV software, dv-processing), decoded by the `aedat` package: the first stream of
each type is read, times are the file's us on the camera's clock.

  events    t, x, y, on                      -> events
  frame     grayscale (L), RGB or RGBA, t    -> RGB frames (gray repeated into three channels)
  imus      accelerometer (g), gyroscope (deg/s), temperature (C) -> IMU samples in m/s^2, rad/s
  triggers  t, source (dv::TriggerType)      -> external triggers: EXTERNAL_SIGNAL_* on channel 0,
                                                EXTERNAL_GENERATOR_* on channel 1; frame and exposure markers and
                                                timestamp resets are counted, not kept
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from echo_data.io.event_messages import EventStream
from echo_data.io.mcap_files import ReadStats
from echo_data.store.episode import EventArrays, ImuSamples, TriggerArrays
from echo_data.store.errors import DatasetError

MAGIC = b"#!AER-DAT4.0"
G = 9.80665
# dv::TriggerType -> (channel, polarity)
TRIGGER_KINDS = {1: (0, 1), 2: (0, -1), 3: (0, 1), 4: (1, 1), 5: (1, -1)}


def _rgb(frame: dict) -> np.ndarray:
    pixels = np.asarray(frame["pixels"])
    if pixels.dtype != np.uint8:  # 16-bit gray: keep the high byte
        pixels = (pixels >> 8).astype(np.uint8)
    if pixels.ndim == 2:
        return np.repeat(pixels[:, :, None], 3, axis=2)
    return np.ascontiguousarray(pixels[:, :, :3])


def read_aedat4(path: Path, on_bytes=lambda n: None) -> dict:
    """Decode the file: {"events": EventStream, "frames": [(t us, rgb)], "imu": ImuSamples (t us) or None,
    "stats": ReadStats, "details": counts for the report}. Raises DatasetError for a file aedat cannot read."""
    import aedat

    path = Path(path)
    size = path.stat().st_size
    stats = ReadStats(path, size)
    try:
        decoder = aedat.Decoder(str(path))
        streams = decoder.id_to_stream()
    except Exception as exc:  # noqa: BLE001 - the decoder's own error types
        raise DatasetError(path, f"aedat cannot read this AEDAT 4.0 file ({exc})", "check the file") from None
    first = {}
    for sid, info in sorted(streams.items()):
        first.setdefault(info["type"], (sid, info))
    if "events" not in first:
        kinds = ", ".join(sorted(first)) or "none"
        raise DatasetError(path, f"no event stream (streams: {kinds})", "record the camera's events")
    width, height = first["events"][1]["width"], first["events"][1]["height"]
    ids = {kind: sid for kind, (sid, _) in first.items()}
    events, frames, imus, triggers = [], [], [], []
    try:
        for packet in decoder:
            sid = packet["stream_id"]
            if sid == ids.get("events") and "events" in packet:
                events.append(packet["events"])
            elif sid == ids.get("frame") and "frame" in packet:
                frames.append((int(packet["frame"]["t"]), _rgb(packet["frame"])))
            elif sid == ids.get("imus") and "imus" in packet:
                imus.append(packet["imus"])
            elif sid == ids.get("triggers") and "triggers" in packet:
                triggers.append(packet["triggers"])
        stats.complete = True
    except Exception as exc:  # noqa: BLE001 - a cut file: keep the packets before the damage
        stats.error = f"the packet after the last one imported is damaged or cut ({exc})"
        stats.cut_record_kind = "AEDAT4 packet"
    stats.bytes_read = size  # the decoder does not say where it stopped
    on_bytes(size)
    ev = np.concatenate(events) if events else np.zeros(0, np.dtype([("t", "<u8"), ("x", "<u2"), ("y", "<u2"), ("on", "?")]))
    arrays = EventArrays(ev["t"].astype(np.int64), ev["x"].astype(np.uint16), ev["y"].astype(np.uint16),
                         np.where(ev["on"], 1, -1).astype(np.int8))
    inside = (arrays.x < width) & (arrays.y < height)
    dropped = int(np.count_nonzero(~inside))
    if dropped:
        arrays = EventArrays(*(getattr(arrays, k)[inside] for k in "txyp"))
    tr = np.concatenate(triggers) if triggers else np.zeros(0, np.dtype([("t", "<u8"), ("source", "u1")]))
    kinds = np.array([TRIGGER_KINDS.get(int(s), (-1, 0)) for s in tr["source"]], np.int64).reshape(-1, 2)
    kept = kinds[:, 0] >= 0
    trig = TriggerArrays(tr["t"][kept].astype(np.int64), kinds[kept, 0].astype(np.int16),
                         kinds[kept, 1].astype(np.int8))
    imu = None
    if imus:
        s = np.concatenate(imus)
        accel = np.stack([s[f"accelerometer_{a}"] for a in "xyz"], axis=1) * G
        gyro = np.deg2rad(np.stack([s[f"gyroscope_{a}"] for a in "xyz"], axis=1))
        imu = ImuSamples(s["t"].astype(np.int64), accel.astype(np.float32), gyro.astype(np.float32),
                         s["temperature"].astype(np.float32))
    t = arrays.t
    stream = EventStream("aedat4", int(width), int(height), arrays, 1000, 0, "sensor", len(events),
                         sorted=bool(len(t) < 2 or not np.less(t[1:], t[:-1]).any()), dropped_off_sensor=dropped,
                         triggers=trig)
    details = {"streams": {kind: sid for kind, sid in ids.items()}, "triggers_not_kept": int(np.count_nonzero(~kept)),
               "imu_samples": 0 if imu is None else len(imu), "frames": len(frames)}
    return {"events": stream, "frames": frames, "imu": imu, "stats": stats, "details": details}
