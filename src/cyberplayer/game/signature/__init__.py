"""Motor signatures: the stochastic reference movements that drive the virtual trainers.

A signature (:class:`Signature`) turns a trial duration and a random generator into a
reference position and velocity, every 0.03 s, ``n_steps(duration_s)`` samples long
(docs/original.md, "Motor signature: Markov chain"). Three kinds:

:class:`MarkovChainSignature`
    The authors' hidden Markov model over STFT codewords, read from their MATLAB files
    (:meth:`MarkovChainSignature.from_matlab`) or from a saved ``.npz``.
:func:`builtin_signature`
    Seven built-in signatures VT1..VT7 of this package's own design, with the authors'
    summary statistics, needing no data file.
:class:`RecordedSignature`
    Replay of a recorded movement (mirror-game ``.mat`` recordings or a CSV).

:func:`load` opens a signature file of any kind this package writes or reads.

Examples
--------
>>> import numpy as np
>>> sig = builtin_signature(5)
>>> x, v = sig.generate(15.0, np.random.default_rng(1))
>>> x.shape, v.shape
((510,), (510,))
>>> isinstance(sig, Signature)
True
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.signature import _io
from cyberplayer.game.signature.base import Signature, finite_difference_velocity
from cyberplayer.game.signature.builtin import (
    BUILTIN_NAMES,
    OscillatorParams,
    OscillatorSignature,
    builtin_signature,
)
from cyberplayer.game.signature.markov import MarkovChainSignature
from cyberplayer.game.signature.recorded import RecordedSignature

__all__ = [
    "BUILTIN_NAMES",
    "MarkovChainSignature",
    "OscillatorParams",
    "OscillatorSignature",
    "RecordedSignature",
    "Signature",
    "builtin_signature",
    "finite_difference_velocity",
    "load",
]

#: Loaders of the ``.npz`` kinds, by the file's ``kind`` tag.
_NPZ_LOADERS: dict[str, Callable[[Path], Signature]] = {
    "markov": MarkovChainSignature.load,
    "recorded": RecordedSignature.load,
}


def load(path: str | os.PathLike[str], index: int | None = None) -> Signature:
    """Open a signature file, recognised by its content.

    Parameters
    ----------
    path : path-like
        One of:

        - a ``.npz`` written by :meth:`MarkovChainSignature.save` or
          :meth:`RecordedSignature.save` (recognised by its ZIP signature and ``kind`` tag);
        - a ``.csv`` recording (:meth:`RecordedSignature.from_csv`);
        - an authors' model ``trained_MM_playerK.mat``, read with the ``codebook256.mat``
          of the same folder (:meth:`MarkovChainSignature.from_matlab`);
        - a mirror-game struct-array recording such as ``reference1.mat``
          (:meth:`RecordedSignature.from_mirrorgame_mat`).
    index : int, optional
        Recording to take from a struct-array ``.mat`` (0-based, default 0); an error for
        any other kind of file.

    Raises
    ------
    CyberplayerError
        Missing file, unknown kind or format, or any problem of the specific loader.
    """
    p = _io.require_file(path)
    if index is not None and (p.suffix.lower() != ".mat" or index < 0):
        raise CyberplayerError(
            f"{p}: a recording index ({index}) needs a struct-array .mat file and must be >= 0"
        )
    if _io.is_npz(p):
        kind = _io.npz_kind(p)
        loader = _NPZ_LOADERS.get(kind)
        if loader is None:
            known = ", ".join(sorted(_NPZ_LOADERS))
            raise CyberplayerError(f"{p}: unknown signature kind {kind!r} (known: {known})")
        return loader(p)
    if p.suffix.lower() in (".csv", ".txt"):
        return RecordedSignature.from_csv(p)
    if p.suffix.lower() == ".mat":
        variables = _io.read_mat(p)
        if "trained_MM" in variables:
            codebook = p.parent / "codebook256.mat"
            if not codebook.is_file():
                raise CyberplayerError(
                    f"{p}: an authors' Markov-chain model needs codebook256.mat beside it"
                )
            return MarkovChainSignature.from_matlab(p, codebook)
        return RecordedSignature.from_mirrorgame_mat(p, 0 if index is None else index)
    raise CyberplayerError(f"{p}: not a signature file (expected .npz, .csv or .mat)")
