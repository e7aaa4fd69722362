"""Signal-processing helpers of the signature layer (NumPy/SciPy only).

The original signature pipeline (docs/original.md, "Motor signature: Markov chain") is

1. a sequence of short-time Fourier frames (codewords of 60 real numbers),
2. an inverse STFT by weighted overlap-add (:func:`istft`),
3. a zero-phase 2nd-order Butterworth low-pass filter (:func:`butter_filtfilt`),
4. a 4th-order finite-difference derivative (:func:`finite_difference_velocity`).

Steps 3 and 4 are the *tail* shared by every generated signature in this package
(:func:`signature_tail`), so the Markov-chain, built-in and recorded signatures are
post-processed identically.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from cyberplayer.core.constants import DT, FRAME_LEN, HOP, X_MAX, X_MIN

__all__ = [
    "FILTER_CUTOFF",
    "FILTER_ORDER",
    "FILTER_PADLEN",
    "butter_filtfilt",
    "codewords_to_spectra",
    "finite_difference_velocity",
    "istft",
    "istft_scale",
    "overlap_add",
    "periodic_hamming",
    "signature_tail",
    "synthesis_frames",
]

#: Order of the original low-pass filter (docs/original.md).
FILTER_ORDER: int = 2
#: Cut-off of the original low-pass filter as a fraction of Nyquist (0.6 x 16.7 Hz = 10 Hz).
FILTER_CUTOFF: float = 0.6
#: MATLAB's ``filtfilt`` pads 3 x (filter order) samples at each end; SciPy pads 9 by default.
FILTER_PADLEN: int = 3 * FILTER_ORDER

#: Number of one-sided spectrum bins of a 60-point frame (bins 0..30).
_N_BINS: int = FRAME_LEN // 2 + 1


def periodic_hamming(n: int = FRAME_LEN) -> NDArray[np.float64]:
    """Periodic Hamming window, as MATLAB's ``hamming(n, 'periodic')``.

    Parameters
    ----------
    n : int
        Window length in samples.

    Returns
    -------
    ndarray, shape (n,)
        ``w[k] = 0.54 - 0.46 cos(2 pi k / n)``, ``k = 0..n-1``.

    Notes
    -----
    The periodic window (period ``n``, not ``n - 1``) is the one whose squared copies
    shifted by ``n / 4`` add up to a constant, which is what makes the weighted
    overlap-add of :func:`istft` reconstruct a signal exactly.

    Examples
    --------
    >>> w = periodic_hamming(60)
    >>> round(float(w[0]), 12), float(w[30])
    (0.08, 1.0)
    """
    if n < 1:
        raise ValueError(f"window length must be positive, got {n}")
    k = np.arange(n, dtype=np.float64)
    return 0.54 - 0.46 * np.cos(2.0 * np.pi * k / n)


def istft_scale(hop: int = HOP, window: NDArray[np.float64] | None = None) -> float:
    """Final scale of the original inverse STFT, ``hop / sum(window**2)``.

    For the 60-sample periodic Hamming window and hop 15 this is
    ``15 / 23.844 = 0.6291``: the shifted squared windows add up to ``sum(w**2) / hop``,
    so the scale undoes the analysis and synthesis windowing.
    """
    w = periodic_hamming() if window is None else np.asarray(window, dtype=np.float64)
    return float(hop / np.sum(w * w))


def codewords_to_spectra(codewords: ArrayLike) -> NDArray[np.complex128]:
    """Unpack codewords of 60 reals into one-sided complex spectra of 31 bins.

    Parameters
    ----------
    codewords : array_like, shape (60,) or (60, F)
        One codeword per column (the layout of the authors' ``finalCB``).

    Returns
    -------
    ndarray of complex, shape (31,) or (31, F)
        ``X[k] = c[k] + 1j * c[30 + k]`` for bins ``k = 1..29``; bins 0 and 30 are real
        (``X[0] = c[0]``, ``X[30] = c[30]``).

    Notes
    -----
    docs/original.md: entries 1..31 (MATLAB) are the real parts of bins 0..30 and entries
    32..60 the imaginary parts of bins 1..29; the DC and Nyquist bins of a real frame
    are real, so 31 + 29 = 60 numbers describe the frame exactly.

    Examples
    --------
    >>> c = np.zeros(60); c[2] = 1.0; c[31 + 1] = -2.0
    >>> codewords_to_spectra(c)[2]
    np.complex128(1-2j)
    """
    c = np.asarray(codewords, dtype=np.float64)
    if c.ndim not in (1, 2) or c.shape[0] != FRAME_LEN:
        raise ValueError(f"codewords must have shape (60,) or (60, F), got {c.shape}")
    spectra = c[:_N_BINS].astype(np.complex128)
    spectra[1 : _N_BINS - 1] += 1j * c[_N_BINS:]
    return spectra


def synthesis_frames(
    spectra: ArrayLike, window: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Windowed time-domain frames of one-sided spectra, before overlap-add.

    Parameters
    ----------
    spectra : array_like of complex, shape (31,) or (31, F)
        One-sided spectra of 60-point frames (bins 0..30).
    window : ndarray, shape (60,), optional
        Synthesis window; the periodic Hamming window by default.

    Returns
    -------
    ndarray, shape (F, 60)
        ``w[m] * IDFT_60(X)[m]``, with the Hermitian completion of ``X`` and MATLAB's
        ``1/N`` convention: ``IDFT_N(X)[m] = (1/N) sum_k X[k] exp(2 pi i k m / N)``.
    """
    X = np.asarray(spectra, dtype=np.complex128)
    if X.ndim == 1:
        X = X[:, None]
    if X.ndim != 2 or X.shape[0] != _N_BINS:
        raise ValueError(f"spectra must have shape (31,) or (31, F), got {X.shape}")
    w = periodic_hamming() if window is None else np.asarray(window, dtype=np.float64)
    # irfft == real(ifft(Hermitian-completed spectrum)), the MATLAB istft's frame step.
    frames = np.fft.irfft(X, n=FRAME_LEN, axis=0).T
    return np.ascontiguousarray(frames * w[None, :])


def overlap_add(frames: ArrayLike, hop: int = HOP) -> NDArray[np.float64]:
    """Overlap-add frames spaced ``hop`` samples apart.

    Parameters
    ----------
    frames : array_like, shape (F, L)
        Frame ``f`` covers output samples ``f * hop .. f * hop + L - 1``.
    hop : int
        Frame spacing in samples.

    Returns
    -------
    ndarray, shape (L + hop * (F - 1),)
        ``y[n] = sum_f frames[f, n - f * hop]`` (terms outside a frame are zero).

    Examples
    --------
    >>> overlap_add(np.ones((3, 4)), hop=2)
    array([1., 1., 2., 2., 2., 2., 1., 1.])
    """
    fr = np.asarray(frames, dtype=np.float64)
    if fr.ndim != 2 or fr.shape[0] < 1:
        raise ValueError(f"frames must have shape (F, L) with F >= 1, got {fr.shape}")
    if hop < 1:
        raise ValueError(f"hop must be a positive number of samples, got {hop}")
    n_frames, length = fr.shape
    out = np.zeros(length + hop * (n_frames - 1))
    if length % hop == 0:
        # Vectorised: split every frame into L / hop blocks of hop samples; block j of
        # frame f lands on output block f + j.
        blocks = fr.reshape(n_frames, length // hop, hop)
        out_blocks = out.reshape(-1, hop)
        for j in range(length // hop):
            out_blocks[j : j + n_frames] += blocks[:, j]
    else:
        for f in range(n_frames):
            out[f * hop : f * hop + length] += fr[f]
    return out


def istft(spectra: ArrayLike, hop: int = HOP) -> NDArray[np.float64]:
    """Inverse STFT of the original signature generator (weighted overlap-add).

    Parameters
    ----------
    spectra : array_like of complex, shape (31,) or (31, F)
        One-sided spectra of 60-sample frames (see :func:`codewords_to_spectra`).
    hop : int
        Frame spacing in samples (15 in the original: overlap 45 of 60).

    Returns
    -------
    ndarray, shape (60 + hop * (F - 1),)
        The signal, in the units of the frames (the authors' models: [-5, 5]).

    Notes
    -----
    With periodic Hamming window ``w`` (length 60, FFT size 60)::

        y[n] = hop / sum(w**2) * sum_f w[n - f hop] * IDFT_60(X_f)[n - f hop]

    If ``X_f`` is the DFT of the analysis-windowed frame ``w * x[f hop : f hop + 60]``,
    every sample covered by all four overlapping frames is reconstructed exactly,
    because ``sum_j w[m + 15 j]**2 = sum(w**2) / 15`` for this window (the cosine terms
    of ``w**2`` cancel over four shifts of a quarter period). The first and last 45
    samples are covered by fewer frames and come out tapered.

    Examples
    --------
    A constant frame of DC value 30 (frame mean 0.5) with ``F = 1``:

    >>> X = np.zeros(31, dtype=complex); X[0] = 30.0
    >>> y = istft(X)
    >>> y.shape, bool(np.allclose(y, 0.5 * periodic_hamming() * istft_scale()))
    ((60,), True)
    """
    frames = synthesis_frames(spectra)
    return overlap_add(frames, hop) * istft_scale(hop)


@lru_cache(maxsize=8)
def _butter_ba(order: int, cutoff: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    b, a = signal.butter(order, cutoff)
    return np.asarray(b, dtype=np.float64), np.asarray(a, dtype=np.float64)


def butter_filtfilt(
    x: ArrayLike,
    order: int = FILTER_ORDER,
    cutoff: float = FILTER_CUTOFF,
    padlen: int = FILTER_PADLEN,
) -> NDArray[np.float64]:
    """Zero-phase Butterworth low-pass filter, as MATLAB ``filtfilt(butter(order, cutoff))``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Signal sampled every 0.03 s.
    order : int
        Filter order (2 in the original).
    cutoff : float
        Cut-off as a fraction of the Nyquist frequency, in (0, 1) (0.6 in the original,
        i.e. 10 Hz at 33.3 samples per second).
    padlen : int
        Samples of odd extension at each end. MATLAB pads ``3 * order`` = 6 samples;
        SciPy's default of 9 would change the first and last samples (docs/original.md).
        Reduced automatically for signals shorter than ``padlen + 1`` samples.

    Returns
    -------
    ndarray, shape (n,)
        The filtered signal.
    """
    y = np.asarray(x, dtype=np.float64)
    if y.ndim != 1:
        raise ValueError(f"signal must be 1-D, got shape {y.shape}")
    if not 0.0 < cutoff < 1.0:
        raise ValueError(f"cutoff must be a fraction of Nyquist in (0, 1), got {cutoff}")
    b, a = _butter_ba(int(order), float(cutoff))
    return np.asarray(signal.filtfilt(b, a, y, padlen=min(padlen, y.size - 1)))


def finite_difference_velocity(position: ArrayLike, dt: float = DT) -> NDArray[np.float64]:
    """Velocity by 4th-order finite differences, as the original signature generator.

    Parameters
    ----------
    position : array_like, shape (n,), n >= 5
        Positions sampled every ``dt`` seconds.
    dt : float
        Sampling step in seconds (0.03).

    Returns
    -------
    ndarray, shape (n,)
        Velocity in position units per second.

    Notes
    -----
    Inside, the 5-point central stencil
    ``v[i] = (x[i-2] - 8 x[i-1] + 8 x[i+1] - x[i+2]) / (12 dt)``; at the two first and
    two last samples the one-sided 5-point stencils (docs/original.md)::

        v[0]  = (-25 x[0] + 48 x[1] - 36 x[2] + 16 x[3] - 3 x[4]) / (12 dt)
        v[1]  = ( -3 x[0] - 10 x[1] + 18 x[2] -  6 x[3] +   x[4]) / (12 dt)
        v[-2] = (  3 x[-1] + 10 x[-2] - 18 x[-3] + 6 x[-4] - x[-5]) / (12 dt)
        v[-1] = ( 25 x[-1] - 48 x[-2] + 36 x[-3] - 16 x[-4] + 3 x[-5]) / (12 dt)

    Every stencil is exact for polynomials of degree <= 4 (truncation error O(dt**4)).

    Examples
    --------
    >>> t = np.arange(6) * 0.5
    >>> finite_difference_velocity(t**2, dt=0.5).round(12)
    array([0., 1., 2., 3., 4., 5.])
    """
    x = np.asarray(position, dtype=np.float64)
    if x.ndim != 1 or x.size < 5:
        raise ValueError(f"position must be 1-D with at least 5 samples, got shape {x.shape}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    v = np.empty_like(x)
    v[2:-2] = x[:-4] - 8.0 * x[1:-3] + 8.0 * x[3:-1] - x[4:]
    v[0] = -25.0 * x[0] + 48.0 * x[1] - 36.0 * x[2] + 16.0 * x[3] - 3.0 * x[4]
    v[1] = -3.0 * x[0] - 10.0 * x[1] + 18.0 * x[2] - 6.0 * x[3] + x[4]
    v[-2] = 3.0 * x[-1] + 10.0 * x[-2] - 18.0 * x[-3] + 6.0 * x[-4] - x[-5]
    v[-1] = 25.0 * x[-1] - 48.0 * x[-2] + 36.0 * x[-3] - 16.0 * x[-4] + 3.0 * x[-5]
    return v / (12.0 * dt)


def signature_tail(
    position: ArrayLike,
    *,
    order: int = FILTER_ORDER,
    cutoff: float = FILTER_CUTOFF,
    padlen: int = FILTER_PADLEN,
    clip: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The original post-processing: zero-phase low-pass, optional clip, then velocity.

    Parameters
    ----------
    position : array_like, shape (n,)
        Position on the track (already scaled to [-0.5, 0.5] units), every 0.03 s.
    order, cutoff, padlen
        See :func:`butter_filtfilt`.
    clip : bool
        Clip the filtered position to the track [-0.5, 0.5] (docs/original.md: every
        position in the game is clipped to the track). The original did not clip its
        signature; its positions stay within about +-0.45 anyway.

    Returns
    -------
    position, velocity : ndarray, shape (n,)
        Filtered position and its :func:`finite_difference_velocity` (units per second).
    """
    x = butter_filtfilt(position, order=order, cutoff=cutoff, padlen=padlen)
    if clip:
        x = np.clip(x, X_MIN, X_MAX)
    return x, finite_difference_velocity(x, DT)
