"""Virtual trainer (VT): an HKB oscillator driven by the optimal control of paper Eq. 4.

At every 0.03 s step each VT solves, on the horizon ``[0, T]`` with ``T = 0.03`` s,

.. math::

    \\min_u J = \\frac{\\theta_p}{2}(x(T) - r_p)^2
        + \\int_0^T \\frac{\\theta_s}{2}(v - v_\\sigma)^2 + \\frac{\\theta_v}{2}(v - r_v)^2
        + \\frac{\\eta}{2} u^2 \\, dt

subject to the HKB dynamics of Eq. 3, and moves to the optimal state at ``T``.
Pontryagin's principle turns this into a two-point boundary value problem (BVP) in the
state ``(x, v)`` and costate ``(l1, l2)`` with ``u = -l2 / eta`` (docs/original.md):

.. math::

    x' &= v \\\\
    v' &= -(\\alpha x^2 + \\beta v^2 - \\gamma) v - \\omega^2 x - l_2 / \\eta \\\\
    l_1' &= l_2 (2 \\alpha x v + \\omega^2) \\\\
    l_2' &= l_2 (\\alpha x^2 + 3 \\beta v^2 - \\gamma) - l_1
            - \\theta_s (v - v_\\sigma) - \\theta_v (v - r_v)

with ``x(0), v(0)`` given, ``l1(T) = theta_p (x(T) - r_p)`` and ``l2(T) = 0``.

How it is solved
----------------
Single shooting on the two unknown initial costates ``(l1(0), l2(0))``, agents in blocks
of 64 solved together by vectorised kernels (:func:`_solve_block`):

1. The starting costates solve the linear-quadratic problem that keeps the HKB
   acceleration at its initial value (:func:`_initial_costates`, closed form).
2. Newton iterations on the terminal conditions, integrating the four equations and their
   4x2 sensitivities (variational equations) with ``COARSE_SUBSTEPS`` RK4 steps, until the
   predicted change of ``(x(T), v(T))`` is below that coarse integration's error.
3. Chord iterations (the last coarse Jacobian kept) on shots of the state and costates
   alone with ``n_substeps`` RK4 steps, until the predicted change is below 1e-8 in
   position and 1e-7 in velocity (times ``1 + |value|``) while each step is less than half
   the one before; the last step is applied linearly, so the remaining error is at most
   about that step, far below the integration error (1e-7 / 3e-6).

A lane that has converged is frozen while the others of its block iterate, so an agent's
result does not depend on which agents it is solved with. An agent whose chord iteration
does not converge is solved again by a damped Newton iteration with fine sensitivities
(:func:`_solve_one`: backtracking on a residual merit in velocity units), globally
convergent where a full step would overshoot (strong leader-role cases in which ``v``
changes by more than 2 in one step and the cubic damping ``beta v^3`` dominates). A case
that does not converge is never returned silently: it raises
:class:`~cyberplayer.core.errors.SolverError` (or yields NaN on request). The horizon is short
(``sqrt(theta / eta) T`` is about 1.3), so single shooting is well conditioned.

The kernels are compiled with Numba, because the per-operation overhead of NumPy on small
arrays would dominate: a single group of four agents is the live-play case and must take
far less than the 30 ms tick. They use ``error_model="numpy"`` (no zero-division branch),
which lets LLVM vectorise the loops over a block's lanes; each lane still does exactly
the scalar IEEE arithmetic (no fast-math), so results are bit-identical to solving it
alone.

The original solved the same BVP with MATLAB's collocation solver at relative tolerance
0.1; :func:`optimal_control_step_collocation` reproduces that setting with
:func:`scipy.integrate.solve_bvp` for comparison (slow; used by tests and benchmarks).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import SolverError
from cyberplayer.game.hkb import acceleration, hkb_acceleration

FloatArray = NDArray[np.float64]

#: RK4 sub-steps per 0.03 s horizon, chosen by measurement against solve_bvp at tol 1e-8
#: over the realistic range (|x| <= 0.5, |v| <= 2, all role sets): 8 sub-steps leave
#: errors up to 5e-6 in position and 1.6e-4 in velocity (over the 1e-6 / 2e-5 targets),
#: 12 about 6e-7 / 9e-6 (too close to them), 16 about 3e-7 / 8e-6, 20 about 1.2e-7 /
#: 3e-6 (the default: 8x inside the targets), 24 about 6e-8 / 1.5e-6.
DEFAULT_SUBSTEPS = 20
#: RK4 sub-steps of the coarse Newton phase, whose only job is a starting point and a
#: Jacobian for the fine phase (2: the fastest overall of 2, 3 and 4 with the vectorised
#: kernels, measured; the fine phase alone sets the accuracy).
COARSE_SUBSTEPS = 2
_MAX_COARSE = 8
_MAX_CHORD = 6
#: Agents solved together (lanes of the vectorised kernels; fits in the L1 cache).
_BLOCK = 64
_MAX_NEWTON = 40
_MAX_HALVINGS = 40

# Status codes of the kernel.
_OK = 0
_NOT_CONVERGED = 1
_NON_FINITE = 2


@dataclass(frozen=True)
class VTParams:
    """Parameters of virtual trainers (paper Eqs. 3-4, docs/original.md).

    One object carries a VT's parameters from the presets and the command line to the
    solver kernel, whose parameter rows :func:`param_rows` builds (row ``ROW_<FIELD>``
    for each field). Each field is a number (one VT) or an array (one value per VT,
    :meth:`stack`).

    Attributes
    ----------
    omega : float
        HKB natural frequency, rad/s.
    theta_p : float
        Weight of the terminal position error against the neighbours' predicted mean.
    theta_s : float
        Weight of the velocity error against the motor signature ``v_sigma``.
    theta_v : float
        Weight of the velocity error against the neighbours' mean velocity.
    eta : float
        Weight of the control effort (1e-4 in the paper).
    alpha, beta, gamma : float
        HKB damping coefficients (1, 2, -1 for every agent in the original).
    """

    omega: Any
    theta_p: Any
    theta_s: Any
    theta_v: Any = 0.05
    eta: Any = 1e-4
    alpha: Any = 1.0
    beta: Any = 2.0
    gamma: Any = -1.0

    def __post_init__(self) -> None:
        for name in ("theta_p", "theta_s", "theta_v"):
            if not np.all(np.asarray(getattr(self, name)) >= 0):
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")
        if not np.all(np.asarray(self.eta) > 0):
            raise ValueError(f"eta must be positive, got {self.eta}")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Field names, in the dataclass's order."""
        return _FIELD_NAMES

    @classmethod
    def stack(cls, params: Sequence[VTParams]) -> VTParams:
        """One object of arrays, shape ``(len(params),)``, from per-VT parameters."""
        return cls(
            **{n: np.array([getattr(p, n) for p in params], dtype=float) for n in cls.names()}
        )

    def arrays(self) -> tuple[FloatArray, ...]:
        """Every field as a float64 array, in the dataclass's order (computed once: the
        object is frozen, and a VT step of a small group is dominated by such costs)."""
        cached: tuple[FloatArray, ...] | None = self.__dict__.get("_arrays")
        if cached is None:
            cached = tuple(np.asarray(getattr(self, n), dtype=np.float64) for n in _FIELD_NAMES)
            object.__setattr__(self, "_arrays", cached)
        return cached

    def take(self, rows: Any) -> VTParams:
        """The parameters of some VTs of a stacked object (``rows`` indexes every field).

        Not validated again: a part of values checked at construction is valid."""
        out = object.__new__(VTParams)
        for n, a in zip(_FIELD_NAMES, self.arrays(), strict=True):
            object.__setattr__(out, n, a[rows])
        return out

    def kernel_rows(self, rows: NDArray[np.intp], shape: tuple[int, int]) -> FloatArray:
        """:func:`param_rows` of the agents ``(b, rows[r])`` of a ``shape = (B, n)`` batch,
        agent ``b * len(rows) + r``: every field broadcast to ``shape``, its columns
        ``rows`` taken; shape ``(8, B * len(rows))``.

        Computed once per ``(rows, shape)`` and kept (at most :data:`_KERNEL_ROWS_KEPT`):
        the object is frozen, and the group engine's step asks for the same rows every
        sample. The returned array is shared: never write to it.
        """
        kept: dict[tuple[bytes, tuple[int, int]], FloatArray] = self.__dict__.setdefault(
            "_kernel_rows", {}
        )
        key = (np.asarray(rows, dtype=np.intp).tobytes(), shape)
        out = kept.get(key)
        if out is None:
            out = np.empty((N_PARAM_ROWS, shape[0] * len(rows)))
            for name, a in zip(_FIELD_NAMES, self.arrays(), strict=True):
                out[PARAM_ROWS[name]] = np.broadcast_to(a, shape)[:, rows].reshape(-1)
            if len(kept) >= _KERNEL_ROWS_KEPT:
                kept.clear()
            kept[key] = out
        return out

    def append(self, row: int) -> VTParams:
        """A stacked object with VT ``row`` repeated at the end (a detached copy of it)."""
        return replace(
            self,
            **{n: np.append(a, a[row]) for n, a in zip(self.names(), self.arrays(), strict=True)},
        )

    def as_dict(self) -> dict[str, Any]:
        """The fields by name (JSON-ready for one VT)."""
        return asdict(self)


_FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in fields(VTParams))
#: Parameter rows :meth:`VTParams.kernel_rows` keeps per object (a live room asks for one
#: set per combination of disconnected seats).
_KERNEL_ROWS_KEPT = 32

# The solver kernel's parameter rows: one row per VTParams field, one column per agent
# (:func:`param_rows` builds them). The kernel reads row ``ROW_<FIELD>`` for a field,
# never a bare number; ``tests/test_optimal_control.py`` checks that the rows and the
# dataclass's fields agree.
ROW_OMEGA = 0
ROW_THETA_P = 1
ROW_THETA_S = 2
ROW_THETA_V = 3
ROW_ETA = 4
ROW_ALPHA = 5
ROW_BETA = 6
ROW_GAMMA = 7
#: The row of each VTParams field in :func:`param_rows`.
PARAM_ROWS: dict[str, int] = {
    "omega": ROW_OMEGA,
    "theta_p": ROW_THETA_P,
    "theta_s": ROW_THETA_S,
    "theta_v": ROW_THETA_V,
    "eta": ROW_ETA,
    "alpha": ROW_ALPHA,
    "beta": ROW_BETA,
    "gamma": ROW_GAMMA,
}
#: Number of parameter rows.
N_PARAM_ROWS = len(PARAM_ROWS)


