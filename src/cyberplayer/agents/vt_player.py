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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..constants import DT
from ..errors import CyberplayerError
from ..hkb import rk4_kernel
from ..optimal_control import VTParams, optimal_control_solve
from ..policy import ACTIONS

FloatArray = NDArray[np.float64]

#: Choices of :attr:`VirtualTrainerPlayer.hold`. A CP holds its acceleration over the
#: 0.03 s step; the VT's optimal control varies within it. Holding the start-of-step value
#: is exact for slow movers, but for a fast mover (``reference1.mat``) the CP that does so
#: is about 0.2 sd more correlated with its group than the VT (docs/experiments.md,
#: "A CP for a fast mover"); ``"matched"`` removes that.
HOLDS = ("start", "matched")
#: Most Gauss-Newton iterations of the matched hold (they stop when every step < 1e-9).
_MATCH_ITERATIONS = 8
#: Finite-difference step of its Jacobian, units/s^2.
_MATCH_DU = 1e-3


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
    if o.shape[1] != 4 * n + 1:
        raise CyberplayerError(f"observation has {o.shape[1]} values, expected {4 * n + 1}")
    y, vy = o[:, 0 : 2 * n : 2], o[:, 1 : 2 * n : 2]
    ex, ev = o[:, 2 * n : 4 * n : 2], o[:, 2 * n + 1 : 4 * n : 2]
    x, v = y[:, 0] + ex[:, 0], vy[:, 0] + ev[:, 0]  # slot 1 and its error give the CP
    real = (ex != 0.0) | (ev != 0.0)
    m = real.sum(axis=1)
    r_p = np.where(m > 0, (y * real).sum(axis=1) / np.maximum(m, 1), x)
    r_v = np.where(m > 0, (vy * real).sum(axis=1) / np.maximum(m, 1), v)
    return x, v, r_p, r_v, m, o[:, 4 * n]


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

    signature_inputs = 1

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
        # Gauss-Newton on the end-state residual (the CP's step is nearly linear in u).
        for _ in range(_MATCH_ITERATIONS):
            r0 = self._end_residual(x, v, u, x_next, v_next)
            jac = (self._end_residual(x, v, u + _MATCH_DU, x_next, v_next) - r0) / _MATCH_DU
            den = (jac * jac).sum(axis=0)
            step = np.where(den > 1e-30, (r0 * jac).sum(axis=0) / np.maximum(den, 1e-30), 0.0)
            u = u - step
            if np.all(np.abs(step) < 1e-9):
                break
        return np.asarray(u)

    def _end_residual(
        self, x: FloatArray, v: FloatArray, u: FloatArray, x_vt: FloatArray, v_vt: FloatArray
    ) -> FloatArray:
        """``(2, batch)``: how far the CP's RK4 step under constant ``u`` ends from the VT's
        state, position in velocity units (``2 dx / dt``) and velocity."""
        xx, vv = self._cp_step(x, v, u)
        return np.stack([2.0 * (xx - x_vt) / DT, vv - v_vt])

    def _cp_step(
        self, x: FloatArray, v: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The CP's state after one RK4 step from ``(x, v)`` under constant ``u``."""
        p, n = self.params, x.size
        xx, vv = np.array(x, dtype=np.float64), np.array(v, dtype=np.float64)
        hkb = [np.full(n, float(getattr(p, k))) for k in ("omega", "alpha", "beta", "gamma")]
        rk4_kernel(xx, vv, np.ascontiguousarray(u, dtype=np.float64), *hkb,  # type: ignore[call-arg]
                   DT, 1.0, -1.0)  # fmt: skip
        return xx, vv

    def q_values(self, obs: ArrayLike) -> FloatArray:
        raise CyberplayerError("a virtual-trainer player has no action values")

    def act(
        self, obs: ArrayLike, rng: np.random.Generator | None = None, epsilon: float = 0.0
    ) -> NDArray[np.intp]:
        raise CyberplayerError("a virtual-trainer player moves by accelerations(), not actions")

    def describe(self) -> dict[str, Any]:
        return {"kind": "virtual-trainer-player", "name": self.name,
                "max_neighbours": self._n, "params": self.params.as_dict()}  # fmt: skip
