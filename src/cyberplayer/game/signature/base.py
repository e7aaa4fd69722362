"""The :class:`Signature` protocol: what a virtual trainer needs from a motor signature.

A motor signature is a stochastic generator of a reference movement on the track: given a
trial duration and a random generator, it returns the reference position and velocity,
sampled every 0.03 s, ``n_steps(duration_s)`` samples long (2010 for 60 s, 510 for
15 s; docs/original.md, "Time, units, bounds"). The virtual trainer tracks the velocity as
``v_sigma`` (paper Eq. 4).

Implementations in this package:

- :class:`~cyberplayer.game.signature.markov.MarkovChainSignature`: the authors' hidden
  Markov model over a codebook of short-time Fourier frames (faithful reproduction).
- :class:`~cyberplayer.game.signature.builtin.OscillatorSignature`: the seven built-in VTs
  (:func:`~cyberplayer.game.signature.builtin.builtin_signature`), needing no external file.
- :class:`~cyberplayer.game.signature.recorded.RecordedSignature`: replay of a recording.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from cyberplayer.game.signature._dsp import finite_difference_velocity

__all__ = ["Signature", "finite_difference_velocity"]


@runtime_checkable
class Signature(Protocol):
    """A motor-signature generator.

    Attributes
    ----------
    name : str
        Short human-readable identifier (``"VT4"``, ``"player4"``, ``"reference2[3]"``).

    Notes
    -----
    Contract of :meth:`generate`:

    - exactly ``cyberplayer.core.constants.n_steps(duration_s)`` samples, spaced 0.03 s;
    - float64, 1-D, finite, position within [-0.5, 0.5] (track units), velocity in
      track units per second;
    - every random number drawn from ``rng`` (no global state), so the same seed gives
      the same signal.
    """

    @property
    def name(self) -> str:
        """Short identifier of the signature."""
        ...

    def generate(
        self, duration_s: float, rng: np.random.Generator
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Generate one trial's reference position and velocity.

        Parameters
        ----------
        duration_s : float
            Trial duration in seconds.
        rng : numpy.random.Generator
            The only source of randomness.

        Returns
        -------
        position, velocity : ndarray, shape (n_steps(duration_s),)
            Track units and track units per second, every 0.03 s.
        """
        ...
