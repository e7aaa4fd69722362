"""A stand-in cyber player that *is* a virtual trainer: the yardstick of the assessment.

:class:`VirtualTrainerPlayer` plays the CP's part with the target VT's own control law
(paper Eq. 4): from the CP's observation it takes the mean state of its real neighbours
(ghost slots hold the CP's own state, so their errors are exactly zero) and its own
signature input, solves the VT's optimal-control problem and applies the optimal
acceleration at the start of the step, held over the 0.03 s step (the CP's RK4 step).
Given an independent draw of the target's signature, in closed loop it is the target
itself playing another trial with the same group: an assessment must find it equivalent
to the target. It is not a trained CP and is never saved as one.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.hkb import rk4_scalar
from cyberplayer.game.optimal_control import VTParams, optimal_control_solve
from cyberplayer.policy import ACTIONS
from cyberplayer.policy.observation import SIGNATURE_INPUTS, SLOT_FIELDS, columns, observation_size

FloatArray = NDArray[np.float64]

#: Choices of :attr:`VirtualTrainerPlayer.hold`. A CP holds its acceleration over the
#: 0.03 s step; the VT's optimal control varies within it. Holding the start-of-step value
#: is exact for slow movers, but for a fast mover (``reference1.mat``) the CP that does so
#: is about 0.2 sd more correlated with its group than the VT (docs/lab/experiments.md,
#: "A CP for a fast mover"); ``"matched"`` removes that.
HOLDS = ("start", "matched")
#: Most Gauss-Newton iterations of the matched hold (they stop when every step < 1e-9).
_MATCH_ITERATIONS = 8
#: Finite-difference step of its Jacobian, units/s^2.
_MATCH_DU = 1e-3


@numba.njit(cache=True)
def _matched_kernel(x, v, u, x_vt, v_vt, omega, alpha, beta, gamma, dt, iterations, du):
    """In place: each ``u[b]`` becomes the constant acceleration whose RK4 step from
    ``(x[b], v[b])`` ends nearest ``(x_vt[b], v_vt[b])``, least squares on
    ``(2 dx / dt, dv)``: Gauss-Newton with a finite-difference derivative, from ``u[b]``."""
    for b in range(x.shape[0]):
        ub = u[b]
        for _ in range(iterations):
            xa, va = rk4_scalar(x[b], v[b], ub, omega, alpha, beta, gamma, dt)
            xb, vb = rk4_scalar(x[b], v[b], ub + du, omega, alpha, beta, gamma, dt)
            r0, r1 = 2.0 * (xa - x_vt[b]) / dt, va - v_vt[b]
            j0, j1 = 2.0 * (xb - xa) / dt / du, (vb - va) / du
            den = j0 * j0 + j1 * j1
            step = (r0 * j0 + r1 * j1) / den if den > 1e-30 else 0.0
            ub -= step
            if abs(step) < 1e-9:
                break
        u[b] = ub


def observed_state(
    obs: ArrayLike, n: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.intp], FloatArray]:
    """What a signature-driven CP's observation ``(batch, 4n + 1)`` says, per row.

    Returns the CP's position and velocity, its real neighbours' mean position and
    velocity (ghost slots hold the CP's own state, so their errors are exactly zero; with no
    real neighbour, at rest at the start, the mean is the CP itself), the number of real
    neighbours and the signature input.
    """
    o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
    size = observation_size(n, SIGNATURE_INPUTS)
    if o.shape[1] != size:
        raise CyberplayerError(f"observation has {o.shape[1]} values, expected {size}")
    y, vy, ex, ev = (o[:, columns(f.name, n)] for f in SLOT_FIELDS)
    x, v = y[:, 0] + ex[:, 0], vy[:, 0] + ev[:, 0]  # slot 1 and its error give the CP
    real = (ex != 0.0) | (ev != 0.0)
    m = real.sum(axis=1)
    r_p = np.where(m > 0, (y * real).sum(axis=1) / np.maximum(m, 1), x)
    r_v = np.where(m > 0, (vy * real).sum(axis=1) / np.maximum(m, 1), v)
    return x, v, r_p, r_v, m, o[:, observation_size(n)]  # the signature input


def matched_hold(
    x: ArrayLike,
    v: ArrayLike,
    u: ArrayLike,
    x_next: ArrayLike,
    v_next: ArrayLike,
    params: VTParams,
) -> FloatArray:
    """The ``"matched"`` hold: from the start-of-step acceleration ``u``, the constant
    acceleration with which an RK4 step from ``(x, v)`` ends nearest ``(x_next, v_next)``
    (least squares on ``(2 dx / dt, dv)``), shape ``(batch,)``."""
    p = params
    out = np.array(u, dtype=np.float64).reshape(-1)
    _matched_kernel(
        np.asarray(x, dtype=np.float64).reshape(-1),
        np.asarray(v, dtype=np.float64).reshape(-1),
        out,
        np.asarray(x_next, dtype=np.float64).reshape(-1),
        np.asarray(v_next, dtype=np.float64).reshape(-1),
        float(p.omega),
        float(p.alpha),
        float(p.beta),
        float(p.gamma),
        DT,
        _MATCH_ITERATIONS,
        _MATCH_DU,
    )
    return out


class VirtualTrainerPlayer:
    """The target VT's control law behind the CP's observation (``accelerations``).

    Parameters
    ----------
    params : VTParams
        The target VT's parameters (scalars).
    max_neighbours : int
        Neighbour slots of the observation.
    name : str
        Label in outputs.
    lead : int
        Anticipation, samples: the signature is seen ``lead`` samples ahead (0: the VT).
    extrapolation : float, optional
        The neighbours' mean position is extrapolated this many samples further ahead
        than the VT's own one-step reference (default: ``lead``; 0: the VT).
    hold : str
        The acceleration held over the step: ``"start"`` (default), the optimal control
        at the start of the step; ``"matched"``, the constant acceleration with which the
        CP's RK4 step ends nearest the VT's own state after the step, in the least-squares
        sense on ``(2 dx / dt, dv)`` (:data:`HOLDS`).
    """

    signature_inputs = SIGNATURE_INPUTS

    def __init__(
        self,
        params: VTParams,
        max_neighbours: int = 3,
        name: str = "vt-player",
        lead: int = 0,
        extrapolation: float | None = None,
        hold: str = "start",
    ):
        if hold not in HOLDS:
            raise CyberplayerError(f"unknown hold {hold!r}; choose one of {', '.join(HOLDS)}")
        self.hold = hold
        if max_neighbours < 1:
            raise CyberplayerError(f"max_neighbours must be >= 1, got {max_neighbours}")
        if lead < 0:
            raise CyberplayerError(f"lead must be >= 0, got {lead}")
        self.params = params
        self._n = int(max_neighbours)
        self.name = name
        self.lead = int(lead)
        self.extrapolation = float(lead if extrapolation is None else extrapolation)
        if not 0 <= self.extrapolation <= 200:
            raise CyberplayerError(f"extrapolation must be in [0, 200], got {extrapolation}")

    @property
    def signature_lead(self) -> int:
        """An anticipating player sees its signature ``lead`` samples ahead."""
        return self.lead

    @property
    def max_neighbours(self) -> int:
        return self._n

    @property
    def metadata(self) -> dict[str, Any]:
        return {"kind": "virtual-trainer-player", "params": self.params.as_dict()}

    @property
    def actions(self) -> FloatArray:
        return ACTIONS

    def accelerations(self, obs: ArrayLike) -> FloatArray:
        """The VT's optimal acceleration at the start of the step, shape ``(batch,)``."""
        x, v, r_p, r_v, _, v_sigma = observed_state(obs, self._n)
        # The VT's reference: the neighbours' mean position one step ahead (engine.step);
        # an anticipating player extrapolates it ``extrapolation`` samples further.
        r_p = r_p + (1 + self.extrapolation) * DT * r_v
        x_next, v_next, info = optimal_control_solve(x, v, r_p, r_v, v_sigma, self.params)
        u = np.asarray(-info.l2_0 / self.params.eta, dtype=np.float64)
        if self.hold == "start":
            return u
        return matched_hold(x, v, u, x_next, v_next, self.params)

    def q_values(self, obs: ArrayLike) -> FloatArray:
        raise CyberplayerError("a virtual-trainer player has no action values")

    def act(
        self, obs: ArrayLike, rng: np.random.Generator | None = None, epsilon: float = 0.0
    ) -> NDArray[np.intp]:
        raise CyberplayerError("a virtual-trainer player moves by accelerations(), not actions")

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "virtual-trainer-player",
            "name": self.name,
            "max_neighbours": self._n,
            "params": self.params.as_dict(),
        }
