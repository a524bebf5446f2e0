"""Prophesee / DVSense `.raw` recordings: an ASCII header, then EVT 3.0 or EVT 2.0 words to the end of the file.

The header is lines of `% keyword value`, ended by `% end` or by the first line that does not start with `% `
(docs.prophesee.ai, "RAW File Format"). Read from it: the encoding (`% format EVT3;height=720;width=1280`, or
`% evt 3.0` / `% evt 2.0` in older files), the sensor size (the format's options, `% geometry WxH`, or the
camera plugin of older files), and DVSense DVSync's `% dvs_start_timestamp` and `% aps_start_timestamp`: the
sensor clock (us) at the start of the recording, whose high bits the 24-bit EVT3 time does not carry, and the
same clock at the first frame of the paired `.mp4`. Events are timed on that clock (t_unit 1000 ns: one us).

There is no index or footer, so a file cut anywhere (a killed recorder, a partial copy) is a readable prefix: the
words up to the cut are decoded and the bytes of a partial last word are reported as lost. A stream that starts in
the middle (no time words before its first events) reports the words it could not time.
"""
from __future__ import annotations

import mmap
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from echo_data.io.event_messages import EventStream
from echo_data.io.evt2 import Evt2Decoder
from echo_data.io.evt3 import ROOM, Evt3Decoder, empty_events
from echo_data.io.mcap_files import ReadStats
from echo_data.store.episode import EventArrays
from echo_data.store.errors import DatasetError

HEADER_LIMIT = 1 << 20  # a header longer than this is not a header
SUPPORTED = "EVT 3.0, EVT 2.0"
# sensor size (width, height) of the camera plugins of files whose header has no geometry
PLUGIN_SIZES = {"gen3": (640, 480), "gen31": (640, 480), "gen41": (1280, 720), "imx636": (1280, 720),
                "imx646": (1280, 720), "imx8": (320, 320), "genx320": (320, 320), "imx462": (1280, 720)}


@dataclass(frozen=True)
class RawHeader:
    """What the header of a .raw file says; data_offset is the byte where the words start."""

    fields: dict[str, str]
    data_offset: int
    evt: str  # "3.0" or "2.0"
    width: int
    height: int
    dvs_start_us: int | None
    aps_start_us: int | None


def _plugin_size(plugin: str) -> tuple[int, int] | None:
    for key, size in PLUGIN_SIZES.items():
        if f"_{key}" in plugin:
            return size
    return None


def parse_header(buf, path: Path, sensor_size: tuple[int, int] | None = None) -> RawHeader:
    """The header of a .raw file mapped in `buf`. sensor_size (width, height) is used where the header has none.
    Raises DatasetError for an unsupported encoding or an unknown sensor size."""
    fields: dict[str, str] = {}
    pos = 0
    size = len(buf)
    while pos < min(size, HEADER_LIMIT) and buf[pos: pos + 2] == b"% ":
        end = bytes(buf[pos: min(size, pos + 4096)]).find(b"\n")
        if end < 0:
            raise DatasetError(path, "the header ends inside a line (the file is cut in its header)",
                               "copy the whole file")
        line = bytes(buf[pos + 2: pos + end]).decode("ascii", "replace").rstrip("\r")
        pos += end + 1
        if line == "end":
            break
        key, _, value = line.partition(" ")
        fields[key] = value.strip()
    fmt = fields.get("format", "")
    name, *options = fmt.split(";") if fmt else [""]
    opts = dict(o.split("=", 1) for o in options if "=" in o)
    evt = {"EVT3": "3.0", "EVT2": "2.0", "EVT21": "2.1"}.get(name.upper(), name) if name else fields.get("evt", "")
    if evt not in ("3.0", "2.0"):
        what = f"encoding '{name or fields.get('evt') or 'none given'}'"
        raise DatasetError(path, f"a Prophesee RAW file in {what}, which is not supported",
                           f"supported: {SUPPORTED}; record in EVT 3.0 or EVT 2.0 (the camera's format setting)")
    width = height = 0
    if "width" in opts and "height" in opts:
        width, height = int(opts["width"]), int(opts["height"])
    elif "x" in fields.get("geometry", ""):
        width, height = (int(v) for v in fields["geometry"].split("x"))
    elif sensor_size is not None:
        width, height = sensor_size
    elif _plugin_size(fields.get("plugin_name", "")):
        width, height = _plugin_size(fields["plugin_name"])
    if sensor_size is not None:
        width, height = sensor_size
    if width < 1 or height < 1:
        raise DatasetError(path, f"the header gives no sensor size (plugin '{fields.get('plugin_name', '')}')",
                           "pass it with --sensor-size WIDTHxHEIGHT")

    def stamp(key: str) -> int | None:
        return int(fields[key]) if fields.get(key, "").isdigit() else None

    return RawHeader(fields, pos, evt, width, height, stamp("dvs_start_timestamp"), stamp("aps_start_timestamp"))


def _mapped(path: Path):
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size == 0:
            return memoryview(b"")
        return memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))


def read_raw(path: Path, sensor_size: tuple[int, int] | None = None, on_bytes=lambda n: None
             ) -> tuple[RawHeader, EventStream, ReadStats]:
    """Decode every word of a .raw file: (header, the events on the sensor clock in us, what was read)."""
    path = Path(path)
    buf = _mapped(path)
    header = parse_header(buf, path, sensor_size)
    word = 2 if header.evt == "3.0" else 4
    n = (len(buf) - header.data_offset) // word
    data = np.frombuffer(buf, np.uint8, n * word, header.data_offset)
    stats = ReadStats(path, len(buf), bytes_read=header.data_offset + n * word)
    stats.complete = stats.bytes_lost == 0
    if not stats.complete:
        stats.error = f"the file ends inside a {word}-byte word"
    if header.evt == "3.0":
        decoder = Evt3Decoder(header.width, header.height)
        words = data.view("<u2")
        if header.dvs_start_us is not None:
            decoder.set_epoch_near(header.dvs_start_us, words[: 1 << 16])
        out, rows, _ = decoder.decode_into(words, None, empty_events(n + ROOM), 0)
        events = EventArrays(out.t[:rows], out.x[:rows], out.y[:rows], out.p[:rows])
    else:
        decoder = Evt2Decoder(header.width, header.height)
        events = decoder.decode(data.view("<u4"))
    on_bytes(len(buf))
    stream = EventStream(f"raw evt{header.evt}", header.width, header.height, events, 1000, 0, "sensor", 1,
                         sorted=decoder.events_out_of_order == 0, dropped_off_sensor=decoder.dropped_off_sensor,
                         untimed_words=decoder.skipped_words, triggers=decoder.triggers())
    return header, stream, stats
