"""The Haken-Kelso-Bunz (HKB) oscillator of paper Eq. 3.

.. math::

    \\ddot x + (\\alpha x^2 + \\beta \\dot x^2 - \\gamma)\\,\\dot x + \\omega^2 x = u

Every player of the mirror game (virtual trainers and the cyber player) moves as an HKB
oscillator. REFERENCE.md: alpha = 1, beta = 2, gamma = -1 for every agent, so the damping
``(x^2 + 2 v^2 + 1) v`` is always dissipative and an uncontrolled agent comes to rest; with
``gamma > 0`` the same equation has a stable limit cycle (Haken et al. 1985).

All functions are pure and vectorised: every argument may be a scalar or an array, and
arrays broadcast against each other (one element per agent, any leading trial axes).

References
----------
Haken, H., Kelso, J. A. S., Bunz, H. (1985). A theoretical model of phase transitions in
human hand movements. Biol. Cybern. 51, 347-356. doi:10.1007/BF00336922
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .constants import DT, X_MAX, X_MIN

FloatArray = NDArray[np.float64]
#: A scalar or an array of parameters, one per agent.
Param = float | FloatArray


@dataclass(frozen=True)
class HKBParams:
    """Parameters of one HKB oscillator (paper Eq. 3).

    Attributes
    ----------
    omega : float
        Natural angular frequency, rad/s.
    alpha, beta, gamma : float
        Damping coefficients (dimensionless in the game's units); REFERENCE.md gives
        1, 2 and -1 for every agent.
    """

    omega: float
    alpha: float = 1.0
    beta: float = 2.0
    gamma: float = -1.0


def acceleration(
    x: ArrayLike,
    v: ArrayLike,
    u: ArrayLike,
    *,
    omega: Param,
    alpha: Param = 1.0,
    beta: Param = 2.0,
    gamma: Param = -1.0,
) -> FloatArray:
    """Acceleration of the HKB oscillator, ``u - (alpha x^2 + beta v^2 - gamma) v - omega^2 x``.

    Parameters
    ----------
    x, v : array_like
        Position (track units) and velocity (units/s).
    u : array_like
        Control input, an acceleration (units/s^2).
    omega, alpha, beta, gamma : array_like
        HKB parameters (see :class:`HKBParams`).

    Returns
    -------
    ndarray
        Acceleration, units/s^2, broadcast shape of the inputs.

    Examples
    --------
    >>> float(acceleration(0.1, 0.0, 0.0, omega=1.0))
    -0.1
    """
    xa = np.asarray(x, dtype=float)
    va = np.asarray(v, dtype=float)
    ua = np.asarray(u, dtype=float)
    return np.asarray(ua - (alpha * xa * xa + beta * va * va - gamma) * va - omega * omega * xa)


def rk4_step(
    x: ArrayLike,
    v: ArrayLike,
    u: ArrayLike,
    *,
    omega: Param,
    alpha: Param = 1.0,
    beta: Param = 2.0,
    gamma: Param = -1.0,
    dt: float = DT,
) -> tuple[FloatArray, FloatArray]:
    """One classical Runge-Kutta step of Eq. 3 with the control ``u`` held constant.

    This is how the cyber player moves: REFERENCE.md, one RK4 step of 0.03 s per decision,
    with the target VT's HKB parameters. The result is *not* clipped to the track; see
    :func:`clip_to_track`.

    Returns
    -------
    (x_next, v_next) : tuple of ndarray
        State after ``dt`` seconds.

    Examples
    --------
    A free oscillator with no damping keeps its energy to RK4 accuracy:

    >>> x, v = 0.3, 0.0
    >>> for _ in range(1000):
    ...     x, v = rk4_step(x, v, 0.0, omega=2.0, alpha=0.0, beta=0.0, gamma=0.0, dt=0.01)
    >>> bool(abs((4.0 * x**2 + v**2) - 4.0 * 0.09) < 1e-8)
    True
    """
    x0 = np.asarray(x, dtype=float)
    v0 = np.asarray(v, dtype=float)

    def acc(xs: FloatArray, vs: FloatArray) -> FloatArray:
        return acceleration(xs, vs, u, omega=omega, alpha=alpha, beta=beta, gamma=gamma)

    a1 = acc(x0, v0)
    x2, v2 = x0 + 0.5 * dt * v0, v0 + 0.5 * dt * a1
    a2 = acc(x2, v2)
    x3, v3 = x0 + 0.5 * dt * v2, v0 + 0.5 * dt * a2
    a3 = acc(x3, v3)
    x4, v4 = x0 + dt * v3, v0 + dt * a3
    a4 = acc(x4, v4)
    x_next = x0 + dt / 6.0 * (v0 + 2.0 * v2 + 2.0 * v3 + v4)
    v_next = v0 + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return x_next, v_next


def clip_to_track(x: ArrayLike) -> FloatArray:
    """Clip positions to the track [-0.5, 0.5].

    REFERENCE.md: after each step the position is clipped; the velocity is left unchanged.
    """
    return np.clip(np.asarray(x, dtype=float), X_MIN, X_MAX)


def limit_cycle_amplitude(omega: float, alpha: float, beta: float, gamma: float) -> float:
    """First-harmonic estimate of the HKB limit-cycle amplitude (requires ``gamma > 0``).

    Averaging ``x = A cos(omega t)`` over one period balances the energy pumped in by
    ``gamma`` against the nonlinear damping:
    ``gamma = alpha A^2 / 4 + 3 beta omega^2 A^2 / 4``, so
    ``A = 2 sqrt(gamma / (alpha + 3 beta omega^2))``.

    Examples
    --------
    >>> round(limit_cycle_amplitude(1.0, 1.0, 1.0, 1.0), 6)
    1.0
    """
    if gamma <= 0:
        raise ValueError(f"an HKB limit cycle needs gamma > 0, got gamma={gamma}")
    return float(2.0 * np.sqrt(gamma / (alpha + 3.0 * beta * omega * omega)))
