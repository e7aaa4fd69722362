"""The authors' motor signature: a discrete hidden Markov model over STFT codewords.

Pipeline of one trial of ``T`` seconds (docs/original.md, "Motor signature: Markov chain"):

1. ``F = ceil((T / 0.03) / 15 - 3)`` frames (131 for 60 s, 31 for 15 s);
2. ``F`` symbols from the hidden Markov model, exactly as MATLAB's ``hmmgenerate``:
   the chain starts in the first state and makes a transition *before* every emission
   (:meth:`MarkovChainSignature.sample`);
3. symbol ``s`` selects codeword ``codebook[:, s]``, one short-time Fourier frame of
   position (:func:`~cyberplayer.game.signature._dsp.codewords_to_spectra`);
4. inverse STFT by weighted overlap-add, 60-sample frames, hop 15, periodic Hamming,
   scale ``hop / sum(w**2)`` (:func:`~cyberplayer.game.signature._dsp.istft`), giving
   ``60 + 15 (F - 1)`` samples (2010 for 60 s) on the models' [-5, 5] scale;
5. times 0.1 to the track's [-0.5, 0.5], zero-phase Butterworth low-pass (order 2,
   cut-off 0.6 of Nyquist, MATLAB's 6-sample padding), 4th-order finite-difference
   velocity (:func:`~cyberplayer.game.signature._dsp.signature_tail`).

Examples
--------
A three-state chain that cycles 0 -> 1 -> 2 -> 0 and emits its own index. The first
emission comes from state 1, because the chain leaves state 0 before emitting:

>>> P = np.roll(np.eye(3), 1, axis=1)
>>> sig = MarkovChainSignature(P, np.eye(3), np.zeros((60, 3)), name="cycle")
>>> symbols, states = sig.sample(5, np.random.default_rng(0))
>>> symbols.tolist()
[1, 2, 0, 1, 2]
>>> x, v = sig.generate(60.0, np.random.default_rng(0))
>>> x.shape, v.shape
((2010,), (2010,))
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import FRAME_LEN, HOP, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.signature import _dsp, _io

__all__ = ["DEFAULT_POSITION_SCALE", "MarkovChainSignature"]

#: The authors' models were trained on positions in [-5, 5]; the track is [-0.5, 0.5].
DEFAULT_POSITION_SCALE: float = 0.1

#: Tolerance on probability row sums (the authors' rows sum to 1 within 1e-14).
_ROW_SUM_TOL: float = 1e-6

_NPZ_KIND = "markov"


def _as_matrix(name: str, value: ArrayLike) -> NDArray[np.float64]:
    m = np.array(_io.real_array(value, name))
    if m.ndim != 2 or 0 in m.shape:
        raise CyberplayerError(f"{name} must be a non-empty 2-D matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise CyberplayerError(f"{name} contains NaN or infinite entries")
    return m


def _cumulative_rows(
    name: str, probabilities: NDArray[np.float64], allow_zero_rows: bool
) -> NDArray[np.float64]:
    """Row-normalised cumulative sums, the inverse-CDF tables of ``hmmgenerate``."""
    if np.any(probabilities < 0):
        raise CyberplayerError(f"{name} has negative probabilities")
    sums = probabilities.sum(axis=1)
    zero = sums == 0
    bad = np.abs(sums - 1.0) > _ROW_SUM_TOL
    if allow_zero_rows:
        bad &= ~zero
    if np.any(bad):
        row = int(np.flatnonzero(bad)[0])
        raise CyberplayerError(
            f"{name} rows must sum to 1 (row {row} sums to {sums[row]:.6g}; "
            f"{int(bad.sum())} bad rows)"
        )
    cum = np.cumsum(probabilities, axis=1)
    safe = np.where(zero, 1.0, cum[:, -1])
    cum = cum / safe[:, None]
    # MATLAB normalises 0/0 to NaN; every "u > NaN" test fails and the search falls
    # through to the first symbol. A row of ones reproduces that: symbol 0.
    cum[zero] = 1.0
    cum[:, -1] = 1.0
    return cum


@dataclass(frozen=True, eq=False, repr=False)
class MarkovChainSignature:
    """Hidden-Markov-model motor signature of the original implementation.

    Parameters
    ----------
    transition : array_like, shape (S, S)
        ``transition[i, j]`` = probability of moving from state ``i`` to ``j``; rows sum
        to 1. The authors' models have ``S = 256``.
    emission : array_like, shape (S, K)
        ``emission[i, s]`` = probability that state ``i`` emits symbol ``s``; rows sum to
        1, or are all zero. All-zero rows occur in the authors' models 2..6 (reachable
        states, about 0.3 % to 10 % of the time); MATLAB's ``hmmgenerate`` normalises them
        to NaN and emits the first symbol, and so does this class.
    codebook : array_like, shape (60, K)
        Column ``s`` is the STFT frame of symbol ``s`` (see
        :func:`~cyberplayer.game.signature._dsp.codewords_to_spectra`), in model units.
    name : str
        Identifier (the authors' ``namePlayer``, e.g. ``"player4"``).
    position_scale : float
        Factor from model units to the track; 0.1 (models trained on [-5, 5]).
    filter_order, filter_cutoff, filter_padlen
        The zero-phase Butterworth low-pass of the tail (2, 0.6 of Nyquist, 6 samples).

    Notes
    -----
    Arrays are copied and made read-only. The inverse-CDF tables of the chain and the
    windowed, scaled time-domain frame of every codeword are precomputed, so generating
    60 s costs a 131-step scalar loop plus a few vectorised operations (about 1 ms).
    """

    transition: NDArray[np.float64]
    emission: NDArray[np.float64]
    codebook: NDArray[np.float64]
    name: str = "markov"
    position_scale: float = DEFAULT_POSITION_SCALE
    filter_order: int = _dsp.FILTER_ORDER
    filter_cutoff: float = _dsp.FILTER_CUTOFF
    filter_padlen: int = _dsp.FILTER_PADLEN
    _transition_cdf: NDArray[np.float64] = field(init=False, repr=False)
    _emission_cdf: NDArray[np.float64] = field(init=False, repr=False)
    _frames: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        A = _as_matrix("transition matrix", self.transition)
        B = _as_matrix("emission matrix", self.emission)
        C = _as_matrix("codebook", self.codebook)
        n_states = A.shape[0]
        if A.shape != (n_states, n_states):
            raise CyberplayerError(f"transition matrix must be square, got shape {A.shape}")
        if B.shape[0] != n_states:
            raise CyberplayerError(
                f"emission matrix must have one row per state ({n_states}), got shape {B.shape}"
            )
        if C.shape != (FRAME_LEN, B.shape[1]):
            raise CyberplayerError(
                f"codebook must have shape ({FRAME_LEN}, {B.shape[1]}) "
                f"(60 STFT numbers x one codeword per symbol), got {C.shape}"
            )
        if not (math.isfinite(self.position_scale) and 0 < self.position_scale <= 1e3):
            raise CyberplayerError(
                f"position scale must be a number in (0, 1000], got {self.position_scale!r}"
            )
        # The low-pass filter of the generated positions (a Butterworth filter, filtfilt).
        if not (isinstance(self.filter_order, int) and 1 <= self.filter_order <= 12):
            raise CyberplayerError(
                f"filter order must be a whole number in 1..12, got {self.filter_order!r}"
            )
        if not (math.isfinite(self.filter_cutoff) and 0 < self.filter_cutoff < 1):
            raise CyberplayerError(
                f"filter cutoff must be a fraction of Nyquist in (0, 1), got {self.filter_cutoff!r}"
            )
        if not (isinstance(self.filter_padlen, int) and 0 <= self.filter_padlen <= 10_000):
            raise CyberplayerError(
                f"filter padlen must be a whole number in 0..10000, got {self.filter_padlen!r}"
            )
        trc = _cumulative_rows("transition matrix", A, allow_zero_rows=False)
        ec = _cumulative_rows("emission matrix", B, allow_zero_rows=True)
        # One windowed, scaled 60-sample frame per codeword: overlap-adding the rows of
        # the symbols is then the whole inverse STFT.
        frames = _dsp.synthesis_frames(_dsp.codewords_to_spectra(C)) * _dsp.istft_scale(HOP)
        for name, arr in (
            ("transition", A),
            ("emission", B),
            ("codebook", C),
            ("_transition_cdf", trc),
            ("_emission_cdf", ec),
            ("_frames", frames),
        ):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "position_scale", float(self.position_scale))
        object.__setattr__(self, "name", str(self.name))

    def __repr__(self) -> str:
        return (
            f"MarkovChainSignature(name={self.name!r}, states={self.n_states}, "
            f"symbols={self.n_symbols}, position_scale={self.position_scale})"
        )

    @property
    def n_states(self) -> int:
        """Number of hidden states ``S``."""
        return int(self.transition.shape[0])

    @property
    def n_symbols(self) -> int:
        """Number of symbols (codewords) ``K``."""
        return int(self.emission.shape[1])

    # -- generation ---------------------------------------------------------------------

    def sample(
        self, n_frames: int, rng: np.random.Generator
    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Sample symbols and hidden states as MATLAB's ``hmmgenerate(n_frames, tr, e)``.

        Parameters
        ----------
        n_frames : int
            Sequence length ``L``.
        rng : numpy.random.Generator
            Source of the ``2 L`` uniforms (first ``L`` for the transitions, then ``L``
            for the emissions, as ``hmmgenerate`` draws them).

        Returns
        -------
        symbols, states : ndarray of int64, shape (n_frames,)
            0-based (MATLAB's are 1-based).

        Notes
        -----
        The chain starts in state 0 and, at every step, first moves
        (``state = #{j : cdf[state, j] < u}``, the inverse CDF of the normalised
        cumulative row) and then emits from the new state with a second uniform. The
        first state itself never emits.
        """
        if n_frames < 0:
            raise ValueError(f"number of frames must be non-negative, got {n_frames}")
        u_state = rng.random(n_frames)
        u_emit = rng.random(n_frames)
        trc = self._transition_cdf
        last = self.n_states - 1
        states = np.empty(n_frames, dtype=np.int64)
        current = 0
        for i in range(n_frames):  # sequential by nature; ~1 us per step
            current = min(int(np.searchsorted(trc[current], u_state[i], side="left")), last)
            states[i] = current
        # Emissions given the states are independent: vectorised inverse CDF.
        symbols = np.count_nonzero(self._emission_cdf[states] < u_emit[:, None], axis=1)
        symbols = np.minimum(symbols, self.n_symbols - 1).astype(np.int64)
        return symbols, states

    def synthesize(self, symbols: ArrayLike) -> NDArray[np.float64]:
        """Inverse STFT of the codewords of ``symbols``, in model units (before scaling).

        Parameters
        ----------
        symbols : array_like of int, shape (F,)
            0-based symbols.

        Returns
        -------
        ndarray, shape (60 + 15 (F - 1),)
            Raw position on the models' scale ([-5, 5] for the authors' models).
        """
        s = np.asarray(symbols)
        if s.ndim != 1 or s.size < 1:
            raise ValueError(f"symbols must be a non-empty 1-D sequence, got shape {s.shape}")
        if not np.issubdtype(s.dtype, np.integer) or s.min() < 0 or s.max() >= self.n_symbols:
            raise ValueError(f"symbols must be integers in 0..{self.n_symbols - 1}")
        return _dsp.overlap_add(self._frames[s], HOP)

    def generate(
        self, duration_s: float, rng: np.random.Generator
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One trial's reference position and velocity (:meth:`Signature.generate`)."""
        n = n_steps(duration_s)
        n_frames = (n - FRAME_LEN) // HOP + 1  # = ceil((T / 0.03) / 15 - 3)
        symbols, _ = self.sample(n_frames, rng)
        raw = self.synthesize(symbols) * self.position_scale
        return _dsp.signature_tail(
            raw,
            order=self.filter_order,
            cutoff=self.filter_cutoff,
            padlen=self.filter_padlen,
            clip=True,
        )

    # -- files --------------------------------------------------------------------------

    @classmethod
    def from_matlab(
        cls,
        model_mat_path: str | os.PathLike[str],
        codebook_mat_path: str | os.PathLike[str],
        *,
        name: str | None = None,
        position_scale: float = DEFAULT_POSITION_SCALE,
    ) -> MarkovChainSignature:
        """Read the authors' ``trained_MM_playerK.mat`` and ``codebook256.mat``.

        Parameters
        ----------
        model_mat_path : path-like
            MAT file with a struct ``trained_MM`` holding ``transitionMatrix`` (S x S) and
            ``observationMatrix`` (S x K); ``namePlayer`` is used as the default name.
        codebook_mat_path : path-like
            MAT file with ``finalCB`` (60 x K).
        name : str, optional
            Overrides ``namePlayer`` (or the file stem).
        position_scale : float
            Model units to track units (0.1).

        Raises
        ------
        CyberplayerError
            Missing file, not a MAT file, missing variable or field, wrong shapes,
            probabilities that are negative or whose rows do not sum to 1.
        """
        model = _io.read_mat(model_mat_path)
        if "trained_MM" not in model:
            raise CyberplayerError(f"{model_mat_path}: no variable 'trained_MM'")
        mm = model["trained_MM"]
        fields: dict[str, Any] = {}
        for key in ("transitionMatrix", "observationMatrix"):
            if not hasattr(mm, key):
                raise CyberplayerError(
                    f"{model_mat_path}: 'trained_MM' has no field {key!r} (not a struct "
                    "with transitionMatrix and observationMatrix)"
                )
            fields[key] = getattr(mm, key)
        codebook_vars = _io.read_mat(codebook_mat_path)
        if "finalCB" not in codebook_vars:
            raise CyberplayerError(f"{codebook_mat_path}: no variable 'finalCB'")
        if name is None:
            player = getattr(mm, "namePlayer", None)
            name = player if isinstance(player, str) and player else Path(model_mat_path).stem
        try:
            return cls(
                fields["transitionMatrix"],
                fields["observationMatrix"],
                codebook_vars["finalCB"],
                name=name,
                position_scale=position_scale,
            )
        except CyberplayerError as exc:
            raise CyberplayerError(f"{model_mat_path} with {codebook_mat_path}: {exc}") from exc

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the model to a compressed ``.npz`` (read back by :meth:`load`).

        Returns the path written (exactly ``path``; use the ``.npz`` suffix so that
        :func:`cyberplayer.game.signature.load` recognises it by name too).
        """
        return _io.write_npz(
            path,
            _NPZ_KIND,
            name=np.asarray(self.name),
            transition=self.transition,
            emission=self.emission,
            codebook=self.codebook,
            position_scale=np.asarray(self.position_scale),
            filter_order=np.asarray(self.filter_order),
            filter_cutoff=np.asarray(self.filter_cutoff),
            filter_padlen=np.asarray(self.filter_padlen),
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> MarkovChainSignature:
        """Read a model written by :meth:`save`.

        Raises
        ------
        CyberplayerError
            Missing or unreadable file, another kind of signature, missing entries,
            invalid matrices.
        """
        data = _io.read_npz(path, _NPZ_KIND, required=("transition", "emission", "codebook"))
        try:
            return cls(
                data["transition"],
                data["emission"],
                data["codebook"],
                name=_io.npz_scalar(data, "name", Path(path).stem, str),
                position_scale=_io.npz_scalar(
                    data, "position_scale", DEFAULT_POSITION_SCALE, float, path
                ),
                filter_order=_io.npz_scalar(data, "filter_order", _dsp.FILTER_ORDER, int),
                filter_cutoff=_io.npz_scalar(
                    data, "filter_cutoff", _dsp.FILTER_CUTOFF, float, path
                ),
                filter_padlen=_io.npz_scalar(data, "filter_padlen", _dsp.FILTER_PADLEN, int),
            )
        except CyberplayerError as exc:
            raise CyberplayerError(f"{path}: {exc}") from exc
