"""Validation metrics of the multi-agent mirror game (paper section 4.2).

Every function takes signals as arrays of shape ``(..., n_samples)`` sampled every
``dt`` = :data:`cyberplayer.core.constants.DT` = 0.03 s and is vectorised over the leading
axes (trials, players). Group functions take ``(..., n_players, n_samples)``.

The compared series (docs/original.md, "Validation metrics") are the position of the player
(the cyber player CP, or the target virtual trainer VT4) and the mean position of VT4's
neighbours, over the whole trial:

=============================  ==========================================================
metric                         function
=============================  ==========================================================
relative phase error           :func:`relative_phase_error` (circular mean, default)
RMS position error             :func:`rms_error`
time lag and maximum K         :func:`cross_covariance` (lags up to 1.5 s)
group synchronisation (Eq. 5)  :func:`group_synchronization` (cluster phase)
dyadic synchronisation         :func:`dyadic_synchronization` (the paper's reported index)
velocity distribution          :func:`velocity_emd` (earth mover's distance)
=============================  ==========================================================

:func:`trial_metrics` computes all of them for one player at once.

Phases follow the authors' pipeline: the Hilbert protophase of the mean-removed position
(:func:`hilbert_protophase`) is turned into a phase by the Fourier-series transformation
of Kralemann et al. (2008) with Tenreiro's choice of the number of harmonics
(:func:`protophase_to_phase`); :func:`phase` does both.

This module depends on NumPy and SciPy only (no learning or simulation code).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import hilbert
from scipy.stats import wasserstein_distance

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError

__all__ = [
    "CrossCovariance",
    "PhaseTransform",
    "RelativePhaseError",
    "TrialMetrics",
    "cross_covariance",
    "dyadic_synchronization",
    "group_synchronization",
    "group_synchronization_from_positions",
    "hilbert_protophase",
    "motion_is_degenerate",
    "phase",
    "phase_transform",
    "protophase_to_phase",
    "relative_phase_error",
    "relative_phase_error_from_phases",
    "rms_error",
    "trial_metrics",
    "velocity_emd",
    "wrap_angle",
]

FloatArray = NDArray[np.float64]
#: A per-signal result: a NumPy scalar (``np.float64``, a ``float``) for one signal, an
#: array of the leading (trial) shape for a batch. Typed ``Any`` on purpose: a union would
#: make every caller narrow the type before indexing a batch or formatting a number.
FloatOrArray: TypeAlias = Any
#: As :data:`FloatOrArray`, for flags (``np.bool_`` or a boolean array).
BoolOrArray: TypeAlias = Any

_TWO_PI = 2.0 * math.pi
#: Default lag window of the cross-covariance (docs/original.md: 1.5 s = 50 samples).
MAX_LAG_S = 1.5
#: DAMOCO's ``co_fbtrT`` searches up to 1000 harmonics.
MAX_HARMONICS = 1000
#: Default threshold of :func:`motion_is_degenerate`: a position sd of 0.01 is a tenth of a
#: VT's typical 0.10-0.12 (docs/original.md, "Motor signature").
MIN_MOTION_SD = 0.01
#: A phase needs at least this many full protophase cycles to be trusted.
MIN_CYCLES = 2.0
#: Size (complex numbers) of the tables of one block of rows in the Fourier-coefficient
#: products: small enough to stay in cache (larger blocks are slower).
_BLOCK_ELEMENTS = 1 << 19


# --------------------------------------------------------------------------- validation


def _signal(x: ArrayLike, name: str, min_samples: int = 2) -> FloatArray:
    """``x`` as a finite float array of shape ``(..., n_samples)``, or a ValueError."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CyberplayerError(f"{name} must be a real numeric array: {exc}") from exc
    if arr.ndim == 0:
        raise CyberplayerError(f"{name} must have a time axis, got a scalar {arr!r}")
    n = arr.shape[-1]
    if n < min_samples:
        raise CyberplayerError(
            f"{name} has {n} samples along its last (time) axis; at least {min_samples} needed"
        )
    bad = ~np.isfinite(arr)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise CyberplayerError(
            f"{name} contains {int(bad.sum())} non-finite value(s) (NaN or inf), "
            f"first at index {first}: {arr[first]!r}"
        )
    return arr


def _same_shape(a: FloatArray, b: FloatArray, name_a: str, name_b: str) -> None:
    if a.shape != b.shape:
        raise CyberplayerError(f"{name_a} has shape {a.shape} but {name_b} has shape {b.shape}")


def _positive(value: float, name: str) -> float:
    if not (isinstance(value, int | float | np.floating | np.integer) and value > 0):
        raise CyberplayerError(f"{name} must be a positive number, got {value!r}")
    if not math.isfinite(float(value)):
        raise CyberplayerError(f"{name} must be finite, got {value!r}")
    return float(value)


