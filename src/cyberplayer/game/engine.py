"""One engine for a mixed group: virtual trainers, cyber players and people, one step.

Every consumer of the game, the simulator (:mod:`cyberplayer.game.simulation`), the
reinforcement-learning environments (:mod:`cyberplayer.envs`), validation and live play
(:mod:`cyberplayer.app.live`), moves a group with :func:`step` and builds a cyber player's
observation with :func:`observe`:

:func:`step`
    One synchronous 0.03 s step of ``B`` groups of ``n`` rows: the neighbour means are
    computed once, from the states the players *see*; the rows played by virtual
    trainers take one optimal-control step of paper Eq. 4 towards them (the kernel of
    :func:`cyberplayer.game.optimal_control.optimal_control_step`); the rows played by cyber
    players take one RK4 step of the HKB equation under their chosen accelerations
    (:func:`cyberplayer.game.hkb.rk4_clipped`); every other row (a person) keeps the state the
    caller gave it. Positions are clipped to the track.
:func:`observe`
    A cyber player's observation: its neighbours in ``N`` slots padded with "ghosts"
    (paper section 3, laid out as :mod:`cyberplayer.policy.observation` defines), then, for a
    signature-driven CP, its own signature velocity seen ``lead`` samples ahead
    (:func:`signature_ahead`).

The VT's inputs at each step are (docs/original.md, "Virtual trainer: optimal control
(paper Eq. 4)")::

    r_p     = mean neighbour position + mean neighbour velocity * dt
    r_v     = mean neighbour velocity
    v_sigma = the VT's own signature velocity at this step

with unweighted means over the graph neighbours (:func:`neighbour_means`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import DT, X_MAX, X_MIN
from cyberplayer.core.errors import CyberplayerError, SolverError
from cyberplayer.game.hkb import rk4_clipped
from cyberplayer.game.optimal_control import (
    _OK,
    DEFAULT_SUBSTEPS,
    ROW_ALPHA,
    ROW_BETA,
    ROW_GAMMA,
    ROW_OMEGA,
    VTParams,
    _solve_many,
    optimal_control_step,
    param_rows,
)
from cyberplayer.policy.observation import build_observation

FloatArray = NDArray[np.float64]

#: Paper Eq. 1 with the multi-agent weights: (a, b, eta) for position, velocity, effort.
DEFAULT_REWARD_WEIGHTS: tuple[float, float, float] = (0.7, 0.3, 1e-4)


# --------------------------------------------------------------------- neighbour means


@numba.njit(cache=True)
def _dense_means(W, x, v, mx, mv):
    # Row means over a batch of dense neighbour matrices W (B, n, n), states (B, n); the
    # products summed in player order (the one implementation of the dense means).
    B, n = x.shape
    for b in range(B):
        for i in range(n):
            sx = 0.0
            sv = 0.0
            for j in range(n):
                w = W[b, i, j]
                sx += w * x[b, j]
                sv += w * v[b, j]
            mx[b, i] = sx
            mv[b, i] = sv


def neighbour_means(W: FloatArray, x: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Mean position and velocity of every row's neighbours: ``W x`` and ``W v``.

    Parameters
    ----------
    W : ndarray, shape (..., n, n), or a scipy.sparse matrix, shape (B n, B n)
        Row-normalised neighbour matrix (:func:`cyberplayer.game.graphs.neighbour_mean_matrix`),
        or for large groups the sparse block-diagonal one of every trial
        (:func:`cyberplayer.game.sparse_graphs.neighbour_mean_operator`).
    x, v : ndarray, shape (..., n)
        The states the players see.
    """
    if not isinstance(W, np.ndarray):  # sparse: the states flattened in (trial, row) order
        return (W @ x.reshape(-1)).reshape(x.shape), (W @ v.reshape(-1)).reshape(v.shape)
    x, v = np.asarray(x, dtype=np.float64), np.asarray(v, dtype=np.float64)
    if (  # one group per matrix, as given: no broadcasting to do (a live room's step)
        W.ndim == x.ndim + 1
        and W.shape[:-1] == x.shape == v.shape
        and W.dtype == np.float64
        and W.flags.c_contiguous
        and x.flags.c_contiguous
        and v.flags.c_contiguous
    ):
        n = W.shape[-1]
        mx, mv = np.empty(x.shape), np.empty(x.shape)
        flat = (W.reshape(-1, n, n), x.reshape(-1, n), v.reshape(-1, n))
        _dense_means(*flat, mx.reshape(-1, n), mv.reshape(-1, n))
        return mx, mv
    batch = np.broadcast_shapes(W.shape[:-2], x.shape[:-1], v.shape[:-1])
    n = W.shape[-1]
    Wb = np.broadcast_to(W, (*batch, n, n)).reshape(-1, n, n)
    xb = np.broadcast_to(x, (*batch, n)).reshape(-1, n)
    vb = np.broadcast_to(v, (*batch, n)).reshape(-1, n)
    mx, mv = np.empty(xb.shape), np.empty(xb.shape)
    _dense_means(Wb, xb, vb, mx, mv)
    return mx.reshape(*batch, n), mv.reshape(*batch, n)