def param_rows(
    params: VTParams, shape: tuple[int, ...] = (), out: FloatArray | None = None
) -> FloatArray:
    """The solver kernel's parameters: row ``PARAM_ROWS[name]`` holds field ``name`` of
    ``params`` broadcast to ``shape`` (the agents), flattened; shape ``(8, prod(shape))``.

    ``out``, when given, is filled instead (C-contiguous rows, as the kernel wants).

    Examples
    --------
    >>> rows = param_rows(VTParams(omega=[1.0, 2.0], theta_p=0.5, theta_s=0.1), (2,))
    >>> rows[ROW_OMEGA].tolist(), rows[ROW_THETA_P].tolist(), rows.shape
    ([1.0, 2.0], [0.5, 0.5], (8, 2))
    """
    if out is None:
        out = np.empty((N_PARAM_ROWS, math.prod(shape)))
    for name, a in zip(_FIELD_NAMES, params.arrays(), strict=True):
        out[PARAM_ROWS[name]].reshape(shape)[...] = a
    return out


#: Role presets of docs/original.md (leader and follower ignore the neighbours' velocity).
#: The joint-improviser role uses each VT's own parameters (see ``cyberplayer.game.presets``).
LEADER = {"theta_p": 0.2, "theta_s": 0.8, "theta_v": 0.0, "omega": 0.8}
FOLLOWER = {"theta_p": 0.8, "theta_s": 0.2, "theta_v": 0.0, "omega": 0.1}


# error_model="numpy": no zero-division branch (eta > 0 is checked by VTParams), which is
# what lets LLVM vectorise the block kernels below across agents (measured: 3.5x).
@numba.njit(cache=True, error_model="numpy")
def _rhs(x, v, l1, l2, omega, alpha, beta, gamma, eta, ths, thv, vs, rv):
    # State (Eq. 3 with u = -l2 / eta) and costate equations of the Pontryagin system.
    fx = v
    fv = hkb_acceleration(x, v, -l2 / eta, omega, alpha, beta, gamma)
    fl1 = l2 * (2.0 * alpha * x * v + omega * omega)
    fl2 = l2 * (alpha * x * x + 3.0 * beta * v * v - gamma) - l1 - ths * (v - vs) - thv * (v - rv)
    return fx, fv, fl1, fl2


@numba.njit(cache=True, error_model="numpy")
def _jvp(x, v, l2, dx, dv, dl1, dl2, omega, alpha, beta, gamma, eta, ths, thv):
    # Jacobian of _rhs with respect to (x, v, l1, l2), applied to a tangent vector.
    w2 = omega * omega
    d22 = alpha * x * x + 3.0 * beta * v * v - gamma
    gx = dv
    gv = (-2.0 * alpha * x * v - w2) * dx - d22 * dv - dl2 / eta
    gl1 = 2.0 * alpha * l2 * (v * dx + x * dv) + (2.0 * alpha * x * v + w2) * dl2
    gl2 = 2.0 * alpha * x * l2 * dx + (6.0 * beta * v * l2 - ths - thv) * dv - dl1 + d22 * dl2
    return gx, gv, gl1, gl2


@numba.njit(cache=True, inline="always")
def _shift(y, k, s):
    # y + s k for 4-vectors held as tuples (one RK4 stage's argument).
    return y[0] + s * k[0], y[1] + s * k[1], y[2] + s * k[2], y[3] + s * k[3]


@numba.njit(cache=True, inline="always")
def _combine(y, k1, k2, k3, k4, c):
    # The RK4 update y + c (k1 + 2 k2 + 2 k3 + k4) of a 4-vector.
    return (
        y[0] + c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        y[1] + c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        y[2] + c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        y[3] + c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
    )


@numba.njit(cache=True, inline="always")
def _derivatives(y, a, b, args, vs, rv):
    # State-costate derivative at y and the two sensitivity columns' derivatives.
    k = _rhs(y[0], y[1], y[2], y[3], *args, vs, rv)  # type: ignore[call-arg]
    ka = _jvp(y[0], y[1], y[3], a[0], a[1], a[2], a[3], *args)
    kb = _jvp(y[0], y[1], y[3], b[0], b[1], b[2], b[3], *args)
    return k, ka, kb


@numba.njit(cache=True, inline="always")
def _rk4_sensitivities(y, a, b, args, vs, rv, h, half, c):
    # One RK4 step of the state-costate 4-vector y and its two sensitivity columns a, b.
    k1, ka1, kb1 = _derivatives(y, a, b, args, vs, rv)
    k2, ka2, kb2 = _derivatives(
        _shift(y, k1, half), _shift(a, ka1, half), _shift(b, kb1, half), args, vs, rv
    )
    k3, ka3, kb3 = _derivatives(
        _shift(y, k2, half), _shift(a, ka2, half), _shift(b, kb2, half), args, vs, rv
    )
    k4, ka4, kb4 = _derivatives(
        _shift(y, k3, h), _shift(a, ka3, h), _shift(b, kb3, h), args, vs, rv
    )
    return (
        _combine(y, k1, k2, k3, k4, c),
        _combine(a, ka1, ka2, ka3, ka4, c),
        _combine(b, kb1, kb2, kb3, kb4, c),
    )


