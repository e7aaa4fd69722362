"""Replay indices drawn in compiled code, the same numbers as ``Generator.integers``.

A training step draws its mini-batch rows with ``rng.integers(0, n, 32)``. NumPy spends
about 4 us of that call in argument handling, for 32 numbers. :func:`uniform_indices`
draws the same numbers from the same generator state in about 1.5 us (measured on this
project's machine).

How: for a range below 2^32, NumPy's bounded integers are Lemire's multiply-and-reject
method on 32-bit draws of the bit generator (``random_bounded_uint64_fill`` in NumPy's
``distributions.c``). The kernel below repeats that method, and takes its 32-bit draws from
the bit generator's own C function (``BitGenerator.ctypes.next_uint32``) on the
generator's own state. So the generator is left exactly where ``integers`` would leave it.
Any other bit generator than PCG64, or a range of 2^32 or more, goes to ``integers``
itself. ``tests/test_agents.py`` checks the equality on many ranges, with other draws in
between.
"""

from __future__ import annotations

import ctypes

import numba
import numpy as np
from numpy.typing import NDArray

#: PCG64's ``next_uint32`` as a C function of the state address: one C function serves
#: every PCG64 instance; only the state pointer differs.
_ADDRESS = ctypes.cast(np.random.PCG64().ctypes.next_uint32, ctypes.c_void_p).value
if not _ADDRESS:  # pragma: no cover - NumPy always exposes it
    raise ImportError("NumPy's PCG64 exposes no next_uint32 function")
_NEXT_UINT32 = ctypes.CFUNCTYPE(ctypes.c_uint32, ctypes.c_uint64)(_ADDRESS)


@numba.njit(cache=True)
def _lemire_fill(next_uint32, state, high, out):  # pragma: no cover - compiled
    """``out[i]`` uniform in ``[0, high)``, ``1 <= high <= 2^32``, NumPy's algorithm."""
    rng = np.uint64(high - 1)
    rng_excl = rng + np.uint64(1)
    low32 = np.uint64(0xFFFFFFFF)
    for i in range(out.size):
        if rng == 0:
            out[i] = 0
            continue
        m = np.uint64(next_uint32(state)) * rng_excl
        leftover = m & low32
        if leftover < rng_excl:
            threshold = (low32 - rng) % rng_excl
            while leftover < threshold:
                m = np.uint64(next_uint32(state)) * rng_excl
                leftover = m & low32
        out[i] = np.int64(m >> np.uint64(32))


def uniform_indices(rng: np.random.Generator, high: int, size: int) -> NDArray[np.int64]:
    """``rng.integers(0, high, size)``: the same numbers, and the same state after."""
    bg = rng.bit_generator
    if type(bg) is not np.random.PCG64 or not 1 <= high <= 2**32:
        return rng.integers(0, high, size)
    out = np.empty(size, np.int64)
    _lemire_fill(_NEXT_UINT32, bg.ctypes.state_address, high, out)
    return out
