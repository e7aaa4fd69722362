"""The Haken-Kelso-Bunz (HKB) oscillator of paper Eq. 3, written once.

.. math::

    \\ddot x + (\\alpha x^2 + \\beta \\dot x^2 - \\gamma)\\,\\dot x + \\omega^2 x = u

Every player of the mirror game (virtual trainers and the cyber player) moves as an HKB
oscillator. The original uses alpha = 1, beta = 2, gamma = -1 for every agent
(docs/original.md, "HKB dynamics (paper Eq. 3)"), so the damping ``(x^2 + 2 v^2 + 1) v``
is always dissipative and an uncontrolled agent comes to rest; with ``gamma > 0`` the
same equation has a stable limit cycle (Haken et al. 1985).

:func:`hkb_acceleration` is the right-hand side, compiled with Numba; it is the one
place the equation is written. The VT's optimal-control kernel
(:mod:`cyberplayer.game.optimal_control`), the CP's RK4 step (:func:`rk4_clipped`, used by the
group engine :mod:`cyberplayer.game.engine`) and the NumPy function :func:`acceleration` all
call it.

References
----------
Haken, H., Kelso, J. A. S., Bunz, H. (1985). A theoretical model of phase transitions in
human hand movements. Biol. Cybern. 51, 347-356. doi:10.1007/BF00336922
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import DT, X_MAX, X_MIN

FloatArray = NDArray[np.float64]
#: A scalar or an array of parameters, one per agent.
Param = float | FloatArray


@numba.njit(cache=True, inline="always")
def hkb_acceleration(x, v, u, omega, alpha, beta, gamma):
    """Paper Eq. 3 solved for the acceleration (scalars): ``u - (a x^2 + b v^2 - g) v - w^2 x``."""
    return u - (alpha * x * x + beta * v * v - gamma) * v - omega * omega * x


@numba.njit(cache=True, inline="always")
def rk4_scalar(x0, v0, u, omega, alpha, beta, gamma, dt):
    """One classical RK4 step of Eq. 3 with ``u`` held constant (scalars); no clipping."""
    a1 = hkb_acceleration(x0, v0, u, omega, alpha, beta, gamma)
    x2 = x0 + 0.5 * dt * v0
    v2 = v0 + 0.5 * dt * a1
    a2 = hkb_acceleration(x2, v2, u, omega, alpha, beta, gamma)
    x3 = x0 + 0.5 * dt * v2
    v3 = v0 + 0.5 * dt * a2
    a3 = hkb_acceleration(x3, v3, u, omega, alpha, beta, gamma)
    x4 = x0 + dt * v3
    v4 = v0 + dt * a3
    a4 = hkb_acceleration(x4, v4, u, omega, alpha, beta, gamma)
    xn = x0 + dt / 6.0 * (v0 + 2.0 * v2 + 2.0 * v3 + v4)
    vn = v0 + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return xn, vn


@numba.njit(cache=True, inline="always")
def rk4_clipped(x0, v0, u, omega, alpha, beta, gamma, dt, lo, hi):
    """:func:`rk4_scalar`, then the position clipped to ``[lo, hi]`` (``lo >= hi``: no clip).

    The velocity is never changed by the clip.
    """
    xn, vn = rk4_scalar(x0, v0, u, omega, alpha, beta, gamma, dt)
    if lo < hi:
        if xn < lo:
            xn = lo
        elif xn > hi:
            xn = hi
    return xn, vn


@numba.njit(cache=True)
def rk4_kernel(x, v, u, omega, alpha, beta, gamma, dt, lo, hi):
    """:func:`rk4_clipped` in place over 1-D arrays, parameters per element."""
    for b in range(x.shape[0]):
        x[b], v[b] = rk4_clipped(
            x[b], v[b], u[b], omega[b], alpha[b], beta[b], gamma[b], dt, lo, hi
        )


_acceleration_ufunc = numba.vectorize(cache=True)(hkb_acceleration.py_func)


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
        HKB parameters (:class:`cyberplayer.game.optimal_control.VTParams`).

    Returns
    -------
    ndarray
        Acceleration, units/s^2, broadcast shape of the inputs.

    Examples
    --------
    >>> float(acceleration(0.1, 0.0, 0.0, omega=1.0))
    -0.1
    """
    args = (x, v, u, omega, alpha, beta, gamma)
    return np.asarray(_acceleration_ufunc(*(np.asarray(a, dtype=np.float64) for a in args)))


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
    clip: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """One classical Runge-Kutta step of Eq. 3 with the control ``u`` held constant.

    This is how the cyber player moves: one RK4 step of 0.03 s per decision, with the
    target VT's HKB parameters (docs/original.md, "Cyber player (the DQN agent)"). Every
    argument broadcasts against the others. Without ``clip`` the result is *not* clipped
    to the track (see :func:`clip_to_track`).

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
    arrays = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (x, v, u, omega, alpha, beta, gamma))
    )
    shape = arrays[0].shape
    xs, vs, us, w, a, b, g = (np.array(arr, dtype=np.float64).reshape(-1) for arr in arrays)
    lo, hi = (X_MIN, X_MAX) if clip else (1.0, 0.0)
    rk4_kernel(xs, vs, us, w, a, b, g, float(dt), lo, hi)
    return xs.reshape(shape), vs.reshape(shape)


def clip_to_track(x: ArrayLike) -> FloatArray:
    """Clip positions to the track [-0.5, 0.5]; velocities are left unchanged.

    The original clips the position after every step and leaves the velocity as it is
    (docs/original.md, "Time, units, bounds").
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
