"""Counter-based random numbers for the compiled event kernel: SplitMix64 evaluated at (key, index).

A uniform draw is a pure function of a 64-bit key and an integer index, so the kernel needs no random state and no
pre-drawn arrays, and its output does not depend on how calls interleave. SplitMix64 (Steele et al., 2014) is the
state-to-output mix of Java's SplittableRandom and passes BigCrush.
"""
from __future__ import annotations

import numba
import numpy as np

_MASK = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_MIX1 = 0xBF58476D1CE4E5B9
_MIX2 = 0x94D049BB133111EB
# The same constants as uint64 scalars, which numba compiles as typed constants.
_GOLDEN_U64, _MIX1_U64, _MIX2_U64 = np.uint64(_GOLDEN), np.uint64(_MIX1), np.uint64(_MIX2)
_S11, _S27, _S30, _S31 = np.uint64(11), np.uint64(27), np.uint64(30), np.uint64(31)


def mix64(z: int) -> int:
    """SplitMix64's finaliser on a Python int (taken mod 2**64): derives independent keys from seeds and counters."""
    z = (z + _GOLDEN) & _MASK
    z = ((z ^ (z >> 30)) * _MIX1) & _MASK
    z = ((z ^ (z >> 27)) * _MIX2) & _MASK
    return z ^ (z >> 31)


def derive_key(*parts: int) -> np.uint64:
    """A 64-bit key from a sequence of integers (seed, episode counter, step counter, ...)."""
    key = 0
    for part in parts:
        key = mix64(key ^ (int(part) & _MASK))
    return np.uint64(key)


@numba.njit(cache=True, nogil=True)
def uniform(key, index):
    """Uniform float64 in [0, 1) for uint64 key and non-negative int64 index; distinct indices are independent."""
    z = key + np.uint64(index) * _GOLDEN_U64
    z = (z ^ (z >> _S30)) * _MIX1_U64
    z = (z ^ (z >> _S27)) * _MIX2_U64
    z = z ^ (z >> _S31)
    return np.float64(z >> _S11) * (1.0 / 9007199254740992.0)
