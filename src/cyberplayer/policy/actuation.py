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
    It is the ratio of two fixed linear maps of the outputs (:func:`vertex_accelerations`).

    ``"regression"``: the same vertex with the curvature fixed at imitation's
    (:data:`SCORE_SCALE`): ``u = slope * (SCORE_SCALE s)^2 / 2``, the slope of the
    least-squares line through ``(a_i, q_i + (a_i / (SCORE_SCALE s))^2)``, clipped to the
    action range (:func:`regression_accelerations`): one fixed linear map of the outputs,
    so it moves as smoothly as they do, and the curvature's error does not enter.

the **actuator** (:attr:`Actuation.tau_s`, :attr:`Actuation.order`,
:attr:`Actuation.jerk_limit`)
    The plant between the commanded acceleration and the one applied over the step: a
    state, the output of each lag stage (0 at the start of a trial). ``tau_s > 0``:
    ``order`` (1 or 2) first-order lags in cascade, each
    ``a_j <- a_j + (1 - exp(-dt / tau)) (a_{j-1} - a_j)`` with ``a_0`` the command, the
    last stage applied (two stages: a muscle's activation, then its force, so that a
    sudden command changes the jerk gradually); ``jerk_limit > 0``: the change of the
    applied acceleration per step is at most ``jerk_limit * dt`` (a rate limit,
    units/s^3, after the lags). ``tau_s = jerk_limit = 0`` (the default): the command is
    applied as it is, today's CP.