def neighbour_mean_series(w: FloatArray, x: FloatArray) -> FloatArray:
    """Mean position of one player's neighbours over whole trials.

    Parameters
    ----------
    w : ndarray, shape (B, n)
        That player's row of the neighbour matrix in each trial.
    x : ndarray, shape (B, n, ...)
        Every player's positions (one sample, or a series on the last axis).

    Returns
    -------
    ndarray, shape (B, ...)
    """
    return np.einsum("bj,bj...->b...", w, x)


# ----------------------------------------------------------------------- the reward


@numba.njit(cache=True, inline="always")
def _reward(x, v, u, y_tp, v_tp, a, b, eta):
    ex = x - y_tp
    ev = v - v_tp
    return -a * ex * ex - b * ev * ev - eta * u * u


_reward_ufunc = numba.vectorize(cache=True)(_reward.py_func)


def tracking_reward(
    x: ArrayLike,
    v: ArrayLike,
    u: ArrayLike,
    y_tp: ArrayLike,
    v_tp: ArrayLike,
    weights: Sequence[float] = DEFAULT_REWARD_WEIGHTS,
) -> FloatArray:
    """Reward of paper Eq. 1: ``-a (x - y_TP)^2 - b (v - v_TP)^2 - eta u^2``.

    Parameters
    ----------
    x, v : array_like
        The CP's position (units) and velocity (units/s).
    u : array_like
        The CP's acceleration (units/s^2).
    y_tp, v_tp : array_like
        The target player's position and velocity.
    weights : (a, b, eta)
        Default ``(0.7, 0.3, 1e-4)``, the multi-agent weights (paper section 3).

    Returns
    -------
    ndarray
        Broadcast shape of the inputs; always <= 0.

    Examples
    --------
    The worked example of :class:`cyberplayer.envs.MirrorGameEnv` (Rewards):

    >>> float(tracking_reward(0.10, 0.20, 2.0, 0.05, 0.10).round(8))
    -0.00515
    """
    a, b, eta = (float(w) for w in weights)
    args = (x, v, u, y_tp, v_tp)
    return np.asarray(_reward_ufunc(*(np.asarray(z, dtype=np.float64) for z in args), a, b, eta))


@numba.njit(cache=True)
def _cp_reward_kernel(x, v, u, omega, alpha, beta, gamma, dt, y_tp, v_tp, wx, wv, wu, reward):
    # The CP's RK4 step, the track clip (velocity unchanged) and Eq. 1 in one pass, in
    # place: a NumPy version costs ~30 us per call on a batch of one.
    for b in range(x.shape[0]):
        x[b], v[b] = rk4_clipped(x[b], v[b], u[b], omega, alpha, beta, gamma, dt, X_MIN, X_MAX)
        reward[b] = _reward(x[b], v[b], u[b], y_tp[b], v_tp[b], wx, wv, wu)