@numba.njit(cache=True, inline="always")
def _rk4_state(y, args, h, half, c):
    # One RK4 step of the state-costate 4-vector y alone (args end with vs, rv).
    k1 = _rhs(y[0], y[1], y[2], y[3], *args)
    z = _shift(y, k1, half)
    k2 = _rhs(z[0], z[1], z[2], z[3], *args)
    z = _shift(y, k2, half)
    k3 = _rhs(z[0], z[1], z[2], z[3], *args)
    z = _shift(y, k3, h)
    k4 = _rhs(z[0], z[1], z[2], z[3], *args)
    return _combine(y, k1, k2, k3, k4, c)


@numba.njit(cache=True, error_model="numpy")
def _shoot(x0, v0, p, q, omega, alpha, beta, gamma, eta, ths, thv, vs, rv, horizon, nsub):
    """Integrate state, costate and sensitivities to (l1(0), l2(0)) = (p, q) over [0, T].

    Returns the terminal state (x, v, l1, l2) and the 4x2 sensitivity matrix as 12 floats.
    """
    h = horizon / nsub
    half = 0.5 * h
    c = h / 6.0
    y = (x0, v0, p, q)
    # Sensitivity columns: a = d/dp, b = d/dq.
    a = (0.0, 0.0, 1.0, 0.0)
    b = (0.0, 0.0, 0.0, 1.0)
    args = (omega, alpha, beta, gamma, eta, ths, thv)
    for _ in range(nsub):
        y, a, b = _rk4_sensitivities(y, a, b, args, vs, rv, h, half, c)
    return y[0], y[1], y[2], y[3], a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]


@numba.njit(cache=True)
def _initial_costates(x0, v0, rp, rv, vs, omega, thp, ths, thv, eta, alpha, beta, gamma, T):
    """Costates ``(l1(0), l2(0))`` of the linear-quadratic problem that keeps the HKB
    acceleration at its initial value ``a0`` (``v' = a0 + u``, ``l1`` constant).

    With ``theta = theta_s + theta_v``, ``k = sqrt(theta / eta)`` and ``e = v - v_ref`` the
    optimal ``e`` obeys ``e'' = k^2 (e + l1 / theta)`` with ``e'(T) = a0`` (``l2(T) = 0``);
    integrating ``x`` and imposing ``l1 = theta_p (x(T) - r_p)`` gives ``l1`` in closed
    form. Series replace the hyperbolic functions when ``k T`` is small (``theta -> 0``).
    """
    th = ths + thv
    a0 = hkb_acceleration(x0, v0, 0.0, omega, alpha, beta, gamma)
    y2 = th * T * T / eta
    if y2 < 1e-8:
        g = T * (1.0 - y2 / 3.0)  # tanh(kT) / k
        t_minus_g = T**3 / (3.0 * eta) * (1.0 - 0.4 * y2)  # (T - g) / theta
        sech1 = 0.5 * y2  # 1 - sech(kT)
        s = T * T * (0.5 - 5.0 * y2 / 24.0)  # (1 - sech(kT)) / k^2
    else:
        y = np.sqrt(y2)
        g = np.tanh(y) * T / y
        t_minus_g = (T - g) / th
        sech1 = 1.0 - 1.0 / np.cosh(y)
        s = T * T * sech1 / y2
    x_free = x0 + v0 * g + (ths * vs + thv * rv) * t_minus_g + a0 * s
    l1 = thp * (x_free - rp) / (1.0 + thp * t_minus_g)
    return l1, g * (ths * (v0 - vs) + thv * (v0 - rv) + l1) + eta * a0 * sech1


@numba.njit(cache=True, inline="always")
def _newton(s, thp, rp):
    """Newton step ``(dp, dq)`` on the terminal conditions from a shot ``s`` (:func:`_shoot`
    layout) and the change it predicts in ``(x(T), v(T))``."""
    r1 = s[2] - thp * (s[0] - rp)
    r2 = s[3]
    j11 = s[6] - thp * s[4]
    j12 = s[10] - thp * s[8]
    j21 = s[7]
    j22 = s[11]
    det = j11 * j22 - j12 * j21  # a zero gives inf or NaN: the caller's checks fail
    dp = (-r1 * j22 + r2 * j12) / det
    dq = (-j11 * r2 + j21 * r1) / det
    return dp, dq, s[4] * dp + s[8] * dq, s[5] * dp + s[9] * dq


