"""Built-in motor signatures of the seven virtual trainers VT1..VT7, needing no data file.

The paper's VTs are driven by Markov chains trained on seven people
(:class:`~cyberplayer.game.signature.markov.MarkovChainSignature`, the authors' files). So
that the library works without those files, this module offers seven signatures of its
own design: smooth random oscillations with per-VT frequency, amplitude, waveform,
regularity, pauses and direction changes, chosen so that each has the summary
statistics of the authors' generated references (docs/original.md, "Motor signature"):
position within [-0.5, 0.5], position standard deviation about 0.17-0.23, velocity
standard deviation about 0.39-0.47, dominant frequency 0.15-1.5 Hz. They are *not*
copies of the authors' models, and the seven differ as seven people would.

Generator (:class:`OscillatorSignature`)
----------------------------------------
Time ``t_k = 0.03 k``. Three smooth Gaussian processes (:func:`smooth_noise`, zero mean,
standard deviation ``sigma``, correlation time ``tau``) modulate a phase oscillator::

    f(t)   = f0 * exp(eta_f(t) - sigma_f**2 / 2)           stroke frequency, Hz
    A(t)   = A0 * exp(eta_a(t) - sigma_a**2 / 2)           stroke amplitude
    phi(t) = phi0 + 2 pi * integral_0^t f(s) g(s) ds        phi0 ~ U(0, 2 pi)
    y(t)   = A(t) [sin phi + h2 sin(2 phi + psi2) + h3 sin(3 phi + psi3)] + c(t)
    x(t)   = L tanh(y(t) / L)                              soft limit, L = 0.45

``c(t)`` is a slowly wandering centre (``drift``). The gate ``g(t)`` makes pauses and
direction changes: pause times form a Poisson process of rate ``pause_rate_hz``; each
pause is a raised-cosine dip of random width (mean ``pause_duration_s``) and
``g = max(1 - (1 + rho) * dips, -rho)``, so with ``reversal`` ``rho = 0`` the movement
stops and with ``rho > 0`` it briefly runs backwards. The second harmonic ``h2`` (with
``psi2 = 0``) makes the strokes one way faster than the other (skewed velocity); the
third harmonic flattens the stroke ends (``psi3 = 0``: the hand dwells at the turning
points) or sharpens them (``psi3 = pi``: near-triangular strokes of constant speed).
Alone, ``h2 <= 1/2`` or ``h3 <= 1/9`` keeps every stroke monotone (no wiggles).

The soft limit keeps ``|x| < 0.45`` without the corners of a hard clip. ``x`` then goes
through the same tail as the authors' signature: zero-phase Butterworth low-pass (order
2, cut-off 0.6 of Nyquist, padding 6), clip to the track (inactive in practice) and
4th-order finite-difference velocity (:func:`~cyberplayer.game.signature._dsp.signature_tail`).

The amplitudes ``A0`` and frequencies ``f0`` of :data:`BUILTIN_PARAMS` were calibrated by
simulation (means over 400 trials of 60 s) to the per-VT targets below; the other
parameters set each VT's style. The last column is the mean peak of the position
periodogram.

====  ==========================================  =======  =======  ==========
VT    style                                       pos. sd  vel. sd  peak (Hz)
====  ==========================================  =======  =======  ==========
VT1   steady, near-sinusoidal, very regular       0.190    0.440    0.36
VT2   dwells at the turning points, fast strokes  0.215    0.445    0.30
VT3   quick and irregular in frequency            0.180    0.450    0.38
VT4   asymmetric strokes, occasional pauses       0.180    0.405    0.33
VT5   hesitant: pauses and direction changes      0.210    0.405    0.29
VT6   triangular strokes of constant speed        0.200    0.410    0.32
VT7   wandering amplitude and centre              0.210    0.420    0.31
====  ==========================================  =======  =======  ==========

Examples
--------
>>> sig = builtin_signature(4)
>>> x, v = sig.generate(60.0, np.random.default_rng(0))
>>> sig.name, x.shape, bool(np.all(np.abs(x) <= 0.5))
('VT4', (2010,), True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from cyberplayer.core.constants import DT, X_MAX, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.signature import _dsp

__all__ = [
    "BUILTIN_NAMES",
    "BUILTIN_PARAMS",
    "OscillatorParams",
    "OscillatorSignature",
    "builtin_signature",
    "smooth_noise",
]


def smooth_noise(
    n: int, sigma: float, tau_s: float, rng: np.random.Generator, dt: float = DT
) -> NDArray[np.float64]:
    """Stationary smooth Gaussian noise: white noise through two first-order low-passes.

    Parameters
    ----------
    n : int
        Number of samples.
    sigma : float
        Standard deviation of every sample (>= 0; 0 gives zeros without drawing).
    tau_s : float
        Time constant of each low-pass stage, seconds.
    rng : numpy.random.Generator
        Source of the white noise.
    dt : float
        Sampling step, seconds.

    Returns
    -------
    ndarray, shape (n,)

    Notes
    -----
    ``y[k] = 2 r y[k-1] - r**2 y[k-2] + c e[k]``, ``e ~ N(0, 1)``, ``r = exp(-dt / tau)``:
    a double pole at ``r``, the sampled form of a critically damped second-order
    process, whose paths (unlike an Ornstein-Uhlenbeck process) are differentiable, so
    a modulated oscillation keeps a continuous velocity. Its impulse response
    ``(k + 1) r**k`` has energy ``(1 + r**2) / (1 - r**2)**3``, hence
    ``c = sigma * sqrt((1 - r**2)**3 / (1 + r**2))``. A burn-in of ``4 tau`` is
    discarded so that the returned samples are stationary.
    """
    if sigma < 0 or tau_s <= 0:
        raise ValueError(f"need sigma >= 0 and tau_s > 0, got sigma={sigma}, tau_s={tau_s}")
    if sigma == 0 or n == 0:
        return np.zeros(n)
    r = math.exp(-dt / tau_s)
    burn = math.ceil(4.0 * tau_s / dt)
    c = sigma * math.sqrt((1.0 - r * r) ** 3 / (1.0 + r * r))
    e = rng.standard_normal(n + burn)
    y = signal.lfilter([c], [1.0, -2.0 * r, r * r], e)
    return np.asarray(y[burn:], dtype=np.float64)


@dataclass(frozen=True)
class OscillatorParams:
    """Parameters of one built-in signature (see the module docstring for the model).

    Attributes
    ----------
    frequency_hz : float
        Mean stroke frequency ``f0``, Hz (a stroke = one back-and-forth cycle).
    amplitude : float
        Mean amplitude ``A0`` of the fundamental, track units (before the soft limit).
    frequency_jitter : float
        Standard deviation of ``log f`` (0.1 = frequency varies by about 10 %).
    frequency_tau_s : float
        Correlation time of the frequency variations, seconds.
    amplitude_jitter : float
        Standard deviation of ``log A``.
    amplitude_tau_s : float
        Correlation time of the amplitude variations, seconds.
    harmonic2, phase2 : float
        Relative amplitude and phase (rad) of the second harmonic (stroke asymmetry).
    harmonic3, phase3 : float
        Relative amplitude and phase (rad) of the third harmonic (0: dwelling stroke
        ends; pi: triangular strokes).
    pause_rate_hz : float
        Mean number of pauses per second (Poisson).
    pause_duration_s : float
        Mean width of a pause dip, seconds (gamma distributed, shape 4).
    reversal : float
        Depth ``rho`` of a direction change during a pause: 0 stops, 0.5 runs the stroke
        backwards at up to half speed.
    drift : float
        Standard deviation of the wandering centre ``c(t)``, track units.
    drift_tau_s : float
        Correlation time of the centre, seconds.
    limit : float
        Soft-limit level ``L`` of ``x = L tanh(y / L)``, track units, in (0, 0.5].
    """

    frequency_hz: float
    amplitude: float
    frequency_jitter: float = 0.1
    frequency_tau_s: float = 8.0
    amplitude_jitter: float = 0.1
    amplitude_tau_s: float = 8.0
    harmonic2: float = 0.0
    phase2: float = 0.0
    harmonic3: float = 0.0
    phase3: float = 0.0
    pause_rate_hz: float = 0.0
    pause_duration_s: float = 0.8
    reversal: float = 0.0
    drift: float = 0.0
    drift_tau_s: float = 10.0
    limit: float = 0.45

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ValueError(f"{f.name} must be finite, got {value!r}")
        positive = (
            "frequency_hz",
            "amplitude",
            "frequency_tau_s",
            "amplitude_tau_s",
            "pause_duration_s",
            "drift_tau_s",
            "limit",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        non_negative = (
            "frequency_jitter",
            "amplitude_jitter",
            "harmonic2",
            "harmonic3",
            "pause_rate_hz",
            "reversal",
            "drift",
        )
        for name in non_negative:
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)!r}")
        if self.limit > X_MAX:
            raise ValueError(f"limit must be at most the track half-length 0.5, got {self.limit}")


@dataclass(frozen=True)
class OscillatorSignature:
    """A built-in stochastic signature: modulated, gated, soft-limited oscillation.

    Parameters
    ----------
    name : str
        Identifier, e.g. ``"VT4"``.
    params : OscillatorParams
        The generator's parameters.
    """

    name: str
    params: OscillatorParams

    def raw_position(self, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """The soft-limited oscillation ``x`` of ``n`` samples, before the shared tail.

        Random numbers are drawn in a fixed order: initial phase, frequency noise,
        amplitude noise, centre noise, number of pauses, their times, their widths.
        """
        p = self.params
        t: NDArray[np.float64] = DT * np.arange(n, dtype=np.float64)
        phi0 = rng.uniform(0.0, 2.0 * np.pi)
        eta_f = smooth_noise(n, p.frequency_jitter, p.frequency_tau_s, rng)
        eta_a = smooth_noise(n, p.amplitude_jitter, p.amplitude_tau_s, rng)
        centre = smooth_noise(n, p.drift, p.drift_tau_s, rng)
        # exp(eta - sigma^2/2) has mean 1: f0 and A0 are the means of f(t) and A(t).
        freq = p.frequency_hz * np.exp(eta_f - 0.5 * p.frequency_jitter**2)
        amp = p.amplitude * np.exp(eta_a - 0.5 * p.amplitude_jitter**2)
        gate = self._gate(t, rng)
        # phi[k] = phi0 + 2 pi dt sum_{j<k} f[j] g[j] (left Riemann sum of the integral).
        dphi = 2.0 * np.pi * DT * freq * gate
        phi = phi0 + np.concatenate(([0.0], np.cumsum(dphi[:-1])))
        wave = np.sin(phi)
        if p.harmonic2:
            wave += p.harmonic2 * np.sin(2.0 * phi + p.phase2)
        if p.harmonic3:
            wave += p.harmonic3 * np.sin(3.0 * phi + p.phase3)
        y = amp * wave + centre
        return np.asarray(p.limit * np.tanh(y / p.limit), dtype=np.float64)

    def _gate(self, t: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
        p = self.params
        duration = t.size * DT
        n_pauses = int(rng.poisson(p.pause_rate_hz * duration)) if p.pause_rate_hz else 0
        if n_pauses == 0:
            return np.ones_like(t)
        centres = rng.uniform(0.0, duration, n_pauses)
        widths = p.pause_duration_s * rng.gamma(4.0, 0.25, n_pauses)  # mean 1, cv 0.5
        u = (t[None, :] - centres[:, None]) / widths[:, None]
        dips = np.where(np.abs(u) < 0.5, 0.5 + 0.5 * np.cos(2.0 * np.pi * u), 0.0).sum(axis=0)
        return np.maximum(1.0 - (1.0 + p.reversal) * dips, -p.reversal)

    def generate(
        self, duration_s: float, rng: np.random.Generator
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One trial's reference position and velocity (:meth:`Signature.generate`)."""
        n = n_steps(duration_s)
        return _dsp.signature_tail(self.raw_position(n, rng), clip=True)