def cp_step_with_reward(
    x: FloatArray,
    v: FloatArray,
    u: FloatArray,
    hkb: tuple[float, float, float, float],
    y_tp: FloatArray,
    v_tp: FloatArray,
    weights: tuple[float, float, float],
    reward: FloatArray,
    dt: float = DT,
) -> None:
    """Move ``B`` cyber players in place (RK4, clip) and write Eq. 1 into ``reward``.

    The training loop's fused form of :func:`step` for CPs that nobody observes; ``hkb`` is
    ``(omega, alpha, beta, gamma)``, ``(y_tp, v_tp)`` the reward reference after the step.
    """
    _cp_reward_kernel(x, v, u, *hkb, dt, y_tp, v_tp, *weights, reward)


# ------------------------------------------------------------------------- the step


@dataclass(frozen=True)
class GroupStep:
    """The result of :func:`step`.

    Attributes
    ----------
    x, v : ndarray, shape (B, n)
        Every row's state after the step (positions clipped to the track).
    mean_x, mean_v : ndarray, shape (B, n)
        The neighbour means of the states seen *before* the step.
    failed : ndarray of bool, shape (B, n)
        VT rows whose control problem had no solution (``on_failure="hold"``).
    """

    x: FloatArray
    v: FloatArray
    mean_x: FloatArray
    mean_v: FloatArray
    failed: NDArray[np.bool_]


def step(
    x: FloatArray,
    v: FloatArray,
    W: FloatArray,
    v_sigma: FloatArray,
    params: VTParams,
    *,
    seen: tuple[FloatArray, FloatArray] | None = None,
    vt: NDArray[np.bool_] | None = None,
    cp: NDArray[np.intp] | None = None,
    cp_accel: FloatArray | None = None,
    cp_params: VTParams | None = None,
    on_failure: Literal["raise", "hold"] = "raise",
    dt: float = DT,
) -> GroupStep:
    """One synchronous step of a mixed group (see the module docstring).

    After the neighbour means, the whole step is one compiled call (:func:`_step_kernel`:
    the VT rows' optimal control by the solver's kernel, the clip, the CP rows' RK4), with
    the parameter rows of the VT and CP rows computed once per ``params`` object
    (:meth:`VTParams.kernel_rows`): a live room steps its group of six this way every
    0.03 s, and the per-call costs of NumPy on such small arrays would dominate it.

    Parameters
    ----------
    x, v : ndarray, shape (B, n) or (n,)
        Each row's own state.
    W : ndarray, shape (B, n, n) or (n, n)
        Row-normalised neighbour matrices.
    v_sigma : ndarray, shape (B, n) or (n,)
        Signature velocities at this step (read for VT rows only).
    params : VTParams
        Stacked per-row parameters, fields of shape ``(n,)`` (:meth:`VTParams.stack`).
    seen : (x_seen, v_seen), optional
        The states the others see, default ``(x, v)``; closed-loop play shows the CP's
        state in its target's seat while the target's shadow copy keeps its own.
    vt : ndarray of bool, shape (n,), optional
        Rows played by virtual trainers; default every row not in ``cp``.
    cp : ndarray of int, optional
        Rows played by cyber players, moved by ``cp_accel`` (shape ``(B, len(cp))`` or
        ``(len(cp),)``) with their HKB parameters (``cp_params``, default ``params``).
    on_failure : {"raise", "hold"}
        A VT whose control problem has no solution raises
        :class:`~cyberplayer.core.errors.SolverError`, or (``"hold"``, live play with extreme
        human motion) keeps its position with zero velocity, flagged in ``failed``.
    """
    xs, vs = seen if seen is not None else (x, v)
    mean_x, mean_v = neighbour_means(W, xs, vs)
    shape = mean_x.shape
    n = shape[-1]
    cp_rows = np.zeros(0, np.intp) if cp is None else np.ascontiguousarray(cp, dtype=np.intp)
    if vt is None:
        vt = np.ones(n, dtype=bool)
        vt[cp_rows] = False
    if cp_rows.size and cp_accel is None:
        raise CyberplayerError("cyber-player rows need their accelerations (cp_accel)")
    rows = np.flatnonzero(vt)
    batch = (math.prod(shape[:-1]), n)
    x2, v2 = _rows_of(x, shape), _rows_of(v, shape)
    out_x, out_v = np.empty(batch), np.empty(batch)
    failed = np.zeros(batch, dtype=bool)
    unsolved = _step_kernel(
        x2,
        v2,
        mean_x.reshape(batch),
        mean_v.reshape(batch),
        _rows_of(v_sigma, shape),
        rows,
        params.kernel_rows(rows, batch),
        cp_rows,
        _rows_of(0.0 if cp_accel is None else cp_accel, (batch[0], cp_rows.size)),
        (cp_params or params).kernel_rows(cp_rows, batch),
        float(dt),
        DEFAULT_SUBSTEPS,
        on_failure == "hold",
        out_x,
        out_v,
        failed,
    )
    if unsolved and on_failure == "raise":  # the solver's own error names the inputs
        r_p = mean_x[..., rows] + dt * mean_v[..., rows]
        optimal_control_step(
            x2.reshape(shape)[..., rows],
            v2.reshape(shape)[..., rows],
            r_p,
            mean_v[..., rows],
            _rows_of(v_sigma, shape).reshape(shape)[..., rows],
            params.take(rows),
            dt=dt,
        )
        raise SolverError("optimal-control BVP not solved")  # pragma: no cover
    return GroupStep(
        out_x.reshape(shape), out_v.reshape(shape), mean_x, mean_v, failed.reshape(shape)
    )