Random actions (the validation protocol's ``epsilon``, 0.1, :class:`Commands`): with
probability ``epsilon`` a step draws an acceleration uniformly from nine (the action set's,
or the paper's nine ``ACTIONS`` for a scaled CP when the validation asks for
``random_actions = "paper"``), whatever the decoding, from the same draws as
:func:`~cyberplayer.policy.actions.epsilon_greedy`. With ``random_tau_s = 0`` (the
paper's) it replaces the step's command; with ``random_tau_s > 0`` its deviation from the
decoded command passes through ``random_order`` lags of that time constant: the same
impulse as the paper's random action, spread out in time like a motor command through a
limb, added to the commands that follow. The actuator then applies the command as any
other (docs/lab/actuation.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy.actions import ACTIONS, epsilon_greedy, exploration_draws

__all__ = [
    "DECODINGS",
    "SCORE_SCALE",
    "SET",
    "Actuation",
    "Actuator",
    "Commands",
    "actuation_of",
    "regression_accelerations",
    "regression_row",
    "vertex_accelerations",
    "vertex_rows",
]

FloatArray = NDArray[np.float64]

#: Choices of :attr:`Actuation.decoding` (module docstring).
DECODINGS: tuple[str, ...] = ("set", "continuous", "regression")
#: Scale of imitation's scores, ``-((a - u*) / (SCORE_SCALE s))^2`` for the action set
#: ``s * ACTIONS`` (:mod:`cyberplayer.learn.imitation`): the curvature that the
#: ``"regression"`` decoding assumes.
SCORE_SCALE = 8.0
#: Choices of :attr:`Actuation.order`: lag stages in cascade.
ORDERS = (1, 2)
#: Largest time constant of the first-order actuator, s, and largest jerk limit, units/s^3.
MAX_TAU_S = 1.0
MAX_JERK_LIMIT = 1e4


@dataclass(frozen=True)
class Actuation:
    """A CP's actuation (module docstring): decoding, first-order lag, jerk limit."""

    decoding: str = "set"
    tau_s: float = 0.0
    jerk_limit: float = 0.0
    order: int = 1
    random_tau_s: float = 0.0
    random_order: int = 1

    def __post_init__(self) -> None:
        if self.decoding not in DECODINGS:
            raise CyberplayerError(
                f"unknown actuation {self.decoding!r}; choose one of {', '.join(DECODINGS)}"
            )
        limits = (("tau_s", MAX_TAU_S), ("jerk_limit", MAX_JERK_LIMIT), ("random_tau_s", MAX_TAU_S))
        for name, hi in limits:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CyberplayerError(f"actuator {name} must be a number, got {value!r}")
            if not (math.isfinite(value) and 0.0 <= value <= hi):
                raise CyberplayerError(f"actuator {name} must be in [0, {hi:g}], got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("order", "random_order"):
            value = getattr(self, name)
            if isinstance(value, bool) or value not in ORDERS:
                raise CyberplayerError(f"actuator {name} must be 1 or 2 lag stages, got {value!r}")

    @property
    def is_set(self) -> bool:
        """Whether this is the paper's actuation (nine accelerations, applied as chosen)."""
        return self == SET

    @property
    def plays_commands(self) -> bool:
        """Whether a player needs :class:`Commands` (a continuous decoding or lagged random
        actions), not only the chosen action's acceleration."""
        return self.decoding != "set" or self.random_tau_s > 0.0

    @property
    def has_state(self) -> bool:
        """Whether the actuator keeps a state (a lag or a jerk limit)."""
        return self.tau_s > 0.0 or self.jerk_limit > 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: every field by name (the model metadata's ``actuation``)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> Actuation:
        """An actuation from :meth:`to_dict` (``None``: the paper's); unknown keys raise."""
        if d is None:
            return SET
        if not isinstance(d, Mapping) or set(d) - {f.name for f in fields(cls)}:
            raise CyberplayerError(f"a model's actuation must be {SET.to_dict()}-like, got {d!r}")
        return cls(**dict(d))

    def actuator(self, batch: int, dt: float = DT) -> Actuator:
        """The plant of ``batch`` CPs with this actuation, at rest."""
        return Actuator(self, batch, dt)

    def commands(
        self,
        actions: ArrayLike,
        batch: int,
        dt: float = DT,
        random_actions: ArrayLike | None = None,
    ) -> Commands:
        """The commands of ``batch`` CPs with this actuation and action set (random actions
        drawn from ``random_actions``, default the action set itself)."""
        return Commands(self, actions, batch, dt, random_actions)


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


def regression_row(actions: ArrayLike) -> list[float]:
    """``w`` then ``w0`` of the ``"regression"`` decoding, ``u = q . w + w0`` before the
    clip, JSON-ready: what an exported model records for its runtime."""
    w, w0 = _regression_row(np.asarray(actions, dtype=np.float64))
    return [*w.tolist(), float(w0)]


def _regression_row(actions: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(w, w0)``: ``u = q . w + w0`` is the ``"regression"`` decoding before the clip."""
    a = np.asarray(actions, dtype=np.float64)
    curv = (SCORE_SCALE * float(a[-1] / ACTIONS[-1])) ** 2
    centred = (a - a.mean()) / float(((a - a.mean()) ** 2).sum())
    w = centred * curv / 2.0
    return w, np.asarray(float((a * a / curv) @ w), dtype=np.float64)


def regression_accelerations(q: ArrayLike, actions: ArrayLike) -> FloatArray:
    """The ``"regression"`` decoding of each row of ``q`` ``(batch, n)`` (module
    docstring).

    >>> a = np.array([-4, -2, -1, -0.5, 0, 0.5, 1, 2, 4.0])
    >>> regression_accelerations(-((a + 2.2) / 8) ** 2, a).round(12).tolist()
    [-2.2]
    """
    qa = np.atleast_2d(np.asarray(q, dtype=np.float64))
    acts = np.asarray(actions, dtype=np.float64)
    if qa.ndim != 2 or qa.shape[1] != acts.shape[0]:
        raise CyberplayerError(
            f"action values must have shape (batch, {acts.shape[0]}), got {qa.shape}"
        )
    w, w0 = _regression_row(acts)
    return np.clip(qa @ w + w0, acts.min(), acts.max())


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


class Commands:
    """The commanded accelerations of ``batch`` CPs, step by step: the decoding of their
    action values and the protocol's random actions (module docstring).

    With ``random_tau_s = 0`` a random action replaces the step's command by the drawn
    acceleration (the paper's). With ``random_tau_s > 0`` the drawn acceleration's
    deviation from the decoded one passes through :attr:`Actuation.random_order` lags of
    that time constant before it is added to the decoded command: the same impulse (the
    deviations sum to it, ``sum(e) dt = (drawn - decoded) dt``), spread over the time
    constant as a limb spreads a sudden motor command.
    """

    def __init__(
        self,
        actuation: Actuation,
        actions: ArrayLike,
        batch: int,
        dt: float = DT,
        random_actions: ArrayLike | None = None,
    ):
        self.actuation = actuation
        self.actions = np.asarray(actions, dtype=np.float64)
        #: The accelerations a random action draws from (default: :attr:`actions`; the
        #: validation's ``random_actions = "paper"`` gives the paper's nine, ``ACTIONS``).
        self.random_actions = (
            self.actions if random_actions is None else np.asarray(random_actions, float)
        )
        if self.random_actions.shape != self.actions.shape:
            raise CyberplayerError(
                f"random actions must be {self.actions.shape[0]} accelerations, "
                f"got {self.random_actions.shape}"
            )
        tau = actuation.random_tau_s
        self._gain = 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0
        #: The deviation of each lag stage from the decoded command ``(stages, batch)``.
        self.deviation = np.zeros((actuation.random_order if tau > 0 else 0, int(batch)))

    def reset(self) -> None:
        """No deviation left (a new trial)."""
        self.deviation[:] = 0.0

    def decode(self, q: ArrayLike) -> FloatArray:
        """The greedy command of each row of ``q`` ``(batch, n)``: the best action's
        acceleration (``"set"``) or the vertex (``"continuous"``)."""
        qa = np.atleast_2d(np.asarray(q, dtype=np.float64))
        if self.actuation.decoding == "set":
            return np.asarray(self.actions[np.argmax(qa, axis=1)], dtype=np.float64)
        if self.actuation.decoding == "regression":
            return regression_accelerations(qa, self.actions)
        return vertex_accelerations(qa, self.actions)

    def mix(self, decoded: FloatArray, explore: NDArray[np.bool_], drawn: FloatArray) -> FloatArray:
        """The commands: ``decoded``, the rows that ``explore`` taking the ``drawn``
        accelerations (replacing, or as a lagged deviation; class docstring)."""
        if not self.deviation.shape[0]:
            return np.where(explore, drawn, decoded)
        inp = np.where(explore, drawn - decoded, 0.0)
        for stage in self.deviation:
            stage += self._gain * (inp - stage)
            inp = stage
        return np.asarray(decoded + self.deviation[-1], dtype=np.float64)

    def __call__(
        self, q: ArrayLike, rng: np.random.Generator | None = None, epsilon: float = 0.0
    ) -> FloatArray:
        """The commands for action values ``q`` ``(batch, n)``, random with probability
        ``epsilon`` from the draws of :func:`~cyberplayer.policy.actions.epsilon_greedy`
        (so that the paper's actuation gives ``actions[epsilon_greedy(q, rng, epsilon)]``)."""
        qa = np.atleast_2d(np.asarray(q, dtype=np.float64))
        decoded = self.decode(qa)
        if float(epsilon) == 0.0:
            epsilon_greedy(qa[:, :1], None, epsilon)  # the range check, no draws
            explore = np.zeros(qa.shape[0], dtype=bool)
            return self.mix(decoded, explore, decoded)
        explore, idx = exploration_draws(qa.shape[0], self.actions.shape[0], rng, epsilon)
        return self.mix(decoded, explore, self.random_actions[idx])


class Actuator:
    """The plant between commanded and applied accelerations of ``batch`` CPs
    (:class:`Actuation`; module docstring). :meth:`apply` advances it by one step."""

    def __init__(self, actuation: Actuation, batch: int, dt: float = DT) -> None:
        self.actuation = actuation
        self._gain = 1.0 - math.exp(-dt / actuation.tau_s) if actuation.tau_s > 0 else 1.0
        self._max_change = actuation.jerk_limit * dt if actuation.jerk_limit > 0 else math.inf
        self._stages = actuation.order if actuation.tau_s > 0 else 1
        #: The state: each lag stage's output ``(order, batch)``, the last one applied.
        self.state = np.zeros((self._stages, int(batch)))

    @property
    def acceleration(self) -> FloatArray:
        """The acceleration applied at the last step, ``(batch,)`` (a view of the state)."""
        return self.state[-1]

    def reset(self) -> None:
        """Every CP at rest: every stage 0."""
        self.state[:] = 0.0

    def apply(self, command: ArrayLike) -> FloatArray:
        """The accelerations applied over this step for ``command`` ``(batch,)``; with no
        state (:attr:`Actuation.has_state` False) the command itself."""
        u = np.asarray(command, dtype=np.float64)
        if not self.actuation.has_state:
            return u
        before = self.state[-1].copy()
        inp = u.reshape(before.shape)
        for stage in self.state:
            stage += self._gain * (inp - stage)
            inp = stage
        a = self.state[-1]
        a[:] = before + np.clip(a - before, -self._max_change, self._max_change)
        return a.copy()