@numba.njit(cache=True, error_model="numpy")
def _block_shots(lanes, prm, vs, rv, horizon, nsub, sens, S):
    """Shoot every lane of a block at once: ``S[0:4]`` holds ``(x0, v0, l1(0), l2(0))`` on
    entry and the terminal values on return; with ``sens`` also ``S[4:12]``, the two
    sensitivity columns. The loop over lanes is innermost and free of branches, so LLVM
    vectorises it (each lane's arithmetic is still exactly the scalar IEEE arithmetic)."""
    h = horizon / nsub
    half = 0.5 * h
    c = h / 6.0
    if sens:
        for r in range(4, 12):
            S[r, :lanes] = 0.0
        S[6, :lanes] = 1.0
        S[11, :lanes] = 1.0
        for _ in range(nsub):
            for j in range(lanes):
                y = (S[0, j], S[1, j], S[2, j], S[3, j])
                a = (S[4, j], S[5, j], S[6, j], S[7, j])
                b = (S[8, j], S[9, j], S[10, j], S[11, j])
                args = (
                    prm[ROW_OMEGA, j],
                    prm[ROW_ALPHA, j],
                    prm[ROW_BETA, j],
                    prm[ROW_GAMMA, j],
                    prm[ROW_ETA, j],
                    prm[ROW_THETA_S, j],
                    prm[ROW_THETA_V, j],
                )
                y, a, b = _rk4_sensitivities(y, a, b, args, vs[j], rv[j], h, half, c)
                S[0, j], S[1, j], S[2, j], S[3, j] = y
                S[4, j], S[5, j], S[6, j], S[7, j] = a
                S[8, j], S[9, j], S[10, j], S[11, j] = b
    else:
        for _ in range(nsub):
            for j in range(lanes):
                y = (S[0, j], S[1, j], S[2, j], S[3, j])
                state_args = (
                    prm[ROW_OMEGA, j],
                    prm[ROW_ALPHA, j],
                    prm[ROW_BETA, j],
                    prm[ROW_GAMMA, j],
                    prm[ROW_ETA, j],
                    prm[ROW_THETA_S, j],
                    prm[ROW_THETA_V, j],
                    vs[j],
                    rv[j],
                )
                S[0, j], S[1, j], S[2, j], S[3, j] = _rk4_state(y, state_args, h, half, c)


@numba.njit(cache=True, error_model="numpy")
def _solve_block(lanes, x0, v0, rp, rv, vs, prm, horizon, nsub, out, S, J, st):
    """Coarse-to-fine shooting for a block of agents (``prm``: their param_rows; the
    module docstring gives the method). The lanes shoot together; a lane that has
    converged is frozen (its shots repeat at the same costates), so its result does not
    depend on the other lanes. ``out[5]`` is _OK where the chord converged; the others
    are solved again by the damped Newton of :func:`_solve_one`. ``out[4]`` counts shots.
    """
    thp = prm[ROW_THETA_P]
    for j in range(lanes):
        st[0, j], st[1, j] = _initial_costates(
            x0[j],
            v0[j],
            rp[j],
            rv[j],
            vs[j],
            prm[ROW_OMEGA, j],
            thp[j],
            prm[ROW_THETA_S, j],
            prm[ROW_THETA_V, j],
            prm[ROW_ETA, j],
            prm[ROW_ALPHA, j],
            prm[ROW_BETA, j],
            prm[ROW_GAMMA, j],
            horizon,
        )
        st[2, j] = 1.0  # still iterating (coarse phase)
        st[3, j] = np.inf  # size of the previous chord step
        out[4, j] = 0.0
        out[5, j] = _NOT_CONVERGED
    for fine in (False, True):
        for _ in range(_MAX_CHORD if fine else _MAX_COARSE):
            S[0, :lanes] = x0[:lanes]
            S[1, :lanes] = v0[:lanes]
            S[2, :lanes] = st[0, :lanes]
            S[3, :lanes] = st[1, :lanes]
            _block_shots(
                lanes, prm, vs, rv, horizon, nsub if fine else COARSE_SUBSTEPS, not fine, S
            )
            busy = 0.0
            for j in range(lanes):
                if not fine and st[2, j]:  # the Jacobian of the lane's last coarse shot
                    J[0, j], J[1, j], J[2, j], J[3, j] = S[4, j], S[5, j], S[6, j], S[7, j]
                    J[4, j], J[5, j], J[6, j], J[7, j] = S[8, j], S[9, j], S[10, j], S[11, j]
                dp, dq, dx, dv = _newton(
                    (
                        S[0, j],
                        S[1, j],
                        S[2, j],
                        S[3, j],
                        J[0, j],
                        J[1, j],
                        J[2, j],
                        J[3, j],
                        J[4, j],
                        J[5, j],
                        J[6, j],
                        J[7, j],
                    ),
                    thp[j],
                    rp[j],
                )
                go = st[2, j]
                size = abs(dx) + abs(dv)
                if fine:
                    done = abs(dx) <= 1e-8 * (1.0 + abs(S[0, j])) and abs(dv) <= 1e-7 * (
                        1.0 + abs(S[1, j])
                    )
                    ok = done and size < 0.5 * st[3, j]
                    if go and (done or not size < 0.5 * st[3, j]):  # converged or stuck
                        out[0, j] = S[0, j] + dx
                        out[1, j] = S[1, j] + dv
                        out[2, j] = st[0, j] + dp
                        out[3, j] = st[1, j] + dq
                        out[5, j] = _OK if ok else _NOT_CONVERGED
                        st[2, j] = 0.0
                    st[3, j] = size if go else st[3, j]
                else:
                    done = abs(dx) <= 1e-4 and abs(dv) <= 1e-3  # about the coarse error
                    st[2, j] = 0.0 if go and done else st[2, j]
                st[0, j] += dp if go else 0.0
                st[1, j] += dq if go else 0.0
                out[4, j] += go
                busy += st[2, j]
            if busy == 0.0:
                break
        st[2, :lanes] = 1.0  # every lane enters the chord phase (a coarse failure shows there)