def _rows_of(a: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    """``a`` broadcast to ``shape`` as a C-contiguous float64 array of shape
    ``(prod(shape[:-1]), shape[-1])`` (a copy only when needed)."""
    a = np.asarray(a, dtype=np.float64)
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    if not a.flags.c_contiguous:
        a = np.ascontiguousarray(a)
    return a.reshape(-1, shape[-1]) if a.ndim != 2 else a


@numba.njit(cache=True)
def _step_kernel(x, v, mx, mv, vsig, rows, prm, cp_rows, u, hkb, dt, nsub, hold, xn, vn, failed):
    # The step of :func:`step` on B groups of n rows (all arrays (B, n) but for the rows'
    # parameters and accelerations): VT rows by optimal control from the neighbour means
    # (agent b * len(rows) + r, the parameter rows of :meth:`VTParams.kernel_rows`), a
    # failed solve NaN, then held (``hold``) or counted; every row clipped; CP rows by RK4
    # under ``u`` from their own state. Returns the VT agents not solved.
    B, n = x.shape
    m = rows.shape[0]
    for b in range(B):
        for i in range(n):
            xn[b, i] = x[b, i]
            vn[b, i] = v[b, i]
    unsolved = 0
    if m > 0:
        inputs = np.empty((5, B * m))
        out = np.empty((6, B * m))
        for b in range(B):
            for r in range(m):
                i = rows[r]
                a = b * m + r
                inputs[0, a] = x[b, i]
                inputs[1, a] = v[b, i]
                inputs[2, a] = mx[b, i] + dt * mv[b, i]
                inputs[3, a] = mv[b, i]
                inputs[4, a] = vsig[b, i]
        _solve_many(inputs[0], inputs[1], inputs[2], inputs[3], inputs[4], prm, dt, nsub, out)
        for b in range(B):
            for r in range(m):
                i = rows[r]
                a = b * m + r
                if out[5, a] == _OK:
                    xn[b, i] = out[0, a]
                    vn[b, i] = out[1, a]
                else:
                    unsolved += 1
                    xn[b, i] = np.nan
                    vn[b, i] = np.nan
        for b in range(B):
            for i in range(n):
                if hold and not (np.isfinite(xn[b, i]) and np.isfinite(vn[b, i])):
                    xn[b, i] = x[b, i]
                    vn[b, i] = 0.0
                    failed[b, i] = True
                if xn[b, i] < X_MIN:
                    xn[b, i] = X_MIN
                elif xn[b, i] > X_MAX:
                    xn[b, i] = X_MAX
    c = cp_rows.shape[0]
    for b in range(B):
        for j in range(c):
            i = cp_rows[j]
            k = b * c + j
            xn[b, i], vn[b, i] = rk4_clipped(
                x[b, i],
                v[b, i],
                u[b, j],
                hkb[ROW_OMEGA, k],
                hkb[ROW_ALPHA, k],
                hkb[ROW_BETA, k],
                hkb[ROW_GAMMA, k],
                dt,
                X_MIN,
                X_MAX,
            )
    return unsolved


@numba.njit(cache=True)
def _delayed_means(W, X, V, k, delay, mx, mv):
    # The dense means of :func:`_dense_means` (the same products in the same order) of the
    # states each row saw ``delay[i]`` steps before step k (the first sample before that):
    # a perceptual delay per player. With every delay 0 they are ``_dense_means``' own.
    B, n, _ = X.shape
    for b in range(B):
        for i in range(n):
            kk = k - delay[i]
            if kk < 0:
                kk = 0
            sx = 0.0
            sv = 0.0
            for j in range(n):
                w = W[b, i, j]
                sx += w * X[b, j, kk]
                sv += w * V[b, j, kk]
            mx[b, i] = sx
            mv[b, i] = sv


@numba.njit(cache=True)
def _play_kernel(W, X, V, v_sigma, prm, dt, nsub, k0, k1, delay):
    # Steps k0 -> k1 of B groups of VTs (X, V: (B, n, S), filled in place): the step of
    # :func:`step` for groups of VTs alone, the same means, solver and clip; player i sees
    # the others as they were ``delay[i]`` steps ago. Returns the first step whose solve
    # did not converge (-1 if none).
    B, n, _ = X.shape
    m = B * n
    mx = np.empty((B, n))
    mv = np.empty((B, n))
    inputs = np.empty((5, m))
    out = np.empty((6, m))
    for k in range(k0, k1):
        _delayed_means(W, X, V, k, delay, mx, mv)
        for b in range(B):
            for i in range(n):
                a = b * n + i
                inputs[0, a] = X[b, i, k]
                inputs[1, a] = V[b, i, k]
                inputs[2, a] = mx[b, i] + dt * mv[b, i]
                inputs[3, a] = mv[b, i]
                inputs[4, a] = v_sigma[b, i, k]
        _solve_many(inputs[0], inputs[1], inputs[2], inputs[3], inputs[4], prm, dt, nsub, out)
        for b in range(B):
            for i in range(n):
                a = b * n + i
                if out[5, a] != _OK:
                    return k
                X[b, i, k + 1] = min(max(out[0, a], X_MIN), X_MAX)
                V[b, i, k + 1] = out[1, a]
    return -1


def play_vts(
    W: FloatArray,
    v_sigma: FloatArray,
    params: VTParams,
    n_samples: int,
    *,
    dt: float = DT,
    progress: object = None,
    delay_steps: Sequence[int] | NDArray[np.integer] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Whole trials of groups of virtual trainers alone, from rest, in one compiled loop.

    Exactly what ``n_samples - 1`` calls of :func:`step` give (the same neighbour means,
    solver and clip; tested bit for bit), without their per-step cost: the simulator and
    the shadow-mode environment play every VT trial this way.

    Parameters
    ----------
    W : ndarray, shape (B, n, n)
        Dense row-normalised neighbour matrices.
    v_sigma : ndarray, shape (B, n, n_samples)
        Signature velocities.
    params : VTParams
        Stacked per-player parameters, fields of shape ``(n,)``.
    progress : tqdm bar, optional
        Advanced by one per step (the loop runs in chunks of 64 steps).
    delay_steps : sequence of int, shape (n,), optional
        A perceptual delay per player, in steps: player ``i`` reacts to the others' mean
        position and velocity as they were ``delay_steps[i]`` steps before (the first
        sample until then). Default 0 for every player (what :func:`step` does).

    Returns
    -------
    x, v : ndarray, shape (B, n, n_samples)

    Raises
    ------
    SolverError
        If a VT's control problem has no solution (as :func:`step`).
    """
    W = np.ascontiguousarray(W, dtype=np.float64)
    B, n = W.shape[0], W.shape[-1]
    X = np.zeros((B, n, n_samples))
    V = np.zeros((B, n, n_samples))
    sig = np.ascontiguousarray(v_sigma, dtype=np.float64)
    prm = param_rows(params, (B, n))
    delay = np.zeros(n, np.int64) if delay_steps is None else np.asarray(delay_steps, np.int64)
    if delay.shape != (n,) or (delay < 0).any():
        raise CyberplayerError(f"delay_steps must be {n} steps >= 0, one per player")
    for k0 in range(0, n_samples - 1, _PLAY_CHUNK):
        k1 = min(n_samples - 1, k0 + _PLAY_CHUNK)
        bad = _play_kernel(W, X, V, sig, prm, float(dt), DEFAULT_SUBSTEPS, k0, k1, delay)
        if bad >= 0:  # the step's own error message names the failing inputs
            step(X[:, :, bad], V[:, :, bad], W, sig[:, :, bad], params, dt=dt)
            raise SolverError(f"optimal-control BVP not solved at step {bad}")  # pragma: no cover
        if progress is not None:
            progress.update(k1 - k0)  # type: ignore[attr-defined]
    return X, V


#: Steps per call of the compiled trial loop (between progress updates).
_PLAY_CHUNK = 64


# ------------------------------------------------------------------ the observation


def neighbour_slots(
    graph: NDArray[np.bool_], seat: int, n_slots: int
) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Slot indices ``(B, N)`` of ``seat``'s neighbours in each graph and the real-slot mask.

    The real neighbours fill the first slots in player order (increasing index, as the
    original); the padding index (``seat`` itself) is never read, since
    :func:`observe` puts the CP's own state in ghost slots.

    Raises
    ------
    CyberplayerError
        If a graph gives ``seat`` more than ``n_slots`` neighbours.
    """
    graphs = np.asarray(graph, dtype=bool).reshape(-1, *np.shape(graph)[-2:])
    B = graphs.shape[0]
    idx = np.full((B, n_slots), seat, dtype=np.intp)
    mask = np.zeros((B, n_slots), dtype=bool)
    for b in range(B):
        nb = np.flatnonzero(graphs[b, seat])
        if nb.size > n_slots:
            raise CyberplayerError(
                f"player {seat} has {nb.size} neighbours but the cyber player has only "
                f"{n_slots} neighbour slots"
            )
        idx[b, : nb.size] = nb
        mask[b, : nb.size] = True
    return idx, mask


def signature_ahead(sigma: FloatArray, lead: int) -> FloatArray:
    """A signature series seen ``lead`` samples ahead (the last sample held), last axis time."""
    if lead < 0:
        raise CyberplayerError(f"the signature lead must be >= 0 samples, got {lead}")
    n = sigma.shape[-1]
    ahead = np.minimum(np.arange(n) + int(lead), n - 1)
    return np.ascontiguousarray(sigma[..., ahead])


def observe(
    x: FloatArray,
    v: FloatArray,
    y: FloatArray,
    vy: FloatArray,
    mask: NDArray[np.bool_],
    sigma: FloatArray | None = None,
) -> FloatArray:
    """Observations of ``B`` cyber players (paper section 3, plus the signature input).

    Parameters
    ----------
    x, v : ndarray, shape (B,)
        Each CP's own state.
    y, vy : ndarray, shape (B, N)
        Its neighbour slots (:func:`neighbour_slots` gathered from the seen states);
        ghost slots (``mask`` False) take the CP's own state.
    sigma : ndarray, shape (B,), optional
        A signature-driven CP's own signature velocity at this step (already looked
        ahead, :func:`signature_ahead`), appended as the last input.

    Returns
    -------
    ndarray, shape (B, 4N) or (B, 4N + 1)
    """
    return build_observation(x, v, y, vy, mask, sigma)