def _out(x: Any) -> Any:
    """0-d arrays to NumPy scalars, so one signal gives a number, a batch an array."""
    return x[()] if isinstance(x, np.ndarray) and x.ndim == 0 else x


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Wrap angles to the interval [-pi, pi).

    Parameters
    ----------
    angle : array_like
        Angles in radians.

    Returns
    -------
    ndarray
        ``(angle + pi) mod 2 pi - pi``.

    Examples
    --------
    >>> wrap_angle([0.0, 3 * np.pi / 2, -np.pi / 2]).round(3).tolist()
    [0.0, -1.571, -1.571]
    """
    a = np.asarray(angle, dtype=np.float64)
    return np.mod(a + math.pi, _TWO_PI) - math.pi


# --------------------------------------------------------------------------- position metrics


def rms_error(player: ArrayLike, reference: ArrayLike) -> FloatOrArray:
    r"""Root-mean-square position error over the trial.

    Parameters
    ----------
    player : array_like, shape (..., n_samples)
        Position of the player (CP or VT4).
    reference : array_like, shape (..., n_samples)
        Reference position: the mean position of the target's neighbours.

    Returns
    -------
    float or ndarray, shape (...)
        The RMS error of each trial.

    Notes
    -----
    .. math:: \mathrm{RMS} = \sqrt{\frac{1}{T}\sum_{t=1}^{T} (x(t) - \bar y(t))^2}

    over the whole trial; the error to the neighbour *mean*, not an average of
    per-neighbour RMS values (docs/original.md, "Validation metrics").

    References
    ----------
    .. [1] M. Lombardi, D. Liuzza, M. di Bernardo, "Dynamic input deep learning control of
       artificial avatars in a multi-agent joint motor task", Front. Robot. AI 8:665301
       (2021), section 4.2. doi:10.3389/frobt.2021.665301

    Examples
    --------
    >>> t = np.arange(2010) * DT
    >>> float(rms_error(0.1 * np.sin(t), 0.1 * np.sin(t)))
    0.0
    >>> round(float(rms_error(np.full(100, 0.3), np.zeros(100))), 6)
    0.3
    """
    x = _signal(player, "player", 1)
    y = _signal(reference, "reference", 1)
    _same_shape(x, y, "player", "reference")
    return _out(np.sqrt(np.mean((x - y) ** 2, axis=-1)))


@dataclass(frozen=True)
class CrossCovariance:
    """Normalised cross-covariance of (reference, player) and its maximum.

    Attributes
    ----------
    K : float or ndarray, shape (...)
        Maximum of the normalised cross-covariance over the lag window (1 at perfect
        correlation).
    lag_s : float or ndarray, shape (...)
        Lag of the maximum in seconds; negative when the player lags behind the reference.
    curve : ndarray, shape (..., 2 L + 1)
        The normalised cross-covariance at every lag.
    lags_s : ndarray, shape (2 L + 1,)
        The lags of ``curve`` in seconds, ``-L dt .. L dt``.
    """

    K: FloatOrArray
    lag_s: FloatOrArray
    curve: FloatArray
    lags_s: FloatArray


def _max_lag_samples(max_lag_s: float, dt: float) -> int:
    _positive(max_lag_s, "max_lag_s")
    _positive(dt, "dt")
    return round(max_lag_s / dt)


def cross_covariance(
    reference: ArrayLike, player: ArrayLike, max_lag_s: float = MAX_LAG_S, dt: float = DT
) -> CrossCovariance:
    r"""Normalised cross-covariance of the reference and the player, lags up to ``max_lag_s``.

    Parameters
    ----------
    reference : array_like, shape (..., n_samples)
        Reference position (mean position of the target's neighbours).
    player : array_like, shape (..., n_samples)
        Position of the player.
    max_lag_s : float, default 1.5
        Largest lag in seconds; ``L = round(max_lag_s / dt)`` samples (50 at 1.5 s).
    dt : float, default 0.03
        Sampling step in seconds.

    Returns
    -------
    CrossCovariance
        ``K`` (the maximum), ``lag_s`` (its lag in seconds), the whole ``curve`` and
        ``lags_s``.

    Raises
    ------
    CyberplayerError
        If the shapes differ, a value is not finite, or the signals have fewer than
        ``2 L + 1`` samples (the lag window would not fit).

    Notes
    -----
    Like MATLAB's ``xcov(reference, player, L, 'coeff')``: with the means removed,
    :math:`\tilde y = y - \langle y\rangle`, :math:`\tilde x = x - \langle x\rangle`,

    .. math::

        c(m) = \frac{\sum_n \tilde y(n + m)\, \tilde x(n)}
                    {\sqrt{\sum_n \tilde y(n)^2 \sum_n \tilde x(n)^2}},
        \qquad m = -L, \dots, L,

    (sums over the overlapping samples; the normalisation uses the whole signals, so
    :math:`c = 1` only at perfect correlation). :math:`K = \max_m c(m)` and the lag is
    :math:`m^\ast dt` with :math:`m^\ast = \arg\max_m c(m)`. If the player repeats the
    reference ``d`` samples later, :math:`x(n) = y(n - d)`, the maximum is at
    :math:`m = -d`: the lag is negative when the player lags behind (docs/original.md). A signal
    with zero variance gives ``nan`` (flag it with :func:`motion_is_degenerate`).

    References
    ----------
    .. [1] S. J. Orfanidis, *Optimum Signal Processing*, 2nd ed., Macmillan (1988).
    .. [2] M. Lombardi, D. Liuzza, M. di Bernardo, Front. Robot. AI 8:665301 (2021),
       section 4.2. doi:10.3389/frobt.2021.665301

    Examples
    --------
    A player repeating the reference 0.3 s later lags behind it by 0.3 s:

    >>> t = np.arange(2010) * DT
    >>> ref = 0.1 * np.sin(2 * np.pi * 0.25 * t)
    >>> xc = cross_covariance(ref, 0.1 * np.sin(2 * np.pi * 0.25 * (t - 0.3)))
    >>> round(float(xc.lag_s), 2), round(float(xc.K), 2), xc.curve.shape
    (-0.3, 1.0, (101,))
    """
    lag = _max_lag_samples(max_lag_s, dt)
    y = _signal(reference, "reference", 1)
    x = _signal(player, "player", 1)
    _same_shape(y, x, "reference", "player")
    n = y.shape[-1]
    if n < 2 * lag + 1:
        raise CyberplayerError(
            f"signals of {n} samples are too short for a lag window of +-{max_lag_s} s "
            f"(+-{lag} samples at dt={dt}); at least {2 * lag + 1} samples needed"
        )
    y = y - y.mean(axis=-1, keepdims=True)
    x = x - x.mean(axis=-1, keepdims=True)
    nfft = 1 << math.ceil(math.log2(2 * n - 1))
    full = np.fft.irfft(np.fft.rfft(y, nfft) * np.conj(np.fft.rfft(x, nfft)), nfft)
    lags = np.arange(-lag, lag + 1)
    raw = full[..., lags % nfft]
    norm = np.sqrt(np.sum(y * y, axis=-1) * np.sum(x * x, axis=-1))[..., None]
    curve = np.full_like(raw, np.nan)
    np.divide(raw, norm, out=curve, where=norm > 0)
    valid = norm[..., 0] > 0
    best = np.argmax(np.where(np.isnan(curve), -np.inf, curve), axis=-1)
    k_max = np.where(valid, np.take_along_axis(curve, best[..., None], axis=-1)[..., 0], np.nan)
    lag_s = np.where(valid, lags[best] * dt, np.nan)
    lags_s = lags.astype(np.float64) * dt
    return CrossCovariance(K=_out(k_max), lag_s=_out(lag_s), curve=curve, lags_s=lags_s)


# --------------------------------------------------------------------------- phase


def hilbert_protophase(x: ArrayLike) -> FloatArray:
    r"""Protophase of each signal from its Hilbert transform, unwrapped.

    Parameters
    ----------
    x : array_like, shape (..., n_samples)
        Position signals.

    Returns
    -------
    ndarray, shape (..., n_samples)
        The protophase :math:`\theta(t)` in radians, unwrapped (it grows by :math:`2\pi`
        per oscillation).

    Notes
    -----
    .. math:: \theta(t) = \arg\left[\tilde x(t) + i\, \mathcal H[\tilde x](t)\right],
              \qquad \tilde x = x - \langle x \rangle,

    with the FFT-based analytic signal (``scipy.signal.hilbert``, the same algorithm as
    MATLAB's ``hilbert``). This is DAMOCO's ``co_hilbproto`` as used by the authors' group
    (no samples cut at the ends, the mean of the analytic signal removed, which is the mean
    of ``x``), except that the result is unwrapped rather than taken modulo :math:`2\pi`;
    :func:`protophase_to_phase` gives the same phase modulo :math:`2\pi` either way.

    References
    ----------
    .. [1] B. Kralemann, L. Cimponeriu, M. Rosenblum, A. Pikovsky, R. Mrowka, "Phase
       dynamics of coupled oscillators reconstructed from data", Phys. Rev. E 77, 066205
       (2008). doi:10.1103/PhysRevE.77.066205

    Examples
    --------
    >>> t = np.arange(2010) * DT
    >>> theta = hilbert_protophase(np.cos(2 * np.pi * 0.5 * t))
    >>> round(float((theta[-1] - theta[0]) / (2 * np.pi)))  # 60 s of a 0.5 Hz cosine
    30
    """
    arr = _signal(x, "x", 2)
    analytic = hilbert(arr - arr.mean(axis=-1, keepdims=True), axis=-1)
    return np.unwrap(np.angle(analytic), axis=-1)


@dataclass(frozen=True)
class PhaseTransform:
    """Result of the protophase-to-phase transformation (:func:`phase_transform`).

    Attributes
    ----------
    phase : ndarray, shape (..., n_samples)
        The phase, unwrapped.
    n_harmonics : int or ndarray of int, shape (...)
        Number of harmonics kept (Tenreiro's optimum); 0 where the protophase has fewer
        than two full cycles and the transformation is the identity.
    coefficients : ndarray of complex, shape (..., n_max)
        Fourier coefficients :math:`S_1 .. S_{n_{max}}` of the protophase over full periods
        (zeros where the transformation is the identity).
    """

    phase: FloatArray
    n_harmonics: Any
    coefficients: NDArray[np.complex128]


def _full_periods(
    theta: FloatArray,
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.bool_]]:
    """First and last sample of the full protophase periods of each row, and validity.

    As in DAMOCO's ``co_fbtrT``: from the last sample before the first crossing of a
    multiple of 2 pi to the last sample before the last crossing (``theta(IN(1):IN(end))``).
    Crossings are upward steps of ``floor(theta / 2 pi)`` of the unwrapped protophase (a
    wrapped one is unwrapped first), so small backward steps of a noisy protophase do not
    count as crossings.
    """
    crossing = np.diff(np.floor(np.unwrap(theta, axis=-1) / _TWO_PI), axis=-1) > 0
    n_cross = crossing.sum(axis=-1)
    first = np.argmax(crossing, axis=-1)
    last = crossing.shape[-1] - 1 - np.argmax(crossing[..., ::-1], axis=-1)
    # At least two crossings (one full period) and a handful of samples in it.
    ok = (n_cross >= 2) & (last - first + 1 >= 4)
    return first, last, ok


def _power_tables(z: FloatArray, a_count: int, b_count: int, sign: float) -> tuple[Any, Any]:
    """``exp(sign i a B z)`` for a < a_count and ``exp(sign i b z)`` for b < b_count.

    Built by repeated multiplication (cheaper than complex exponentials); errors grow only
    linearly with the (small) table sizes.
    """
    e1 = np.exp(sign * 1j * z)  # (m, n)
    eb = np.empty((*z.shape[:-1], b_count, z.shape[-1]), dtype=np.complex128)
    eb[..., 0, :] = 1.0
    for b in range(1, b_count):
        eb[..., b, :] = eb[..., b - 1, :] * e1
    step = eb[..., b_count - 1, :] * e1  # exp(sign i B z)
    ea = np.empty((*z.shape[:-1], a_count, z.shape[-1]), dtype=np.complex128)
    ea[..., 0, :] = 1.0
    for a in range(1, a_count):
        ea[..., a, :] = ea[..., a - 1, :] * step
    return ea, eb


def phase_transform(protophase: ArrayLike, max_harmonics: int = MAX_HARMONICS) -> PhaseTransform:
    r"""Protophase-to-phase transformation of Kralemann et al. (2008), Tenreiro's order.

    Parameters
    ----------
    protophase : array_like, shape (..., n_samples)
        Protophase :math:`\theta(t)` in radians, wrapped or unwrapped (e.g. from
        :func:`hilbert_protophase`).
    max_harmonics : int, default 1000
        Largest number of harmonics considered (DAMOCO's ``nfft``); also capped at half
        the number of samples in the full periods.

    Returns
    -------
    PhaseTransform
        The phase, the number of harmonics kept and the Fourier coefficients.

    Notes
    -----
    As DAMOCO's ``co_fbtrT``. The Fourier coefficients of the protophase density are
    estimated over the :math:`N` samples :math:`\theta_k` of the full periods only,

    .. math:: S_n = \frac{1}{N} \sum_{k} e^{-i n \theta_k},

    the number of harmonics :math:`n^\ast` minimises Tenreiro's criterion

    .. math::

        H(m) = \frac{m}{N} - \frac{N + 1}{N - 1} \sum_{n=1}^{m}
               \left(|S_n|^2 - \frac{1}{N}\right), \qquad 1 \le m \le n_{max},

    and the phase is

    .. math::

        \varphi = \theta + \sum_{0 < |n| \le n^\ast} \frac{S_n}{i n}
                  \left(e^{i n \theta} - 1\right)
                = \theta + 2 \sum_{n=1}^{n^\ast}
                  \frac{\operatorname{Im}\left[S_n (e^{i n \theta} - 1)\right]}{n},

    which grows uniformly in time for an autonomous oscillator, whatever the shape of its
    waveform. The transformation is applied to the whole signal. As in ``co_fbtrT`` at least
    one harmonic is always kept. Where the protophase has fewer than two crossings of a
    multiple of :math:`2\pi` (no full period) it is returned unchanged with
    ``n_harmonics = 0``.

    Tenreiro's criterion assumes the protophase samples are spread irregularly over the
    circle, as for real motion. A strictly periodic synthetic signal sampled at a rate
    almost commensurate with its period (e.g. a pure 0.23 Hz sinusoid at 0.03 s: 144.9
    samples per cycle) has large aliased coefficients near multiples of the samples per
    cycle, and the criterion may keep ~150 harmonics; the phase is then still close to
    uniform but slightly perturbed. ``max_harmonics`` limits this.

    The search over :math:`m` costs one pass: :math:`|S_n|^2` for every :math:`n` at once
    (the products :math:`e^{-i(aB + b)\theta} = e^{-iaB\theta} e^{-ib\theta}` turn the
    :math:`n_{max} \times N` sum into a matrix product), then a cumulative sum.

    References
    ----------
    .. [1] B. Kralemann, L. Cimponeriu, M. Rosenblum, A. Pikovsky, R. Mrowka, "Phase
       dynamics of coupled oscillators reconstructed from data", Phys. Rev. E 77, 066205
       (2008). doi:10.1103/PhysRevE.77.066205
    .. [2] C. Tenreiro, "Fourier series-based direct plug-in bandwidth selectors for
       kernel density estimation", J. Nonparametr. Stat. 23, 533 (2011) (as cited by
       DAMOCO's ``co_fbtrT``).

    Examples
    --------
    A protophase that rotates nonuniformly, :math:`\theta = \varphi + 0.5 \sin\varphi`,
    is mapped back to the uniform phase :math:`\varphi`:

    >>> phi = 2 * np.pi * 0.25 * np.arange(2010) * DT
    >>> tr = phase_transform(phi + 0.5 * np.sin(phi))
    >>> bool(np.abs(tr.phase - phi).max() < 0.02), int(tr.n_harmonics) > 1
    (True, True)
    """
    if isinstance(max_harmonics, bool) or not isinstance(max_harmonics, int | np.integer):
        raise CyberplayerError(f"max_harmonics must be an integer, got {max_harmonics!r}")
    if max_harmonics < 1:
        raise CyberplayerError(f"max_harmonics must be at least 1, got {max_harmonics}")
    theta = _signal(protophase, "protophase", 2)
    lead, n = theta.shape[:-1], theta.shape[-1]
    th = theta.reshape(-1, n)
    rows = th.shape[0]
    z = np.mod(th, _TWO_PI)
    first, last, ok = _full_periods(th)
    npt = (last - first + 1).astype(np.float64)
    n_max = max(1, min(int(max_harmonics), n // 2))
    b_count = math.isqrt(n_max) + 1
    a_count = n_max // b_count + 1  # a_count * b_count > n_max
    k = np.arange(1, n_max + 1)

    coef = np.zeros((rows, n_max), dtype=np.complex128)
    n_opt = np.zeros(rows, dtype=np.int64)
    phase_out = th.copy()
    idx = np.arange(n)
    block = max(1, _BLOCK_ELEMENTS // ((a_count + b_count) * n))
    for start in range(0, rows, block):
        sl = slice(start, min(rows, start + block))
        good = ok[sl]
        if not good.any():
            continue
        zz = z[sl][good]
        m_npt = npt[sl][good]
        inside = (idx >= first[sl][good][:, None]) & (idx <= last[sl][good][:, None])
        ea, eb = _power_tables(zz, a_count, b_count, -1.0)
        # S[a, b] = (1/N) sum_k w_k e^{-i a B theta_k} e^{-i b theta_k}
        s_ab = np.matmul(ea * inside[:, None, :], np.swapaxes(eb, -1, -2))
        s = s_ab.reshape(len(zz), -1)[:, 1 : n_max + 1] / m_npt[:, None]
        c = (m_npt + 1.0) / (m_npt - 1.0)
        h = k / m_npt[:, None] - c[:, None] * np.cumsum(np.abs(s) ** 2 - 1.0 / m_npt[:, None], 1)
        h[k[None, :] > (m_npt[:, None] // 2)] = np.inf
        best = np.argmin(h, axis=-1) + 1
        keep = k[None, :] <= best[:, None]
        # phi = theta + Im sum_n c_n (e^{i n theta} - 1), c_n = 2 S_n / n for n <= n*
        cn = np.where(keep, 2.0 * s / k, 0.0)
        grid = np.zeros((len(zz), a_count * b_count), dtype=np.complex128)
        grid[:, 1 : n_max + 1] = cn
        # Only the rows a <= n*/B of the table carry harmonics (usually just a = 0).
        a_used = int(best.max()) // b_count + 1
        grid = grid.reshape(len(zz), a_count, b_count)[:, :a_used]
        # sum_n c_n e^{i n theta} = conj(sum_n conj(c_n) e^{-i n theta}): reuse the tables.
        series = np.einsum("ran,ran->rn", ea[:, :a_used], np.matmul(np.conj(grid), eb))
        correction = -np.imag(series) - np.imag(cn.sum(axis=-1))[:, None]
        rows_idx = np.arange(sl.start, sl.stop)[good]
        phase_out[rows_idx] += correction
        coef[rows_idx] = s
        n_opt[rows_idx] = best
    return PhaseTransform(
        phase=phase_out.reshape(theta.shape),
        n_harmonics=_out(n_opt.reshape(lead)),
        coefficients=coef.reshape(*lead, n_max),
    )


def protophase_to_phase(protophase: ArrayLike, max_harmonics: int = MAX_HARMONICS) -> FloatArray:
    r"""Phase from a protophase by the Fourier-series transformation (Kralemann et al. 2008).

    Parameters
    ----------
    protophase : array_like, shape (..., n_samples)
        Protophase in radians.
    max_harmonics : int, default 1000
        Largest number of harmonics considered by Tenreiro's criterion.

    Returns
    -------
    ndarray, shape (..., n_samples)
        The phase; see :func:`phase_transform` for the formula and the details.

    Notes
    -----
    .. math:: \varphi = \theta + \sum_{0<|n|\le n^\ast} \frac{S_n}{i n}(e^{i n\theta} - 1),
              \qquad S_n = \frac{1}{N}\sum_k e^{-i n \theta_k}.

    References
    ----------
    .. [1] B. Kralemann et al., Phys. Rev. E 77, 066205 (2008).
       doi:10.1103/PhysRevE.77.066205

    Examples
    --------
    >>> phi = np.linspace(0, 40 * np.pi, 3000)
    >>> bool(np.allclose(protophase_to_phase(phi + 0.3 * np.sin(phi)), phi, atol=0.02))
    True
    """
    return phase_transform(protophase, max_harmonics).phase


def phase(x: ArrayLike, max_harmonics: int = MAX_HARMONICS) -> FloatArray:
    r"""Phase of position signals: Hilbert protophase, then the Fourier transformation.

    Parameters
    ----------
    x : array_like, shape (..., n_samples)
        Position signals.
    max_harmonics : int, default 1000
        Largest number of harmonics of the protophase-to-phase transformation.

    Returns
    -------
    ndarray, shape (..., n_samples)
        The phase in radians, unwrapped.

    Notes
    -----
    ``protophase_to_phase(hilbert_protophase(x))``: the authors' ``co_hilbproto`` followed
    by ``co_fbtrT`` (docs/original.md, "Validation metrics").

    References
    ----------
    .. [1] B. Kralemann et al., Phys. Rev. E 77, 066205 (2008).
       doi:10.1103/PhysRevE.77.066205

    Examples
    --------
    >>> t = np.arange(2010) * DT
    >>> p = phase(np.sin(2 * np.pi * 0.25 * t))
    >>> round(float(np.median(np.diff(p)) / (2 * np.pi * 0.25 * DT)), 2)
    1.0
    """
    return protophase_to_phase(hilbert_protophase(x), max_harmonics)


@dataclass(frozen=True)
class RelativePhaseError:
    r"""Relative phase error of a trial, :math:`\Delta\Phi = \Phi_{ref} - \Phi_{player}`.

    Attributes
    ----------
    circular_mean : float or ndarray, shape (...)
        :math:`\arg \langle e^{i \Delta\Phi(t)} \rangle_t` in [-pi, pi]: the default.
    plain_mean : float or ndarray, shape (...)
        :math:`\langle \mathrm{wrap}(\Delta\Phi(t)) \rangle_t`, the arithmetic mean of the
        wrapped difference.
    """

    circular_mean: FloatOrArray
    plain_mean: FloatOrArray

    @property
    def value(self) -> FloatOrArray:
        """The default definition, the circular mean."""
        return self.circular_mean


def relative_phase_error_from_phases(
    reference_phase: ArrayLike, player_phase: ArrayLike
) -> RelativePhaseError:
    r"""Relative phase error from phases already computed (see :func:`relative_phase_error`).

    Parameters
    ----------
    reference_phase, player_phase : array_like, shape (..., n_samples)
        Phases in radians (e.g. from :func:`phase`).

    Returns
    -------
    RelativePhaseError
        Circular mean (default) and plain mean of the wrapped difference.

    Notes
    -----
    .. math:: \Delta\Phi(t) = \mathrm{wrap}(\Phi_{ref}(t) - \Phi_{player}(t)), \qquad
              \arg\langle e^{i\Delta\Phi}\rangle_t \ \text{and}\
              \langle\Delta\Phi\rangle_t .

    References
    ----------
    .. [1] M. Lombardi, D. Liuzza, M. di Bernardo, Front. Robot. AI 8:665301 (2021),
       section 4.2. doi:10.3389/frobt.2021.665301

    Examples
    --------
    A difference that swings across +-pi: the plain mean of the wrapped values is near 0,
    the circular mean is near pi.

    >>> p = np.linspace(0, 100, 2000)
    >>> err = relative_phase_error_from_phases(p + np.pi + 0.2 * np.sin(p), p)
    >>> round(abs(float(err.circular_mean)), 2), abs(round(float(err.plain_mean), 1))
    (3.14, 0.0)
    """
    ref = _signal(reference_phase, "reference_phase", 1)
    ply = _signal(player_phase, "player_phase", 1)
    _same_shape(ref, ply, "reference_phase", "player_phase")
    return _relative_phase(ref, ply)


def _relative_phase(ref_phase: FloatArray, player_phase: FloatArray) -> RelativePhaseError:
    diff = wrap_angle(ref_phase - player_phase)
    circ = np.angle(np.mean(np.exp(1j * diff), axis=-1))
    return RelativePhaseError(circular_mean=_out(circ), plain_mean=_out(diff.mean(axis=-1)))


def relative_phase_error(
    reference_pos: ArrayLike, player_pos: ArrayLike, max_harmonics: int = MAX_HARMONICS
) -> RelativePhaseError:
    r"""Relative phase error between the reference and the player over each trial.

    Parameters
    ----------
    reference_pos : array_like, shape (..., n_samples)
        Reference position (mean position of the target's neighbours).
    player_pos : array_like, shape (..., n_samples)
        Position of the player.
    max_harmonics : int, default 1000
        Passed to :func:`phase`.

    Returns
    -------
    RelativePhaseError
        Per trial, the circular mean (default, ``.value``) and the plain mean of the
        wrapped phase difference.

    Notes
    -----
    With :math:`\Phi` from :func:`phase` and
    :math:`\Delta\Phi(t) = \mathrm{wrap}(\Phi_{ref}(t) - \Phi_{player}(t)) \in [-\pi, \pi)`:

    .. math::

        \text{circular mean} = \arg \frac{1}{T}\sum_t e^{i\Delta\Phi(t)}, \qquad
        \text{plain mean} = \frac{1}{T}\sum_t \Delta\Phi(t).

    The circular mean is the default because the difference is an angle: a trial whose
    difference hovers around :math:`\pm\pi` has a plain mean near 0 however good or bad
    it is, and a single excursion across :math:`\pm\pi` shifts the plain mean by up to
    :math:`2\pi/T` per sample, while the circular mean is unaffected. Positive values mean
    the player's phase is behind the reference (it lags). docs/original.md reports that the
    authors' values are centred on 0 with a spread of about 0.03 and that the plain mean
    spreads about four times wider; neither definition is guaranteed to reproduce their
    exact numbers (a player that lags by ``tau`` seconds at frequency ``f`` has a circular
    mean of about :math:`2\pi f \tau`), so both are returned.

    References
    ----------
    .. [1] M. Lombardi, D. Liuzza, M. di Bernardo, Front. Robot. AI 8:665301 (2021),
       section 4.2, metric 1. doi:10.3389/frobt.2021.665301
    .. [2] B. Kralemann et al., Phys. Rev. E 77, 066205 (2008).
       doi:10.1103/PhysRevE.77.066205

    Examples
    --------
    >>> t = np.arange(2010) * DT
    >>> w = 2 * np.pi * 0.25
    >>> err = relative_phase_error(np.sin(w * t + 0.2), np.sin(w * t))
    >>> round(float(err.circular_mean), 2), round(float(err.plain_mean), 2)
    (0.2, 0.2)
    """
    ref = _signal(reference_pos, "reference_pos", 2)
    ply = _signal(player_pos, "player_pos", 2)
    _same_shape(ref, ply, "reference_pos", "player_pos")
    phases = phase(np.stack([ref, ply], axis=0), max_harmonics)
    return _relative_phase(phases[0], phases[1])


# --------------------------------------------------------------------------- synchronisation


def group_synchronization(phases: ArrayLike) -> tuple[FloatArray, FloatOrArray]:
    r"""Group synchronisation index of the cluster-phase method (paper Eq. 5).

    Parameters
    ----------
    phases : array_like, shape (..., n_players, n_samples)
        Phase :math:`\theta_k(t)` of every player in radians (e.g. from :func:`phase`).

    Returns
    -------
    rho_t : ndarray, shape (..., n_samples)
        The group synchronisation :math:`\rho_g(t) \in [0, 1]` at every sample.
    rho_mean : float or ndarray, shape (...)
        Its time average, the index reported per trial.

    Notes
    -----
    Richardson et al. (2012), with circular means (docs/original.md):

    .. math::

        q(t) = \arg \frac{1}{P}\sum_{k=1}^{P} e^{i\theta_k(t)}, \qquad
        \phi_k(t) = \theta_k(t) - q(t), \qquad
        \bar\phi_k = \arg \frac{1}{T}\sum_t e^{i\phi_k(t)},

    .. math::

        \rho_g(t) = \left|\frac{1}{P}\sum_{k=1}^{P} e^{i(\phi_k(t) - \bar\phi_k)}\right|,
        \qquad \rho_g = \frac{1}{T}\sum_t \rho_g(t).

    Constant phase offsets between players are absorbed by :math:`\bar\phi_k`, so players
    locked at any fixed relative phases give 1; independent players give about
    :math:`\sqrt{\pi / (4P)}` (0.44 for four).

    References
    ----------
    .. [1] M. J. Richardson, R. L. Garcia, T. D. Frank, M. Gergor, K. L. Marsh, "Measuring
       group synchrony: a cluster-phase method for analyzing multivariate movement
       time-series", Front. Physiol. 3:405 (2012). doi:10.3389/fphys.2012.00405
    .. [2] F. Alderisio, G. Fiore, R. N. Salesse, B. G. Bardy, M. di Bernardo, "Interaction
       patterns and individual dynamics shape the way we move in synchrony", Sci. Rep.
       7:6846 (2017). doi:10.1038/s41598-017-06559-4

    Examples
    --------
    >>> t = np.arange(2010) * DT
    >>> base = 2 * np.pi * 0.25 * t
    >>> rho_t, rho = group_synchronization(np.stack([base, base + 0.5, base - 1.0]))
    >>> rho_t.shape, round(float(rho), 6)
    ((2010,), 1.0)
    """
    th = _signal(phases, "phases", 1)
    if th.ndim < 2:
        raise CyberplayerError(
            f"phases must have shape (..., n_players, n_samples), got shape {th.shape}"
        )
    if th.shape[-2] < 2:
        raise CyberplayerError(
            f"group synchronisation needs at least 2 players, got {th.shape[-2]}"
        )
    unit = np.exp(1j * th)
    q = np.angle(unit.mean(axis=-2, keepdims=True))
    rel = unit * np.exp(-1j * q)  # e^{i phi_k(t)}
    phi_bar = np.angle(rel.mean(axis=-1, keepdims=True))
    rho_t = np.abs(np.mean(rel * np.exp(-1j * phi_bar), axis=-2))
    return rho_t, _out(rho_t.mean(axis=-1))


def group_synchronization_surrogates(
    phases: ArrayLike, rng: np.random.Generator, n_surrogates: int = 20
) -> tuple[FloatOrArray, FloatOrArray]:
    """Chance level of :func:`group_synchronization` for the same group size and length.

    The index is biased upwards for small groups and short records (independent players
    give about ``sqrt(pi / (4 P))``), so values of groups of different sizes are compared
    through their excess over surrogates: each player's phase series is circularly
    shifted by its own random lag (uniform over the middle half of the record), which
    keeps every player's own motion and destroys their timing relative to each other.

    Parameters
    ----------
    phases : array_like, shape (..., n_players, n_samples)
    rng : numpy.random.Generator
        Source of the lags.
    n_surrogates : int
        Surrogate groups per trial.

    Returns
    -------
    mean, sd : float or ndarray, shape (...)
        Mean and standard deviation of the surrogates' index, per trial.

    A strictly periodic motion stays locked to itself under any shift, so the surrogates
    are meaningful for motion whose frequency wanders, as people's and the VTs' does.

    Examples
    --------
    Four players sharing one wandering rhythm, against the chance level of their size:

    >>> rng = np.random.default_rng(0)
    >>> rhythm = np.cumsum(2 * np.pi * DT * rng.uniform(0.1, 0.6, 2010))
    >>> players = rhythm + 0.1 * rng.standard_normal((4, 2010))
    >>> chance, spread = group_synchronization_surrogates(players, rng)
    >>> bool(group_synchronization(players)[1] > 0.99 > chance + 4 * spread)
    True
    """
    th = _signal(phases, "phases", 1)
    if th.ndim < 2 or th.shape[-2] < 2:
        raise CyberplayerError(
            f"phases must have shape (..., n_players >= 2, n_samples), got shape {th.shape}"
        )
    if n_surrogates < 1:
        raise CyberplayerError(f"n_surrogates must be at least 1, got {n_surrogates}")
    n = th.shape[-1]
    idx = np.arange(n)
    values = []
    for _ in range(n_surrogates):
        lags = rng.integers(n // 4, max(n // 4 + 1, 3 * n // 4), size=(*th.shape[:-1], 1))
        shifted = np.take_along_axis(th, (idx + lags) % n, axis=-1)
        values.append(group_synchronization(shifted)[1])
    stack = np.stack([np.asarray(v) for v in values])
    return _out(stack.mean(axis=0)), _out(
        stack.std(axis=0, ddof=1) if n_surrogates > 1 else np.zeros(stack.shape[1:])
    )


def group_synchronization_from_positions(
    positions: ArrayLike, max_harmonics: int = MAX_HARMONICS
) -> tuple[FloatArray, FloatOrArray]:
    r"""Group synchronisation (paper Eq. 5) from positions, phases by :func:`phase`.

    Parameters
    ----------
    positions : array_like, shape (..., n_players, n_samples)
        Positions of every player of the group.
    max_harmonics : int, default 1000
        Passed to :func:`phase`.

    Returns
    -------
    rho_t : ndarray, shape (..., n_samples)
    rho_mean : float or ndarray, shape (...)
        As :func:`group_synchronization`.

    Notes
    -----
    ``group_synchronization(phase(positions))``; see :func:`group_synchronization`.

    References
    ----------
    .. [1] M. J. Richardson et al., Front. Physiol. 3:405 (2012).
       doi:10.3389/fphys.2012.00405

    Examples
    --------
    >>> t = np.arange(2010) * DT
    >>> pos = np.stack([0.1 * np.sin(2 * np.pi * 0.25 * t + d) for d in (0.0, 0.3, 0.6, 0.9)])
    >>> round(float(group_synchronization_from_positions(pos)[1]), 3)
    1.0
    """
    pos = _signal(positions, "positions", 2)
    if pos.ndim < 2:
        raise CyberplayerError(
            f"positions must have shape (..., n_players, n_samples), got shape {pos.shape}"
        )
    return group_synchronization(phase(pos, max_harmonics))


def dyadic_synchronization(reference_phase: ArrayLike, player_phase: ArrayLike) -> FloatOrArray:
    r"""Dyadic synchronisation index of the player and the reference over a trial.

    Parameters
    ----------
    reference_phase : array_like, shape (..., n_samples)
        Phase of the reference (mean position of the target's neighbours), radians.
    player_phase : array_like, shape (..., n_samples)
        Phase of the player, radians.

    Returns
    -------
    float or ndarray, shape (...)
        The index in [0, 1].

    Notes
    -----
    .. math:: \rho = \left|\frac{1}{T}\sum_t e^{i(\Phi_{ref}(t) - \Phi_{player}(t))}\right|

    The paper labels its reported numbers (0.821 +- 0.086 / 0.804 +- 0.046) as the group
    synchronisation of Eq. 5, but in the authors' per-trial results they equal this
    dyadic index (docs/original.md, "Validation metrics"); report both.

    References
    ----------
    .. [1] M. Lombardi, D. Liuzza, M. di Bernardo, Front. Robot. AI 8:665301 (2021),
       section 4.2. doi:10.3389/frobt.2021.665301

    Examples
    --------
    >>> p = np.linspace(0, 60, 2010)
    >>> round(float(dyadic_synchronization(p + 0.7, p)), 6)
    1.0
    """
    ref = _signal(reference_phase, "reference_phase", 1)
    ply = _signal(player_phase, "player_phase", 1)
    _same_shape(ref, ply, "reference_phase", "player_phase")
    return _out(np.abs(np.mean(np.exp(1j * (ref - ply)), axis=-1)))


# --------------------------------------------------------------------------- kinematics


def velocity_emd(
    v_a: ArrayLike,
    v_b: ArrayLike,
    bins: int | ArrayLike | None = None,
    value_range: tuple[float, float] | None = None,
) -> FloatOrArray:
    r"""Earth mover's distance between two velocity distributions.

    Parameters
    ----------
    v_a, v_b : array_like, shape (..., n_samples)
        Velocity samples; the leading shapes must match, the sample counts may differ.
    bins : int or array_like, optional
        ``None`` (default): the distance between the empirical distributions of the
        samples (exact, no binning). An int or bin edges: the distance between the two
        normalised histograms on common bins, each bin's mass at its centre (the usual
        EMD between velocity PDFs of the mirror-game literature).
    value_range : (float, float), optional
        Range of the histogram when ``bins`` is an int; default the common range of both.

    Returns
    -------
    float or ndarray, shape (...)
        The distance in velocity units.

    Notes
    -----
    The 1-D Wasserstein distance (``scipy.stats.wasserstein_distance``),

    .. math:: \mathrm{EMD}(a, b) = \int_{-\infty}^{\infty} |F_a(v) - F_b(v)|\, dv,

    with :math:`F` the empirical (or histogram) cumulative distributions. For equal sample
    counts it is computed for all trials at once as :math:`\langle |a_{(i)} - b_{(i)}|
    \rangle_i` of the sorted samples.

    References
    ----------
    .. [1] Y. Rubner, C. Tomasi, L. J. Guibas, "The earth mover's distance as a metric for
       image retrieval", Int. J. Comput. Vis. 40, 99-121 (2000).
       doi:10.1023/A:1026543900054
    .. [2] P. Slowinski et al., "Dynamic similarity promotes interpersonal coordination in
       joint action", J. R. Soc. Interface 13:20151093 (2016). doi:10.1098/rsif.2015.1093

    Examples
    --------
    >>> v = np.random.default_rng(0).normal(size=1000)
    >>> float(velocity_emd(v, v)), round(float(velocity_emd(v, v + 0.5)), 6)
    (0.0, 0.5)
    """
    a = _signal(v_a, "v_a", 1)
    b = _signal(v_b, "v_b", 1)
    if a.shape[:-1] != b.shape[:-1]:
        raise CyberplayerError(
            f"v_a has leading shape {a.shape[:-1]} but v_b has leading shape {b.shape[:-1]}"
        )
    lead = a.shape[:-1]
    if bins is None:
        if a.shape[-1] == b.shape[-1]:
            return _out(np.mean(np.abs(np.sort(a, axis=-1) - np.sort(b, axis=-1)), axis=-1))
        fa, fb = a.reshape(-1, a.shape[-1]), b.reshape(-1, b.shape[-1])
        res = np.array([wasserstein_distance(x, y) for x, y in zip(fa, fb, strict=True)])
        return _out(res.reshape(lead))
    if value_range is None:
        value_range = (float(min(a.min(), b.min())), float(max(a.max(), b.max())))
    if isinstance(bins, int | np.integer) and not isinstance(bins, bool):
        if bins < 1:
            raise CyberplayerError(f"bins must be a positive integer, got {bins}")
        lo, hi = value_range
        if not (math.isfinite(lo) and math.isfinite(hi) and hi >= lo):
            raise CyberplayerError(f"value_range must be finite with low <= high: {value_range}")
        edges = np.linspace(lo, hi if hi > lo else lo + 1.0, int(bins) + 1)
    else:
        edges = np.asarray(bins, dtype=np.float64)
        if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
            raise CyberplayerError("bins must be an int or a 1-D increasing array of >= 2 edges")
    centres = 0.5 * (edges[1:] + edges[:-1])
    fa, fb = a.reshape(-1, a.shape[-1]), b.reshape(-1, b.shape[-1])
    out = np.empty(fa.shape[0])
    for i, (x, y) in enumerate(zip(fa, fb, strict=True)):
        ha, _ = np.histogram(x, edges)
        hb, _ = np.histogram(y, edges)
        if ha.sum() == 0 or hb.sum() == 0:
            raise CyberplayerError(f"trial {i}: no velocity sample falls inside the bins")
        out[i] = wasserstein_distance(centres, centres, ha, hb)
    return _out(out.reshape(lead))


def motion_is_degenerate(
    x: ArrayLike, min_sd: float = MIN_MOTION_SD, min_cycles: float = MIN_CYCLES
) -> BoolOrArray:
    r"""Flag trials whose phase is ill-defined because the player barely moves.

    Parameters
    ----------
    x : array_like, shape (..., n_samples)
        Position signals.
    min_sd : float, default 0.01
        Smallest position standard deviation of a usable trial (a tenth of a VT's
        typical 0.10-0.12 on the [-0.5, 0.5] track).
    min_cycles : float, default 2
        Smallest number of full Hilbert protophase cycles of a usable trial (the
        protophase-to-phase transformation needs full periods).

    Returns
    -------
    bool or ndarray of bool, shape (...)
        True where the trial should be flagged rather than averaged in.

    Notes
    -----
    A trial is degenerate when :math:`\mathrm{sd}(x) < \mathrm{min\_sd}` or when its
    protophase covers fewer than ``min_cycles`` turns,
    :math:`(\max_t\theta - \min_t\theta) / 2\pi < \mathrm{min\_cycles}`. For such a trial
    the cross-covariance, the phase and the synchronisation indices are noise (or NaN).

    References
    ----------
    .. [1] B. Kralemann et al., Phys. Rev. E 77, 066205 (2008).
       doi:10.1103/PhysRevE.77.066205

    Examples
    --------
    >>> t = np.arange(2010) * DT
    >>> moving = 0.1 * np.sin(2 * np.pi * 0.25 * t)
    >>> motion_is_degenerate(np.stack([moving, 1e-4 * moving, np.zeros_like(t)])).tolist()
    [False, True, True]
    """
    _positive(min_sd, "min_sd")
    if not (math.isfinite(min_cycles) and min_cycles >= 0):
        raise CyberplayerError(f"min_cycles must be a non-negative number, got {min_cycles!r}")
    arr = _signal(x, "x", 2)
    sd = arr.std(axis=-1)
    theta = hilbert_protophase(arr)
    turns = (theta.max(axis=-1) - theta.min(axis=-1)) / _TWO_PI
    return _out((sd < min_sd) | (turns < min_cycles))


# --------------------------------------------------------------------------- all at once


@dataclass(frozen=True)
class TrialMetrics:
    """All validation metrics of one player, per trial (:func:`trial_metrics`).

    Each field is a float for one trial or an array of the leading (trial) shape.

    Attributes
    ----------
    relative_phase_error : float or ndarray
        Circular mean of the wrapped phase difference reference - player (radians).
    relative_phase_error_plain : float or ndarray
        Plain mean of the wrapped phase difference (radians).
    rms_error : float or ndarray
        RMS position error to the reference.
    time_lag_s : float or ndarray
        Lag of the maximum cross-covariance (s), negative when the player lags.
    max_cross_covariance : float or ndarray
        The maximum normalised cross-covariance K.
    group_synchronization : float or ndarray
        Cluster-phase index of Eq. 5 over the player and the other group members.
    dyadic_synchronization : float or ndarray
        Dyadic index of the player and the reference (the paper's reported numbers).
    velocity_emd : float or ndarray
        Earth mover's distance between the player's and the target's velocities.
    degenerate : bool or ndarray of bool
        True where the player's motion is too small for a well-defined phase.
    """

    relative_phase_error: FloatOrArray
    relative_phase_error_plain: FloatOrArray
    rms_error: FloatOrArray
    time_lag_s: FloatOrArray
    max_cross_covariance: FloatOrArray
    group_synchronization: FloatOrArray
    dyadic_synchronization: FloatOrArray
    velocity_emd: FloatOrArray
    degenerate: BoolOrArray


def trial_metrics(
    player_pos: ArrayLike,
    player_vel: ArrayLike,
    neighbour_mean_pos: ArrayLike,
    other_positions: ArrayLike,
    target_vel: ArrayLike,
    dt: float = DT,
    max_lag_s: float = MAX_LAG_S,
    max_harmonics: int = MAX_HARMONICS,
) -> TrialMetrics:
    r"""Every validation metric of one player over one or many trials.

    Parameters
    ----------
    player_pos, player_vel : array_like, shape (..., n_samples)
        Position and velocity of the player (CP or VT4).
    neighbour_mean_pos : array_like, shape (..., n_samples)
        Mean position of the target's neighbours (the reference).
    other_positions : array_like, shape (..., n_others, n_samples)
        Positions of the other group members (VT5, VT6, VT7); the player is added to them
        for the group synchronisation.
    target_vel : array_like, shape (..., n_samples')
        Velocity the player's velocity distribution is compared with (the target VT's).
    dt : float, default 0.03
        Sampling step in seconds.
    max_lag_s : float, default 1.5
        Lag window of the cross-covariance.
    max_harmonics : int, default 1000
        Passed to :func:`phase`.

    Returns
    -------
    TrialMetrics
        The five metrics of the paper plus the dyadic synchronisation, the velocity EMD
        and the degenerate-motion flag.

    Notes
    -----
    The phases of the player, the reference and the others are computed once, in one
    batch; see the individual functions for the formulas. Degenerate trials are flagged,
    not dropped: the caller decides.

    References
    ----------
    .. [1] M. Lombardi, D. Liuzza, M. di Bernardo, Front. Robot. AI 8:665301 (2021),
       section 4.2. doi:10.3389/frobt.2021.665301

    Examples
    --------
    >>> t = np.arange(2010) * DT
    >>> w = 2 * np.pi * 0.25
    >>> others = np.stack([0.1 * np.sin(w * t + d) for d in (0.1, 0.0, -0.1)])
    >>> ref = others[:2].mean(axis=0)
    >>> m = trial_metrics(ref, np.gradient(ref, DT), ref, others, np.gradient(ref, DT))
    >>> float(m.rms_error), float(m.time_lag_s), round(float(m.max_cross_covariance), 6)
    (0.0, 0.0, 1.0)
    >>> round(float(m.group_synchronization), 3), bool(m.degenerate)
    (1.0, False)
    """
    x = _signal(player_pos, "player_pos", 2)
    ref = _signal(neighbour_mean_pos, "neighbour_mean_pos", 2)
    _same_shape(x, ref, "player_pos", "neighbour_mean_pos")
    others = _signal(other_positions, "other_positions", 2)
    if others.ndim != x.ndim + 1 or others.shape[:-2] + others.shape[-1:] != x.shape:
        raise CyberplayerError(
            f"other_positions must have shape (..., n_others, n_samples) matching player_pos "
            f"{x.shape}, got {others.shape}"
        )
    vel = _signal(player_vel, "player_vel", 1)
    _same_shape(x, vel, "player_pos", "player_vel")
    tvel = _signal(target_vel, "target_vel", 1)

    xc = cross_covariance(ref, x, max_lag_s=max_lag_s, dt=dt)
    stacked = np.concatenate([x[..., None, :], ref[..., None, :], others], axis=-2)
    phases = phase(stacked, max_harmonics)
    p_player, p_ref = phases[..., 0, :], phases[..., 1, :]
    rpe = _relative_phase(p_ref, p_player)
    group = np.concatenate([phases[..., :1, :], phases[..., 2:, :]], axis=-2)
    _, rho = group_synchronization(group)
    return TrialMetrics(
        relative_phase_error=rpe.circular_mean,
        relative_phase_error_plain=rpe.plain_mean,
        rms_error=rms_error(x, ref),
        time_lag_s=xc.lag_s,
        max_cross_covariance=xc.K,
        group_synchronization=rho,
        dyadic_synchronization=dyadic_synchronization(p_ref, p_player),
        velocity_emd=velocity_emd(vel, tvel),
        degenerate=motion_is_degenerate(x),
    )
