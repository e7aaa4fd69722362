"""uniform_indices draws what Generator.integers draws and leaves the same state."""

import numpy as np
import pytest

from cyberplayer.learn.fast_random import uniform_indices


def test_same_numbers_and_state_as_integers_with_other_draws_between():
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    # Small, power-of-two, near-2^32 and full 32-bit ranges: Lemire's rejection path,
    # its threshold, and the range that takes raw 32-bit draws.
    highs = [1, 2, 3, 9, 64, 1000, 199_999, 200_000, 2**31, 2**31 + 1, 2**32 - 1, 2**32]
    for t in range(3000):
        high = highs[t % len(highs)] if t % 2 else int(a.integers(1, 10**6))
        if not t % 2:
            b.integers(1, 10**6)
        np.testing.assert_array_equal(uniform_indices(b, high, 32), a.integers(0, high, 32))
        # A 32-bit draw leaves half a 64-bit word buffered in PCG64: other kinds of draw
        # in between must see the same state.
        assert a.random() == b.random()
        assert a.integers(9) == b.integers(9)
    assert a.bit_generator.state == b.bit_generator.state


@pytest.mark.parametrize("bit_generator", [np.random.Philox, np.random.SFC64])
def test_other_bit_generators_and_large_ranges_fall_back_to_integers(bit_generator):
    a, b = np.random.Generator(bit_generator(5)), np.random.Generator(bit_generator(5))
    np.testing.assert_array_equal(uniform_indices(b, 77, 16), a.integers(0, 77, 16))
    c, d = np.random.default_rng(3), np.random.default_rng(3)
    np.testing.assert_array_equal(uniform_indices(d, 2**40, 8), c.integers(0, 2**40, 8))
    assert c.bit_generator.state == d.bit_generator.state