@numba.njit(cache=True)
def _solve_one(x0, v0, rp, rv, vs, omega, thp, ths, thv, eta, alpha, beta, gamma, horizon, nsub):
    """Damped-Newton shooting for one agent. Returns (x(T), v(T), l1(0), l2(0), iters, status)."""
    # Residual weights turn both terminal conditions into velocity units: an error e1 in
    # l1 moves v(T) by about e1 T^2 / (2 eta), an error e2 in l2 by about e2 T / eta.
    w1 = horizon * horizon / (2.0 * eta)
    w2 = horizon / eta
    # Initial guess from the linear-quadratic problem with the HKB terms dropped
    # (v' = u, l1 held constant): e = v - v_ref then obeys e'' = k^2 (e + l1 / theta)
    # with k = sqrt(theta / eta) and l2(T) = 0, so l2(0) = g (l1 + theta e(0)) with
    # g = tanh(k T) / k (-> T as theta -> 0). l1 from the ballistic terminal position.
    p = thp * (x0 + v0 * horizon - rp)
    k = np.sqrt((ths + thv) / eta)
    g = np.tanh(k * horizon) / k if k * horizon > 1e-8 else horizon
    q = g * (p + ths * (v0 - vs) + thv * (v0 - rv))
    args = (omega, alpha, beta, gamma, eta, ths, thv, vs, rv, horizon, nsub)
    s = _shoot(x0, v0, p, q, *args)
    r1 = s[2] - thp * (s[0] - rp)
    r2 = s[3]
    merit = (w1 * r1) ** 2 + (w2 * r2) ** 2
    if not np.isfinite(merit):
        # A guess this far off means extreme inputs; restart from the unforced solution.
        p, q = 0.0, 0.0
        s = _shoot(x0, v0, p, q, *args)
        r1 = s[2] - thp * (s[0] - rp)
        r2 = s[3]
        merit = (w1 * r1) ** 2 + (w2 * r2) ** 2
        if not np.isfinite(merit):
            return np.nan, np.nan, p, q, 0, _NON_FINITE
    for it in range(1, _MAX_NEWTON + 1):
        # Newton step on J [dp, dq] = -[r1, r2] with J from the sensitivities.
        j11 = s[6] - thp * s[4]
        j12 = s[10] - thp * s[8]
        j21 = s[7]
        j22 = s[11]
        det = j11 * j22 - j12 * j21
        if det == 0.0 or not np.isfinite(det):
            return s[0], s[1], p, q, it, _NOT_CONVERGED
        dp = (-r1 * j22 + r2 * j12) / det
        dq = (-j11 * r2 + j21 * r1) / det
        # Predicted change of the terminal state: the convergence test is on the answer.
        dxT = s[4] * dp + s[8] * dq
        dvT = s[5] * dp + s[9] * dq
        if abs(dxT) <= 1e-13 + 1e-12 * abs(s[0]) and abs(dvT) <= 1e-11 + 1e-11 * abs(s[1]):
            # Quadratic convergence: the remaining error is of the order of this step
            # squared, far below rounding of the integration; apply it linearly.
            return s[0] + dxT, s[1] + dvT, p + dp, q + dq, it, _OK
        step = 1.0
        accepted = False
        for _ in range(_MAX_HALVINGS):
            pn = p + step * dp
            qn = q + step * dq
            sn = _shoot(x0, v0, pn, qn, *args)
            r1n = sn[2] - thp * (sn[0] - rp)
            r2n = sn[3]
            mn = (w1 * r1n) ** 2 + (w2 * r2n) ** 2
            if np.isfinite(mn) and mn <= (1.0 - 1e-4 * step) * merit:
                accepted = True
                break
            step *= 0.5
        if not accepted:
            return s[0], s[1], p, q, it, _NOT_CONVERGED
        p, q, s, r1, r2, merit = pn, qn, sn, r1n, r2n, mn
    return s[0], s[1], p, q, _MAX_NEWTON, _NOT_CONVERGED


