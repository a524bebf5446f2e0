"""The records of a decompressed MCAP chunk as arrays (opcode, body start and end, channel, log time), compiled: a
chunk of ~10k event messages is indexed without a Python call per record (mcap_files.Chunk)."""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _u64(data, pos):
    v = np.uint64(0)
    for b in range(8):
        v |= np.uint64(data[pos + b]) << np.uint64(8 * b)
    return v


@numba.njit(cache=True, nogil=True)
def index_records(data):
    """(opcode, start, end, channel id, log time ns) of every record in decompressed chunk bytes, start..end being
    its body (for a message: its data; channel id and log time are 0 for other records), and the byte where the
    walk stopped: len(data) unless a record runs past the end or a message is shorter than its header."""
    size = data.shape[0]
    count = 0
    pos = 0
    while pos + 9 <= size:  # first count the records, so the index takes only the memory it needs
        length = _u64(data, pos + 1)
        if length > np.uint64(size - pos - 9):
            break
        pos += 9 + np.int64(length)
        count += 1
    opcodes = np.empty(count, np.uint8)
    starts = np.empty(count, np.int64)
    ends = np.empty(count, np.int64)
    channels = np.zeros(count, np.int64)
    log_times = np.zeros(count, np.int64)
    n = 0
    pos = 0
    while n < count:
        length = _u64(data, pos + 1)
        start = pos + 9
        end = start + np.int64(length)
        opcodes[n] = data[pos]
        if data[pos] == 5:  # MESSAGE: channel id u16, sequence u32, log time u64, publish time u64, data
            if end - start < 22:
                break
            channels[n] = np.int64(data[start]) | (np.int64(data[start + 1]) << 8)
            log_times[n] = np.int64(_u64(data, start + 6))
            start += 22
        starts[n] = start
        ends[n] = end
        n += 1
        pos = end
    return opcodes[:n], starts[:n], ends[:n], channels[:n], log_times[:n], pos
