"""Event topics of a recording decoded into one event stream on its own clock, with what is needed to place it on
the host clock: `event_camera_msgs/msg/EventPacket` (and its former name `event_array_msgs/msg/EventArray`) in the
encodings evt3, mono, libcaer and libcaer_cmp; `dvs_msgs/msg/EventArray` and `prophesee_event_msgs/msg/EventArray`.
Messages come as CDR (ROS 2) or, with ros1=True, in the ROS 1 wire format.

Packets are decoded in the order the recorder wrote them (EVT3 and libcaer_cmp are stateful: a packet continues
the previous one's state). Clocks (stamps and offsets in integer ns):
  evt3  events carry sensor time only (the packet's time_base is undefined for evt3). The metavision driver
        stamps a packet with the host time at which its first buffer arrived, a positive, varying latency after
        the packet's first event, so offset = min over packets of (stamp - anchor event's sensor time), the
        latency-free envelope, with the anchor the packet's first event (`stamp_anchor="first"`, the driver's rule
        since late 2022) or its last (`"last"`, older drivers and recorders that stamp on send).
  mono  event time = time_base + dt on the sensor clock, and the best host estimate is stamp + dt
        (event_camera_msgs README), so offset = median over packets of (stamp - time_base).
  libcaer, libcaer_cmp: time_base is host time (driver start plus the sensor time's high bits): offset = 0.
  dvs / prophesee EventArray: every event carries its own host (ROS) time stamp; offset = 0.
A header stamp of 0 (publisher left it unset) is replaced by the message's log time. External triggers (evt3
EXT_TRIGGER words) come out beside the events, on the same clock.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from echo_data.io import msgdefs, ros1
from echo_data.io.cdr import CdrCursor, CdrError, read_cd_events, read_event_packet
from echo_data.io.mcap_files import MessageRun
from echo_data.store.episode import EventArrays, TriggerArrays

if TYPE_CHECKING:  # the compiled decoders load numba: imported where an encoding needs them
    from echo_data.io.caer import LibcaerCmpDecoder
    from echo_data.io.evt3_pipeline import Evt3Pipeline

ENCODINGS = ("evt3", "mono", "libcaer", "libcaer_cmp")
STAMP_ANCHORS = ("first", "last")


@dataclass
class EventStream:
    """A recording's events on their own clock, plus the clock offset that maps them to host time.

    events.t: int64 in units of `t_unit_ns` (1000 for evt3 and libcaer_cmp, whose times count us; 1 otherwise), in
    stream order; host time in ns = t * t_unit_ns + offset_ns; triggers.t likewise. width, height: sensor size in
    pixels. `sorted` is True when the times are known not to decrease; else check.
    """

    encoding: str
    width: int
    height: int
    events: EventArrays
    t_unit_ns: int
    offset_ns: int
    clock: str  # "sensor" (offset estimated from header stamps) or "host"
    packets: int
    sorted: bool = False
    latency_ns: int = 0  # median stamp lag behind the anchor event of a packet, after the offset (evt3)
    dropped_off_sensor: int = 0
    untimed_words: int = 0
    stamp_anchor: str = ""
    triggers: TriggerArrays = field(default_factory=TriggerArrays.empty)

    def host_us(self) -> tuple[np.ndarray, int]:
        """(t, shift): every event's host time in us (floored) is t + shift, with t an (N,) int64 array the caller
        may change in place. For t counted in us, t is events.t itself and shift = floor(offset / 1000) (exact):
        no pass over the largest array, and the caller folds the shift into its own."""
        if self.t_unit_ns == 1000:
            return self.events.t, self.offset_ns // 1000
        return (self.events.t + self.offset_ns) // 1000, 0  # t in ns

    def trigger_host_us(self) -> np.ndarray:
        """(T,) int64 host time in us (floored) of every trigger."""
        return (self.triggers.t * self.t_unit_ns + self.offset_ns) // 1000


class EventTopicDecoder:
    """Feed it one topic's messages in file order with `add` (or a chunk's at once with `add_run`), then call
    `finish`. msg_type: one of EVENT_TYPES; expected_messages: how many the recording's summary announces, if it
    does (sizes the evt3 output once).

    evt3 payloads go to an Evt3Pipeline, which decodes them on a worker thread while the reading goes on.
    """

    def __init__(self, msg_type: str, expected_messages: int | None = None, stamp_anchor: str = "first",
                 ros1_format: bool = False):
        if stamp_anchor not in STAMP_ANCHORS:
            raise ValueError(f"stamp_anchor must be one of {STAMP_ANCHORS}, not {stamp_anchor!r}")
        self.msg_type = msg_type
        self.expected_messages = expected_messages
        self.stamp_anchor = stamp_anchor
        self.ros1_format = ros1_format
        self.encoding = ""
        self.width = self.height = 0
        self._parts: list[EventArrays] = []
        self._stamps: list[int] = []
        self._time_bases: list[int] = []  # mono: per packet
        self._evt3: Evt3Pipeline | None = None
        self._cmp: LibcaerCmpDecoder | None = None
        self._dropped = 0

    def add(self, data: bytes | memoryview, log_time_ns: int) -> None:
        """Decode one message. Raises ValueError (CdrError) for a malformed or unsupported message."""
        if self.msg_type in msgdefs.PACKET_TYPES:
            reader = ros1.read_event_packet if self.ros1_format else read_event_packet
            stamp, height, width, time_base, encoding, big_endian, payload = reader(data)
            self._set_geometry(encoding, width, height)
            self._add_packet(encoding, payload, big_endian, time_base)
        else:
            if self.ros1_format:
                stamp, height, width, events = ros1.read_event_array(data)
            else:
                cur = CdrCursor(data)
                stamp = cur.header_ns()
                height, width = cur.u32(), cur.u32()
                events = read_cd_events(cur)
            self._set_geometry("events", width, height)
            self._keep_on_sensor(EventArrays(*events))
        self._stamps.append(stamp or int(log_time_ns))

    def _add_packet(self, encoding: str, payload: memoryview, big_endian: bool, time_base: int) -> None:
        if encoding == "evt3":
            payload = payload[: len(payload) // 2 * 2]
            if big_endian:
                payload = memoryview(np.frombuffer(payload, ">u2").astype("<u2").tobytes())
            self._evt3_pipeline().add(payload)
        elif encoding == "mono":
            self._add_mono(payload, big_endian, time_base)
        elif encoding == "libcaer":
            from echo_data.io.caer import decode_libcaer

            events, _ = decode_libcaer(payload, time_base)
            self._keep_on_sensor(events)
        else:  # libcaer_cmp
            if self._cmp is None:
                from echo_data.io.caer import LibcaerCmpDecoder

                self._cmp = LibcaerCmpDecoder(self.width, self.height)
            self._parts.append(self._cmp.decode(payload, time_base))

    def _evt3_pipeline(self) -> Evt3Pipeline:
        if self._evt3 is None:
            from echo_data.io.evt3_pipeline import Evt3Pipeline

            self._evt3 = Evt3Pipeline(self.width, self.height, self.expected_messages)
        return self._evt3

    def add_run(self, run: MessageRun, log_times_ns: np.ndarray) -> None:
        """Decode a chunk's messages at once: little-endian evt3 packets have their headers read in compiled code
        and their payloads handed over as offsets; any other run goes message by message through `add`."""
        heads = None
        if self.msg_type in msgdefs.PACKET_TYPES:
            from echo_data.io.cdr_packets import evt3_packet_heads

            heads = evt3_packet_heads(run.data, run.starts, run.ends)
        if (heads is None or not heads[-1].all() or self.encoding not in ("", "evt3")
                or len(set(heads[1].tolist())) > 1 or len(set(heads[2].tolist())) > 1):
            for i in range(len(run)):  # the message-by-message path, and its errors
                self.add(run.message(i), int(log_times_ns[i]))
            return
        stamp, height, width, first, last, _ = heads
        self._set_geometry("evt3", int(width[0]), int(height[0]))
        self._evt3_pipeline().add_packets(run.data, first, last)
        self._stamps.extend(np.where(stamp == 0, log_times_ns, stamp).tolist())

    def _set_geometry(self, encoding: str, width: int, height: int) -> None:
        if self.msg_type in msgdefs.PACKET_TYPES and encoding not in ENCODINGS:
            raise CdrError(f"EventPacket encoding '{encoding}' is not supported (supported: {', '.join(ENCODINGS)})")
        if not self.encoding:
            if width < 1 or height < 1:
                raise CdrError(f"event message says the sensor is {width}x{height}")
            self.encoding, self.width, self.height = encoding, int(width), int(height)
        elif (encoding, width, height) != (self.encoding, self.width, self.height):
            raise CdrError(f"event messages switch from {self.encoding} {self.width}x{self.height} to "
                           f"{encoding} {width}x{height} within one topic")

    def _keep_on_sensor(self, events: EventArrays) -> None:
        inside = (events.x < self.width) & (events.y < self.height)
        if not inside.all():
            self._dropped += int(np.count_nonzero(~inside))
            events = EventArrays(events.t[inside], events.x[inside], events.y[inside], events.p[inside])
        self._parts.append(events)

    def _add_mono(self, payload: memoryview, big_endian: bool, time_base: int) -> None:
        """64-bit words: dt ns bits 0-31, x bits 32-47, y bits 48-62, polarity bit 63 (event_camera_codecs)."""
        packed = np.frombuffer(payload[: len(payload) // 8 * 8], ">u8" if big_endian else "<u8")
        t = np.int64(time_base) + (packed & 0xFFFFFFFF).astype(np.int64)
        x = ((packed >> 32) & 0xFFFF).astype(np.uint16)
        y = ((packed >> 48) & 0x7FFF).astype(np.uint16)
        p = np.where(packed >> 63, 1, -1).astype(np.int8)
        self._keep_on_sensor(EventArrays(t, x, y, p))
        self._time_bases.append(time_base)

    def finish(self) -> EventStream:
        """The decoded stream with its estimated clock offset."""
        stamps = np.asarray(self._stamps, np.int64)
        packets = len(stamps)
        if self.encoding == "evt3":
            events, ends = self._evt3.finish()
            decoder = self._evt3.decoder
            starts = np.concatenate([[0], ends[:-1]])
            has = ends > starts
            anchor = starts[has] if self.stamp_anchor == "first" else ends[has] - 1
            lag = stamps[has] - events.t[anchor] * 1000
            offset = int(lag.min()) if len(lag) else 0
            return EventStream("evt3", self.width, self.height, events, 1000, offset, "sensor", packets,
                               sorted=decoder.events_out_of_order == 0,
                               latency_ns=int(np.median(lag - offset)) if len(lag) else 0,
                               dropped_off_sensor=decoder.dropped_off_sensor, untimed_words=decoder.skipped_words,
                               stamp_anchor=self.stamp_anchor, triggers=decoder.triggers())
        events = EventArrays.concatenate(self._parts).typed()
        if self.encoding == "mono":
            offset = int(np.round(np.median(stamps - np.asarray(self._time_bases, np.int64))))
            return EventStream("mono", self.width, self.height, events, 1, offset, "sensor", packets,
                               dropped_off_sensor=self._dropped)
        if self.encoding == "libcaer_cmp":
            return EventStream("libcaer_cmp", self.width, self.height, events, 1000, 0, "host", packets,
                               dropped_off_sensor=self._cmp.dropped_off_sensor, untimed_words=self._cmp.unknown_words)
        return EventStream(self.encoding, self.width, self.height, events, 1, 0, "host", packets,
                           dropped_off_sensor=self._dropped)