@numba.njit(cache=True, error_model="numpy")
def _solve_many(x0, v0, rp, rv, vs, prm, horizon, nsub, out):
    # prm: the parameter rows of every agent (param_rows). Each block of agents
    # is copied into contiguous scratch arrays, the layout the vectorised kernels want.
    n = x0.shape[0]
    S = np.empty((12, _BLOCK))
    J = np.empty((8, _BLOCK))
    st = np.empty((4, _BLOCK))
    inputs = np.empty((5, _BLOCK))
    block_prm = np.empty((N_PARAM_ROWS, _BLOCK))
    block_out = np.empty((6, _BLOCK))
    for start in range(0, n, _BLOCK):
        lanes = min(n, start + _BLOCK) - start
        for k, a in enumerate((x0, v0, rp, rv, vs)):
            inputs[k, :lanes] = a[start : start + lanes]
        block_prm[:, :lanes] = prm[:, start : start + lanes]
        _solve_block(
            lanes,
            inputs[0],
            inputs[1],
            inputs[2],
            inputs[3],
            inputs[4],
            block_prm,
            horizon,
            nsub,
            block_out,
            S,
            J,
            st,
        )
        out[:, start : start + lanes] = block_out[:, :lanes]
    for i in range(n):
        if out[5, i] != _OK:  # the robust path: damped Newton with fine sensitivities
            r = _solve_one(
                x0[i],
                v0[i],
                rp[i],
                rv[i],
                vs[i],
                prm[ROW_OMEGA, i],
                prm[ROW_THETA_P, i],
                prm[ROW_THETA_S, i],
                prm[ROW_THETA_V, i],
                prm[ROW_ETA, i],
                prm[ROW_ALPHA, i],
                prm[ROW_BETA, i],
                prm[ROW_GAMMA, i],
                horizon,
                nsub,
            )
            out[0, i], out[1, i], out[2, i], out[3, i] = r[0], r[1], r[2], r[3]
            out[4, i] += r[4]
            out[5, i] = r[5]


@dataclass(frozen=True)
class StepInfo:
    """Diagnostics of one call to :func:`optimal_control_solve`.

    Attributes
    ----------
    l1_0, l2_0 : ndarray
        Optimal initial costates; ``u(0) = -l2_0 / eta``.
    iterations : ndarray of int
        Shots (integrations over the horizon) used per agent: the coarse Newton and chord
        iterations, plus the damped Newton's where an agent needed it.
    converged : ndarray of bool
        False where the agent's BVP was not solved to tolerance.
    """

    l1_0: FloatArray
    l2_0: FloatArray
    iterations: NDArray[np.int64]
    converged: NDArray[np.bool_]


def optimal_control_step(
    x: ArrayLike,
    v: ArrayLike,
    r_p: ArrayLike,
    r_v: ArrayLike,
    v_sigma: ArrayLike,
    params: VTParams | None = None,
    *,
    dt: float = DT,
    n_substeps: int = DEFAULT_SUBSTEPS,
    on_failure: Literal["raise", "nan"] = "raise",
    **param_fields: Any,
) -> tuple[FloatArray, FloatArray]:
    """Advance virtual trainers by one optimal-control step of paper Eq. 4.

    Parameters
    ----------
    x, v : array_like
        Current position (track units) and velocity (units/s) of each agent.
    r_p : array_like
        Position reference at the end of the horizon; the group engine passes the
        neighbours' mean position plus mean velocity times ``dt`` (docs/original.md,
        "Virtual trainer: optimal control (paper Eq. 4)").
    r_v : array_like
        Velocity reference: the neighbours' mean velocity, units/s.
    v_sigma : array_like
        The agent's motor-signature velocity at this step, units/s.
    params : VTParams, optional
        Trainer parameters (numbers, or arrays that broadcast against ``x``). Instead,
        the fields may be given as keywords (``omega=0.75, theta_p=0.8, theta_s=0.15``).
    dt : float
        Horizon and step length, seconds (0.03 in the paper).
    n_substeps : int
        RK4 sub-steps of the shooting integration.
    on_failure : {"raise", "nan"}
        A BVP that is not solved to tolerance raises :class:`SolverError` naming the
        failing inputs, or (``"nan"``) returns NaN for those agents.

    Returns
    -------
    x_next, v_next : ndarray
        State at ``t + dt``, broadcast shape of the inputs, *before* clipping to the track.

    Notes
    -----
    Every argument may be a scalar or an array; all broadcast to one shape (one element
    per agent, any number of agents and trials at once). :func:`optimal_control_solve`
    also returns the costates and iteration counts.

    Examples
    --------
    A follower at rest whose neighbours sit at 0.2 is pulled towards them:

    >>> x1, v1 = optimal_control_step(0.0, 0.0, 0.2, 0.0, 0.0,
    ...                               omega=0.1, theta_p=0.8, theta_s=0.2, theta_v=0.0)
    >>> bool(0.0 < float(x1) < 0.2 and float(v1) > 0.0)
    True
    """
    x_next, v_next, _ = optimal_control_solve(
        x,
        v,
        r_p,
        r_v,
        v_sigma,
        params,
        dt=dt,
        n_substeps=n_substeps,
        on_failure=on_failure,
        **param_fields,
    )
    return x_next, v_next


