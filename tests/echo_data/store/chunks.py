"""Editing chunk files the way a buggy writer would: values changed and the chunk's CRC-32C made to match, so the
content checks (not the checksum) are what finds the fault."""
from pathlib import Path

import google_crc32c
import numpy as np


def read_chunk(file: Path, dtype) -> np.ndarray:
    """The values of a chunk file (its CRC-32C trailer dropped)."""
    return np.frombuffer(Path(file).read_bytes()[:-4], dtype).copy()


def write_chunk_values(file: Path, values: np.ndarray) -> None:
    """Rewrite a chunk file with `values` and their CRC-32C, as our writer would."""
    data = np.ascontiguousarray(values).tobytes()
    Path(file).write_bytes(data + google_crc32c.value(data).to_bytes(4, "little"))
