"""What a cyber player is to the rest of the package: the :class:`Policy` protocol and
:func:`check_policy`, which tries an object against it."""

from __future__ import annotations

from typing import Any, Protocol, cast, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy.actions import ACTIONS, action_scale
from cyberplayer.policy.observation import SIGNATURE_INPUTS, observation_size

__all__ = ["POLICY_MEMBERS", "Policy", "check_policy"]


@runtime_checkable
class Policy(Protocol):
    """What the simulator, the environments and the live server need from a cyber player.

    Implementations map observations laid out as :mod:`cyberplayer.policy.observation`
    defines (:func:`~cyberplayer.policy.observation.build_observation`) to one value
    per action of :data:`ACTIONS` (or of their own ``actions``).
    """

    @property
    def max_neighbours(self) -> int:
        """Number of neighbour slots ``N``; observations have ``4 N`` values (+ signature)."""
        ...

    @property
    def signature_inputs(self) -> int:
        """Inputs after the ``4 N`` neighbour values: 1 for a signature-driven CP, else 0."""
        ...

    @property
    def signature_lead(self) -> int:
        """Samples ahead at which a signature-driven CP sees its own signature (0 if none)."""
        ...

    @property
    def metadata(self) -> dict[str, Any]:
        """What the policy's file says about it (training configuration, provenance)."""
        ...

    @property
    def actions(self) -> NDArray[np.float64]:
        """Acceleration of each action index, units/s^2, shape ``(n_actions,)``."""
        ...

    def q_values(self, obs: ArrayLike) -> NDArray[np.float64]:
        """Action values, shape ``(batch, n_actions)`` float64, for ``obs`` of shape
        ``(batch, 4N)`` or ``(4N,)`` (a batch of one); a wrong size raises
        :class:`~cyberplayer.core.errors.CyberplayerError`."""
        ...

    def act(
        self, obs: ArrayLike, rng: np.random.Generator | None = None, epsilon: float = 0.0
    ) -> NDArray[np.intp]:
        """Action indices, shape ``(batch,)``, epsilon-greedy as :func:`epsilon_greedy`."""
        ...

    def describe(self) -> dict[str, Any]:
        """JSON-ready metadata (kind, sizes, source) to store next to results."""
        ...


#: What :func:`check_policy` requires: the members of :class:`Policy`.
POLICY_MEMBERS = (
    "max_neighbours",
    "signature_inputs",
    "signature_lead",
    "metadata",
    "actions",
    "q_values",
    "act",
    "describe",
)


def _first_line(exc: BaseException) -> str:
    """``TypeName: first line of the message`` (at most 160 characters of it)."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:160]}" if text else type(exc).__name__


def _check_members(obj: Any, where: str) -> None:
    """The members of :class:`Policy` are there, with usable values (one line if not)."""
    try:
        missing = [m for m in POLICY_MEMBERS if not hasattr(obj, m)]
        missing += [
            m for m in POLICY_MEMBERS[-3:] if m not in missing and not callable(getattr(obj, m))
        ]
    except Exception as exc:  # a property of the object raised
        raise CyberplayerError(
            f"{where}: reading its members failed ({_first_line(exc)})"
        ) from None
    if missing:
        raise CyberplayerError(
            f"{where}: {type(obj).__name__!r} object is not a cyberplayer Policy (missing or not "
            f"callable: {', '.join(missing)}; see cyberplayer.policy.Policy)"
        )
    n, sig, lead = obj.max_neighbours, obj.signature_inputs, obj.signature_lead
    for name, value, low, high in (
        ("max_neighbours", n, 1, 1024),
        ("signature_inputs", sig, 0, SIGNATURE_INPUTS),
        ("signature_lead", lead, 0, 20_000),
    ):
        if (
            isinstance(value, bool)
            or not isinstance(value, int | np.integer)
            or not (low <= value <= high)
        ):
            raise CyberplayerError(
                f"{where}: {name} must be a whole number in {low}..{high} "
                f"(see cyberplayer.policy.Policy), got {value!r}"
            )
    action_scale(obj.actions, where)
    if not isinstance(obj.metadata, dict):
        raise CyberplayerError(
            f"{where}: metadata must be a dict, not {type(obj.metadata).__name__}"
        )


def check_policy(obj: Any, where: str = "policy") -> Policy:
    """Return ``obj`` if it implements :class:`Policy` usably, else raise a one-line error.

    Checks the members and their values (``max_neighbours >= 1``, ``signature_inputs`` 0 or
    1, ``signature_lead >= 0``, ``actions`` the game's :data:`ACTIONS` times a scale,
    :func:`action_scale`), then calls ``q_values``, ``act`` (with a generator and ``epsilon``) and
    ``describe`` once on two all-zero observations (a CP at rest among resting neighbours):
    ``(2, 9)`` finite Q-values, two action indices in 0..8, a JSON-ready dict.

    Raises
    ------
    CyberplayerError
        Naming ``where`` and what is wrong.
    """
    import json

    from cyberplayer.io.files import _jsonable

    _check_members(obj, where)
    obs = np.zeros((2, observation_size(obj.max_neighbours, int(obj.signature_inputs))))
    step = "q_values"
    try:
        q = np.asarray(obj.q_values(obs), dtype=float)
        step = "act"
        a = np.asarray(obj.act(obs, rng=np.random.default_rng(0), epsilon=0.5))
        step = "describe"
        info = obj.describe()
        json.dumps(_jsonable(info), allow_nan=False)
    except Exception as exc:
        raise CyberplayerError(
            f"{where}: {step}() failed on observations of shape {obs.shape} ({_first_line(exc)})"
        ) from None
    n = ACTIONS.size
    if q.shape != (2, n) or not np.isfinite(q).all():
        raise CyberplayerError(
            f"{where}: q_values of 2 observations must be finite, shape "
            f"(2, {n}); got shape {q.shape}"
        )
    if a.shape != (2,) or a.dtype.kind not in "iu" or not ((a >= 0) & (a < n)).all():
        raise CyberplayerError(
            f"{where}: act of 2 observations must return 2 action indices "
            f"in 0..{n - 1}, got {a.tolist()!r}"
        )
    if not isinstance(info, dict):
        raise CyberplayerError(f"{where}: describe() must return a dict, not {type(info).__name__}")
    return cast(Policy, obj)
