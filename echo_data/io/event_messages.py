"""Event topics of a recording decoded into one event stream on its own clock, with what is needed to place it on
the host clock: `event_camera_msgs/msg/EventPacket` (encodings evt3 and mono), `dvs_msgs/msg/EventArray` and
`prophesee_event_msgs/msg/EventArray`.

Packets are decoded in the order the recorder wrote them (EVT3 is stateful: a packet continues the previous one's
time, row and vector base). Clocks (stamps and offsets in integer ns):
  evt3  events carry sensor time only (the packet's time_base is undefined for evt3). A packet's header stamp is
        the host time it was sent, which follows its last event by a positive, varying latency, so
        offset = min over packets of (stamp - last event's sensor time): the latency-free envelope.
  mono  event time = time_base + dt on the sensor clock, and the best host estimate is stamp + dt
        (event_camera_msgs README), so offset = median over packets of (stamp - time_base).
  dvs / prophesee EventArray: every event carries its own host (ROS) time stamp; offset = 0.
A header stamp of 0 (publisher left it unset) is replaced by the message's log time.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from echo_data.io import msgdefs
from echo_data.io.cdr import CdrCursor, CdrError, evt3_packet_heads, read_cd_events, read_event_packet
from echo_data.io.evt3_pipeline import Evt3Pipeline
from echo_data.io.mcap_files import MessageRun
from echo_data.store.episode import EventArrays

ENCODINGS = ("evt3", "mono")


@dataclass
class EventStream:
    """A recording's events on their own clock, plus the clock offset that maps them to host time.

    events.t: int64 in units of `t_unit_ns` (1000 for evt3, whose sensor counts us; 1 otherwise), in stream order;
    host time in ns = t * t_unit_ns + offset_ns. width, height: sensor size in pixels. `sorted` is True when the
    times are known not to decrease (an evt3 stream with no event timed before an earlier one); else check.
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
    latency_ns: int = 0  # median stamp lag behind the last event of a packet, after the offset (evt3)
    dropped_off_sensor: int = 0
    untimed_words: int = 0

    def host_us(self) -> tuple[np.ndarray, int]:
        """(t, shift): every event's host time in us (floored) is t + shift, with t an (N,) int64 array the caller
        may change in place. For evt3, t is events.t itself and shift = floor(offset / 1000) (exact, as t counts
        whole us): no pass over the largest array, and the caller folds the shift into its own."""
        if self.t_unit_ns == 1000:
            return self.events.t, self.offset_ns // 1000
        return (self.events.t + self.offset_ns) // 1000, 0  # t in ns


class EventTopicDecoder:
    """Feed it one topic's messages in file order with `add` (or a chunk's at once with `add_run`), then call
    `finish`. msg_type: one of EVENT_TYPES; expected_messages: how many the recording's summary announces, if it
    does (sizes the evt3 output once).

    evt3 payloads go to an Evt3Pipeline, which decodes them on a worker thread while the reading goes on.
    """

    def __init__(self, msg_type: str, expected_messages: int | None = None):
        self.msg_type = msg_type
        self.expected_messages = expected_messages
        self.encoding = ""
        self.width = self.height = 0
        self._parts: list[EventArrays] = []
        self._stamps: list[int] = []
        self._time_bases: list[int] = []  # mono: per packet
        self._evt3: Evt3Pipeline | None = None
        self._dropped = 0

    def add(self, data: bytes | memoryview, log_time_ns: int) -> None:
        """Decode one CDR message. Raises ValueError (CdrError) for a malformed or unsupported message."""
        if self.msg_type == msgdefs.EVENT_PACKET:
            stamp, height, width, time_base, encoding, big_endian, payload = read_event_packet(data)
            self._set_geometry(encoding, width, height)
            if encoding == "evt3":
                payload = payload[: len(payload) // 2 * 2]
                if big_endian:
                    payload = memoryview(np.frombuffer(payload, ">u2").astype("<u2").tobytes())
                if self._evt3 is None:
                    self._evt3 = Evt3Pipeline(self.width, self.height, self.expected_messages)
                self._evt3.add(payload)
            else:
                self._add_mono(payload, big_endian, time_base)
        else:
            cur = CdrCursor(data)
            stamp = cur.header_ns()
            height, width = cur.u32(), cur.u32()
            self._set_geometry("events", width, height)
            self._keep_on_sensor(EventArrays(*read_cd_events(cur)))
        self._stamps.append(stamp or int(log_time_ns))

    def add_run(self, run: MessageRun, log_times_ns: np.ndarray) -> None:
        """Decode a chunk's messages at once: little-endian evt3 packets have their headers read in compiled code
        and their payloads handed over as offsets; any other run goes message by message through `add`."""
        heads = evt3_packet_heads(run.data, run.starts, run.ends) if self.msg_type == msgdefs.EVENT_PACKET else None
        if (heads is None or not heads[-1].all() or self.encoding not in ("", "evt3")
                or len(set(heads[1].tolist())) > 1 or len(set(heads[2].tolist())) > 1):
            for i in range(len(run)):  # the message-by-message path, and its errors
                self.add(run.message(i), int(log_times_ns[i]))
            return
        stamp, height, width, first, last, _ = heads
        self._set_geometry("evt3", int(width[0]), int(height[0]))
        if self._evt3 is None:
            self._evt3 = Evt3Pipeline(self.width, self.height, self.expected_messages)
        self._evt3.add_packets(run.data, first, last)
        self._stamps.extend(np.where(stamp == 0, log_times_ns, stamp).tolist())

    def _set_geometry(self, encoding: str, width: int, height: int) -> None:
        if self.msg_type == msgdefs.EVENT_PACKET and encoding not in ENCODINGS:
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
            has = ends > np.concatenate([[0], ends[:-1]])
            lag = stamps[has] - events.t[ends[has] - 1] * 1000
            offset = int(lag.min()) if len(lag) else 0
            return EventStream("evt3", self.width, self.height, events, 1000, offset, "sensor", packets,
                               sorted=decoder.events_out_of_order == 0,
                               latency_ns=int(np.median(lag - offset)) if len(lag) else 0,
                               dropped_off_sensor=decoder.dropped_off_sensor, untimed_words=decoder.skipped_words)
        events = EventArrays.concatenate(self._parts).typed()
        if self.encoding == "mono":
            offset = int(np.round(np.median(stamps - np.asarray(self._time_bases, np.int64))))
            return EventStream("mono", self.width, self.height, events, 1, offset, "sensor", packets,
                               dropped_off_sensor=self._dropped)
        return EventStream(self.encoding, self.width, self.height, events, 1, 0, "host", packets,
                           dropped_off_sensor=self._dropped)