def optimal_control_solve(
    x: ArrayLike,
    v: ArrayLike,
    r_p: ArrayLike,
    r_v: ArrayLike,
    v_sigma: ArrayLike,
    params: VTParams | None = None,
    *,
    dt: float = DT,
    n_substeps: int = DEFAULT_SUBSTEPS,
    on_failure: Literal["raise", "nan"] = "raise",
    **param_fields: Any,
) -> tuple[FloatArray, FloatArray, StepInfo]:
    """:func:`optimal_control_step` that also returns a :class:`StepInfo`."""
    if params is None:
        params = VTParams(**param_fields)
    elif param_fields:
        raise TypeError("give the VT parameters either as a VTParams or as keywords, not both")
    if n_substeps < 1:
        raise ValueError(f"n_substeps must be at least 1, got {n_substeps}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    inputs = [np.asarray(a, dtype=np.float64) for a in (x, v, r_p, r_v, v_sigma)]
    shape = np.broadcast_shapes(*(a.shape for a in inputs), *(a.shape for a in params.arrays()))
    # One contiguous (5 + 8, agents) block, filled by broadcasting (Numba wants contiguous,
    # writable rows; one allocation is also the cheapest for a group of four): the state
    # inputs, then the parameter rows.
    flat = np.empty((len(inputs) + N_PARAM_ROWS, math.prod(shape)))
    for row, a in zip(flat[: len(inputs)], inputs, strict=True):
        row.reshape(shape)[...] = a
    param_rows(params, shape, out=flat[len(inputs) :])
    out = np.empty((6, flat.shape[1]))
    _solve_many(
        flat[0], flat[1], flat[2], flat[3], flat[4], flat[5:], float(dt), int(n_substeps), out
    )
    x_next = out[0].reshape(shape)
    v_next = out[1].reshape(shape)
    converged = (out[5] == _OK).reshape(shape)
    if not converged.all():
        if on_failure == "raise":
            bad = np.flatnonzero(~converged.reshape(-1))
            i = int(bad[0])
            rows = {n: k for k, n in enumerate(("x", "v", "r_p", "r_v", "v_sigma"))}
            rows.update({n: len(inputs) + PARAM_ROWS[n] for n in VTParams.names()[:4]})
            case = ", ".join(f"{n}={flat[k][i]:.6g}" for n, k in rows.items())
            raise SolverError(
                f"optimal-control BVP not solved for {bad.size} of {converged.size} agents "
                f"(first: {case})"
            )
        x_next = np.where(converged, x_next, np.nan)
        v_next = np.where(converged, v_next, np.nan)
    info = StepInfo(
        l1_0=out[2].reshape(shape),
        l2_0=out[3].reshape(shape),
        iterations=out[4].astype(np.int64).reshape(shape),
        converged=converged,
    )
    return x_next, v_next, info


def optimal_control_step_collocation(
    x: float,
    v: float,
    r_p: float,
    r_v: float,
    v_sigma: float,
    params: VTParams | None = None,
    *,
    dt: float = DT,
    tol: float = 0.1,
    n_mesh: int = 6,
    max_nodes: int = 100_000,
    **param_fields: float,
) -> tuple[float, float]:
    """Solve the same BVP for one agent with :func:`scipy.integrate.solve_bvp`.

    With the defaults this is the original's setting (docs/original.md): a collocation solver
    on a 6-point initial mesh, initial guess ``[x, v, 1, 0]``, relative tolerance 0.1.
    With ``tol=1e-8`` it is the tight reference the fast solver is tested against.

    Raises
    ------
    SolverError
        If ``solve_bvp`` reports failure.
    """
    from scipy.integrate import solve_bvp

    p = VTParams(**param_fields) if params is None else params
    omega, theta_p, theta_s, theta_v, eta, alpha, beta, gamma = (float(a) for a in p.arrays())
    w2 = omega * omega

    def fun(_t: FloatArray, y: FloatArray) -> FloatArray:
        xs, vs_, l1, l2 = y
        return np.vstack(
            (
                vs_,
                acceleration(xs, vs_, -l2 / eta, omega=omega, alpha=alpha, beta=beta, gamma=gamma),
                l2 * (2 * alpha * xs * vs_ + w2),
                l2 * (alpha * xs**2 + 3 * beta * vs_**2 - gamma)
                - l1
                - theta_s * (vs_ - v_sigma)
                - theta_v * (vs_ - r_v),
            )
        )

    def jac(_t: FloatArray, y: FloatArray) -> FloatArray:
        xs, vs_, _l1, l2 = y
        z = np.zeros_like(xs)
        d22 = alpha * xs**2 + 3 * beta * vs_**2 - gamma
        return np.array(
            [
                [z, z + 1.0, z, z],
                [-2 * alpha * xs * vs_ - w2, -d22, z, z - 1.0 / eta],
                [2 * alpha * vs_ * l2, 2 * alpha * xs * l2, z, 2 * alpha * xs * vs_ + w2],
                [2 * alpha * xs * l2, 6 * beta * vs_ * l2 - theta_s - theta_v, z - 1.0, d22],
            ]
        )

    def bc(ya: FloatArray, yb: FloatArray) -> FloatArray:
        return np.array([ya[0] - x, ya[1] - v, yb[2] - theta_p * (yb[0] - r_p), yb[3]])

    t = np.linspace(0.0, dt, n_mesh)
    y0 = np.zeros((4, n_mesh))
    y0[0], y0[1], y0[2] = x, v, 1.0
    sol = solve_bvp(fun, bc, t, y0, fun_jac=jac, tol=tol, max_nodes=max_nodes)
    if not sol.success:
        raise SolverError(f"solve_bvp failed: {sol.message}")
    return float(sol.y[0, -1]), float(sol.y[1, -1])
