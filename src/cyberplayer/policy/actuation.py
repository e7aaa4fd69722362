"""How a cyber player's network becomes the acceleration that moves it: its *actuation*.

Two parts, both recorded in a model's metadata (``"actuation"``, :meth:`Actuation.to_dict`)
so that everything that plays a model plays what it records:

the **decoding** (:attr:`Actuation.decoding`, :data:`DECODINGS`)
    How the network's nine outputs (one per action of the CP's action set) become the
    commanded acceleration of the step.

    ``"set"`` (the paper's CP, the default): the acceleration of the best action, one of
    nine values (:func:`~cyberplayer.policy.actions.epsilon_greedy`).

    ``"continuous"``: the vertex of the parabola fitted by least squares to the nine
    outputs as a function of the nine accelerations, clipped to the action range (the
    greedy action's acceleration where the fit is not concave). A network trained by
    imitation regresses its outputs to ``-((a_i - u*) / s)^2``, a parabola whose vertex
    is the imitated law's acceleration ``u*`` itself: the vertex is a continuous
    (regression) head on the same network, its file format and ONNX graph unchanged.
    It is one fixed linear map of the outputs (:func:`vertex_accelerations`), so it
    moves as smoothly as the network's outputs do.

the **actuator** (:attr:`Actuation.tau_s`, :attr:`Actuation.jerk_limit`)
    The plant between the commanded acceleration and the one applied over the step: a
    state, the acceleration applied at the last step (0 at the start of a trial).
    ``tau_s > 0``: a first-order lag, ``a <- a + (1 - exp(-dt / tau)) (command - a)``;
    ``jerk_limit > 0``: the change of ``a`` per step is at most ``jerk_limit * dt``
    (a rate limit, units/s^3, applied after the lag). Both 0 (the default): the command
    is applied as it is, today's CP.

Random actions (the validation protocol's ``epsilon``, 0.1): with probability
``epsilon`` a step's *command* is an acceleration drawn uniformly from the nine of the
action set, whatever the decoding, from the same draws as
:func:`~cyberplayer.policy.actions.epsilon_greedy`; the actuator then applies it as it
applies any command (docs/lab/actuation.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy.actions import epsilon_greedy, exploration_draws

__all__ = [
    "DECODINGS",
    "SET",
    "Actuation",
    "Actuator",
    "actuation_of",
    "commanded_accelerations",
    "vertex_accelerations",
    "vertex_rows",
]

FloatArray = NDArray[np.float64]

#: Choices of :attr:`Actuation.decoding` (module docstring).
DECODINGS: tuple[str, ...] = ("set", "continuous")
#: Largest time constant of the first-order actuator, s, and largest jerk limit, units/s^3.
MAX_TAU_S = 1.0
MAX_JERK_LIMIT = 1e4


@dataclass(frozen=True)
class Actuation:
    """A CP's actuation (module docstring): decoding, first-order lag, jerk limit."""

    decoding: str = "set"
    tau_s: float = 0.0
    jerk_limit: float = 0.0

    def __post_init__(self) -> None:
        if self.decoding not in DECODINGS:
            raise CyberplayerError(
                f"unknown actuation {self.decoding!r}; choose one of {', '.join(DECODINGS)}"
            )
        for name, hi in (("tau_s", MAX_TAU_S), ("jerk_limit", MAX_JERK_LIMIT)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CyberplayerError(f"actuator {name} must be a number, got {value!r}")
            if not (math.isfinite(value) and 0.0 <= value <= hi):
                raise CyberplayerError(f"actuator {name} must be in [0, {hi:g}], got {value!r}")
            object.__setattr__(self, name, float(value))

    @property
    def is_set(self) -> bool:
        """Whether this is the paper's actuation (nine accelerations, applied as chosen)."""
        return self == SET

    @property
    def has_state(self) -> bool:
        """Whether the actuator keeps a state (a lag or a jerk limit)."""
        return self.tau_s > 0.0 or self.jerk_limit > 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready ``{"decoding", "tau_s", "jerk_limit"}`` (the model metadata's)."""
        return {"decoding": self.decoding, "tau_s": self.tau_s, "jerk_limit": self.jerk_limit}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> Actuation:
        """An actuation from :meth:`to_dict` (``None``: the paper's); unknown keys raise."""
        if d is None:
            return SET
        if not isinstance(d, Mapping) or set(d) - {"decoding", "tau_s", "jerk_limit"}:
            raise CyberplayerError(f"a model's actuation must be {SET.to_dict()}-like, got {d!r}")
        return cls(**dict(d))

    def actuator(self, batch: int, dt: float = DT) -> Actuator:
        """The plant of ``batch`` CPs with this actuation, at rest."""
        return Actuator(self, batch, dt)


#: The paper's actuation: one of nine accelerations, applied as chosen.
SET = Actuation()


def actuation_of(policy: object) -> Actuation:
    """The actuation a policy records in its metadata (``"actuation"``; none: :data:`SET`)."""
    meta = getattr(policy, "metadata", None)
    return Actuation.from_dict(meta.get("actuation") if isinstance(meta, Mapping) else None)


def _vertex_map(actions: FloatArray) -> FloatArray:
    """``(3, n)``: the least-squares coefficients ``(c0, c1, c2)`` of ``c0 + c1 a + c2 a^2``
    fitted to ``n`` outputs at the accelerations ``actions``, as rows of a linear map."""
    a = np.asarray(actions, dtype=np.float64)
    design = np.stack([np.ones_like(a), a, a * a], axis=1)
    return np.asarray(np.linalg.pinv(design), dtype=np.float64)


def vertex_rows(actions: ArrayLike) -> list[list[float]]:
    """The rows giving ``c1`` and ``c2`` of the ``"continuous"`` decoding from the outputs
    (``c = rows . q``), JSON-ready: what an exported model records for its runtime."""
    return _vertex_map(np.asarray(actions, dtype=np.float64))[1:].tolist()


def vertex_accelerations(q: ArrayLike, actions: ArrayLike) -> FloatArray:
    """The ``"continuous"`` decoding: per row of ``q`` ``(batch, n)``, the vertex of the
    least-squares parabola through ``(actions[i], q[:, i])``, clipped to the action range;
    the greedy action's acceleration where the parabola is not concave.

    >>> a = np.array([-4, -2, -1, -0.5, 0, 0.5, 1, 2, 4.0])
    >>> vertex_accelerations(-((a - 0.7) / 8) ** 2, a).round(12).tolist()
    [0.7]
    """
    qa = np.atleast_2d(np.asarray(q, dtype=np.float64))
    acts = np.asarray(actions, dtype=np.float64)
    if qa.ndim != 2 or qa.shape[1] != acts.shape[0]:
        raise CyberplayerError(
            f"action values must have shape (batch, {acts.shape[0]}), got {qa.shape}"
        )
    c = qa @ _vertex_map(acts).T
    c1, c2 = c[:, 1], c[:, 2]
    concave = c2 < 0.0
    safe = np.where(concave, c2, -1.0)
    vertex = np.clip(-c1 / (2.0 * safe), acts.min(), acts.max())
    return np.where(concave, vertex, acts[np.argmax(qa, axis=1)])


def commanded_accelerations(
    q: ArrayLike,
    actions: ArrayLike,
    actuation: Actuation,
    rng: np.random.Generator | None = None,
    epsilon: float = 0.0,
) -> FloatArray:
    """The commanded acceleration of each row (``(batch,)``, units/s^2) from action values
    ``q`` ``(batch, n)``: the decoding, with probability ``epsilon`` a uniformly drawn
    action instead (the draws of :func:`~cyberplayer.policy.actions.epsilon_greedy`, so
    that ``"set"`` gives exactly ``actions[epsilon_greedy(q, rng, epsilon)]``)."""
    acts = np.asarray(actions, dtype=np.float64)
    if actuation.decoding == "set":
        return np.asarray(acts[epsilon_greedy(q, rng, epsilon)], dtype=np.float64)
    qa = np.atleast_2d(np.asarray(q, dtype=np.float64))
    vertex = vertex_accelerations(qa, acts)
    if epsilon == 0.0:
        return vertex
    explore, drawn = exploration_draws(qa.shape[0], acts.shape[0], rng, epsilon)
    return np.where(explore, acts[drawn], vertex)


class Actuator:
    """The plant between commanded and applied accelerations of ``batch`` CPs
    (:class:`Actuation`; module docstring). :meth:`apply` advances it by one step."""

    def __init__(self, actuation: Actuation, batch: int, dt: float = DT) -> None:
        self.actuation = actuation
        self._gain = 1.0 - math.exp(-dt / actuation.tau_s) if actuation.tau_s > 0 else 1.0
        self._max_change = actuation.jerk_limit * dt if actuation.jerk_limit > 0 else math.inf
        self.acceleration = np.zeros(int(batch))

    def reset(self) -> None:
        """Every CP at rest: the applied acceleration 0."""
        self.acceleration[:] = 0.0

    def apply(self, command: ArrayLike) -> FloatArray:
        """The accelerations applied over this step for ``command`` ``(batch,)``; with no
        state (:attr:`Actuation.has_state` False) the command itself."""
        u = np.asarray(command, dtype=np.float64)
        if not self.actuation.has_state:
            return u
        a = self.acceleration
        change = self._gain * (u.reshape(a.shape) - a)
        a += np.clip(change, -self._max_change, self._max_change)
        return a.copy()
