"""Replay indices drawn in compiled code, the same numbers as ``Generator.integers``.

A training step draws its mini-batch rows with ``rng.integers(0, n, 32)``. NumPy spends
about 4 us of that call in argument handling, for 32 numbers. :func:`uniform_indices`
draws the same numbers from the same generator state in about 0.8 us (measured on this
project's machine).

How: for a range below 2^32, NumPy's bounded integers are Lemire's multiply-and-reject
method on 32-bit draws of the bit generator (``random_bounded_uint64_fill`` in NumPy's
``distributions.c``). The kernel below repeats that method. It takes its 32-bit draws from
the bit generator's own C function (``BitGenerator.ctypes.next_uint32``, called through its
address) on the generator's own state, so the generator is left exactly where ``integers``
would leave it. Any other bit generator than PCG64, or a range above 2^32, goes to
``integers`` itself. ``tests/test_fast_random.py`` checks the equality on many ranges,
with other draws in between; ``tests/test_agents.py`` checks that training with
:meth:`~cyberplayer.learn.numpy_learner.FastQLearner.replay_step` is the same to the bit.
"""

from __future__ import annotations

import ctypes

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

#: The address of PCG64's ``next_uint32(state)`` C function: one function serves every
#: PCG64 instance; only the state pointer differs. Passed to compiled code as an integer
#: (a ctypes function argument costs the dispatcher about 2 us per call; measured).
NEXT_UINT32 = int(ctypes.cast(np.random.PCG64().ctypes.next_uint32, ctypes.c_void_p).value or 0)
if not NEXT_UINT32:  # pragma: no cover - NumPy always exposes it
    raise ImportError("NumPy's PCG64 exposes no next_uint32 function")


@intrinsic
def call_next_uint32(typingctx, fn_address, state_address):  # pragma: no cover - compiled
    """``uint32 fn(void *state)`` called through its address (both are integers)."""
    sig = types.uint32(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        void_p = ir.IntType(8).as_pointer()
        fn = builder.inttoptr(args[0], ir.FunctionType(ir.IntType(32), [void_p]).as_pointer())
        return builder.call(fn, [builder.inttoptr(args[1], void_p)])

    return sig, codegen


@numba.njit(cache=True)
def lemire_fill(next_uint32, state, high, out):  # pragma: no cover - compiled
    """``out[i]`` uniform in ``[0, high)``, ``1 <= high <= 2^32``, NumPy's algorithm."""
    rng = np.uint64(high - 1)
    rng_excl = rng + np.uint64(1)
    low32 = np.uint64(0xFFFFFFFF)
    for i in range(out.size):
        if rng == 0:
            out[i] = 0
            continue
        m = np.uint64(call_next_uint32(next_uint32, state)) * rng_excl  # type: ignore[call-arg]
        leftover = m & low32
        if leftover < rng_excl:
            threshold = (low32 - rng) % rng_excl
            while leftover < threshold:
                m = np.uint64(call_next_uint32(next_uint32, state)) * rng_excl
                leftover = m & low32
        out[i] = np.int64(m >> np.uint64(32))


def uniform_indices(rng: np.random.Generator, high: int, size: int) -> NDArray[np.int64]:
    """``rng.integers(0, high, size)``: the same numbers, and the same state after."""
    bg = rng.bit_generator
    if type(bg) is not np.random.PCG64 or not 1 <= high <= 2**32:
        return rng.integers(0, high, size)
    out = np.empty(size, np.int64)
    lemire_fill(NEXT_UINT32, bg.ctypes.state_address, high, out)
    return out