#: Names of the built-in signatures, index ``k - 1`` for VT ``k``.
BUILTIN_NAMES: tuple[str, ...] = ("VT1", "VT2", "VT3", "VT4", "VT5", "VT6", "VT7")

#: Parameters of VT1..VT7 (own design; amplitude and frequency calibrated, see above).
BUILTIN_PARAMS: dict[str, OscillatorParams] = {
    # Steady: almost a sinusoid, slow small variations.
    "VT1": OscillatorParams(
        frequency_hz=0.368,
        amplitude=0.297,
        frequency_jitter=0.08,
        frequency_tau_s=10.0,
        amplitude_jitter=0.08,
    ),
    # Dweller: flat stroke ends (third harmonic in phase), rare short pauses.
    "VT2": OscillatorParams(
        frequency_hz=0.318,
        amplitude=0.340,
        frequency_jitter=0.12,
        harmonic3=0.1,
        pause_rate_hz=0.08,
        pause_duration_s=1.0,
    ),
    # Quick and irregular: strong, fast frequency variations.
    "VT3": OscillatorParams(
        frequency_hz=0.391,
        amplitude=0.275,
        frequency_jitter=0.22,
        frequency_tau_s=3.0,
        amplitude_jitter=0.15,
        amplitude_tau_s=4.0,
    ),
    # Asymmetric strokes (second harmonic), occasional pauses.
    "VT4": OscillatorParams(
        frequency_hz=0.346,
        amplitude=0.274,
        frequency_jitter=0.12,
        harmonic2=0.2,
        phase2=0.0,
        pause_rate_hz=0.05,
        pause_duration_s=0.7,
    ),
    # Hesitant: frequent pauses that often turn into short direction changes.
    "VT5": OscillatorParams(
        frequency_hz=0.323,
        amplitude=0.336,
        frequency_jitter=0.15,
        frequency_tau_s=6.0,
        pause_rate_hz=0.15,
        pause_duration_s=1.2,
        reversal=0.5,
    ),
    # Triangular strokes of nearly constant speed, slowly drifting amplitude and centre.
    "VT6": OscillatorParams(
        frequency_hz=0.323,
        amplitude=0.321,
        frequency_jitter=0.10,
        amplitude_jitter=0.12,
        harmonic3=0.11,
        phase3=np.pi,
        drift=0.03,
    ),
    # Wanderer: strongly modulated amplitude and a wandering centre.
    "VT7": OscillatorParams(
        frequency_hz=0.320,
        amplitude=0.334,
        frequency_jitter=0.15,
        amplitude_jitter=0.25,
        amplitude_tau_s=5.0,
        drift=0.06,
        drift_tau_s=8.0,
    ),
}


def builtin_signature(k: int) -> OscillatorSignature:
    """The built-in signature of virtual trainer ``VT{k}``, ``k`` in 1..7.

    Raises
    ------
    CyberplayerError
        ``k`` is not one of 1..7.

    Examples
    --------
    >>> builtin_signature(1).name
    'VT1'
    """
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 1 <= k <= 7:
        raise CyberplayerError(f"built-in signatures are VT1..VT7, got k={k!r}")
    name = BUILTIN_NAMES[int(k) - 1]
    return OscillatorSignature(name=name, params=BUILTIN_PARAMS[name])
