"""The cyber player's observation: the one definition of its layout, size, bounds and scaling.

The environments' observation spaces (:mod:`cyberplayer.envs`), the engine's observations
(:func:`cyberplayer.game.engine.observe`), the learners' input scaling
(:mod:`cyberplayer.learn.dqn`), the exported models' input names
(:mod:`cyberplayer.learn.export`) and the policies' size checks all read this module.

Layout
------
A CP has ``N`` neighbour *slots* (``max_neighbours``; 3 for the published network). With
its own position ``x`` (units) and velocity ``v`` (units/s) and the slot states
``(y_k, v_k)``, ``k = 1 .. N``, the observation has ``4 N`` values: the slot states
interleaved, then the errors interleaved. A *signature-driven* CP (beyond the paper) has
:data:`SIGNATURE_INPUTS` more, its own motor-signature velocity seen a few samples ahead.
For ``k = 0 .. N - 1`` (slot ``k + 1``):

=============  ==============  ===========  ===========  =======  ========
index          name            min          max          unit     physical
=============  ==============  ===========  ===========  =======  ========
``2k``         ``y{k+1}``      -0.5         0.5          units    +-0.5
``2k + 1``     ``v{k+1}``      -inf         inf          units/s  +-2
``2N + 2k``    ``x-y{k+1}``    -1           1            units    +-1
``2N + 2k+1``  ``v-v{k+1}``    -inf         inf          units/s  +-4
``4N``         ``sigma_v``     -inf         inf          units/s  +-2
=============  ==============  ===========  ===========  =======  ========

(the last row only for a signature-driven CP). "min" and "max" are the bounds of the
Gymnasium ``Box`` (:func:`bounds`): positions lie on the track [-0.5, 0.5], so position
errors in [-1, 1]; velocities are not bounded. "physical" is the range that the
``"physical"`` input scaling (:func:`scaling_range`) maps to [-1, 1].

Ghost slots
-----------
Real neighbours fill the first slots in player order; the remaining slots are *ghosts*
holding the CP's own ``(x, v)``, so that their errors are 0 (the original's convention:
a CP with fewer neighbours than slots sees copies of itself). The order matters: the
published network breaks when fed the paper's grouped order ``(y1, y2, y3, v1, v2, ...)``.

Input scaling
-------------
Before the first layer a network maps each input by a min-max scaling sending
``[xmin, xmax]`` to ``[-1, 1]`` (:data:`INPUT_SCALINGS`): ``"unit"`` uses ``[0, 1]`` for
every input (the published network's stored settings look fitted to random data in
[0, 1], docs/original.md); ``"physical"`` the ranges of the table's last column.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import X_MAX, X_MIN
from cyberplayer.core.errors import CyberplayerError

__all__ = [
    "ERROR_FIELDS",
    "INPUT_SCALINGS",
    "SIGNATURE_FIELD",
    "SIGNATURE_INPUTS",
    "SLOT_FIELDS",
    "STATE_FIELDS",
    "Field",
    "bounds",
    "build_observation",
    "check_neighbour_slots",
    "check_observation",
    "columns",
    "input_names",
    "layout",
    "observation_size",
    "scaling_range",
    "signature_inputs",
]


@dataclass(frozen=True)
class Field:
    """One kind of observation value: a name (numbered by slot), its bounds, its unit."""

    #: Name; a slot's value is the name followed by the slot number (``y1``, ``x-y2``).
    name: str
    #: Bounds of the value (the Gymnasium ``Box``).
    low: float
    high: float
    #: ``units`` (positions) or ``units/s`` (velocities).
    unit: str
    #: The ``"physical"`` scaling maps ``[-span, span]`` to ``[-1, 1]``.
    span: float
    #: What the value is.
    meaning: str


_INF = float("inf")
#: A slot's state, ``(y_k, v_k)``: the first ``2 N`` values, slot after slot.
STATE_FIELDS: tuple[Field, Field] = (
    Field("y", X_MIN, X_MAX, "units", 0.5, "neighbour position"),
    Field("v", -_INF, _INF, "units/s", 2.0, "neighbour velocity"),
)
#: A slot's error, ``(x - y_k, v - v_k)``: the next ``2 N`` values, slot after slot.
ERROR_FIELDS: tuple[Field, Field] = (
    Field("x-y", X_MIN - X_MAX, X_MAX - X_MIN, "units", 1.0, "own minus neighbour position"),
    Field("v-v", -_INF, _INF, "units/s", 4.0, "own minus neighbour velocity"),
)
#: The fields of one slot, in the order of their blocks.
SLOT_FIELDS: tuple[Field, ...] = STATE_FIELDS + ERROR_FIELDS
#: The signature input of a signature-driven CP, after the ``4 N`` slot values.
SIGNATURE_FIELD = Field("sigma_v", -_INF, _INF, "units/s", 2.0, "own signature velocity ahead")
#: How many inputs a signature-driven CP has beyond the ``4 N`` slot values.
SIGNATURE_INPUTS = 1
#: The input scalings a network may be trained with (module docstring).
INPUT_SCALINGS: tuple[str, ...] = ("unit", "physical")


def check_neighbour_slots(max_neighbours: int) -> int:
    """``max_neighbours`` as an int, or one clear error if it is not a whole number >= 1."""
    if isinstance(max_neighbours, bool) or not isinstance(max_neighbours, int | np.integer):
        raise CyberplayerError(
            f"number of neighbour slots must be an integer, got {max_neighbours!r}"
        )
    if max_neighbours < 1:
        raise CyberplayerError(
            f"number of neighbour slots must be at least 1, got {max_neighbours}"
        )
    return int(max_neighbours)


def signature_inputs(enabled: bool) -> int:
    """The number of signature inputs of a CP with (``True``) or without the signature."""
    return SIGNATURE_INPUTS if enabled else 0


def observation_size(max_neighbours: int, signature_inputs: int = 0) -> int:
    """Length ``4 N`` (+ the signature inputs) of the observation for ``N`` neighbour slots.

    Parameters
    ----------
    max_neighbours : int
        Number of neighbour slots ``N`` (at least 1).
    signature_inputs : int
        0, or :data:`SIGNATURE_INPUTS` for a signature-driven CP.

    Examples
    --------
    >>> observation_size(3), observation_size(3, SIGNATURE_INPUTS)
    (12, 13)
    """
    return len(SLOT_FIELDS) * check_neighbour_slots(max_neighbours) + int(signature_inputs)


def layout(max_neighbours: int, signature_inputs: int = 0) -> list[tuple[str, Field]]:
    """``(name, field)`` of every observation value, in order (the module's table).

    Examples
    --------
    >>> [name for name, _ in layout(2, 1)]
    ['y1', 'v1', 'y2', 'v2', 'x-y1', 'v-v1', 'x-y2', 'v-v2', 'sigma_v']
    """
    slots = range(1, check_neighbour_slots(max_neighbours) + 1)
    out = [
        (f"{f.name}{k}", f) for block in (STATE_FIELDS, ERROR_FIELDS) for k in slots for f in block
    ]
    return out + [(SIGNATURE_FIELD.name, SIGNATURE_FIELD)] * int(signature_inputs)


def input_names(max_neighbours: int, signature_inputs: int = 0) -> list[str]:
    """The name of every observation value, in order (``y1, v1, ..., x-y1, ..., sigma_v``)."""
    return [name for name, _ in layout(max_neighbours, signature_inputs)]


def columns(name: str, max_neighbours: int) -> slice:
    """The columns of one slot field over all slots, or of the signature input.

    Examples
    --------
    >>> columns("x-y", 3), columns("sigma_v", 3)
    (slice(6, 12, 2), slice(12, 13, None))
    """
    n = check_neighbour_slots(max_neighbours)
    if name == SIGNATURE_FIELD.name:
        return slice(observation_size(n), observation_size(n) + SIGNATURE_INPUTS)
    for start, block in ((0, STATE_FIELDS), (len(STATE_FIELDS) * n, ERROR_FIELDS)):
        for j, f in enumerate(block):
            if f.name == name:
                return slice(start + j, start + len(block) * n, len(block))
    known = [f.name for f in SLOT_FIELDS] + [SIGNATURE_FIELD.name]
    raise CyberplayerError(f"unknown observation field {name!r}; choose one of {', '.join(known)}")


def bounds(
    max_neighbours: int, signature_inputs: int = 0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The ``(low, high)`` bounds of every value: the observation space's ``Box``."""
    fields = [f for _, f in layout(max_neighbours, signature_inputs)]
    return np.array([f.low for f in fields]), np.array([f.high for f in fields])


def scaling_range(
    kind: str, max_neighbours: int, signature_inputs: int = 0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(xmin, xmax)`` per input that the input scaling ``kind`` maps to ``[-1, 1]``.

    Examples
    --------
    >>> [a.tolist() for a in scaling_range("physical", 1)]
    [[-0.5, -2.0, -1.0, -4.0], [0.5, 2.0, 1.0, 4.0]]
    """
    fields = [f for _, f in layout(max_neighbours, signature_inputs)]
    if kind == "unit":
        return np.zeros(len(fields)), np.ones(len(fields))
    if kind == "physical":
        span = np.array([f.span for f in fields])
        return -span, span
    raise CyberplayerError(
        f"unknown input scaling {kind!r}; choose one of {', '.join(INPUT_SCALINGS)}"
    )


def build_observation(
    x: ArrayLike,
    v: ArrayLike,
    y: ArrayLike,
    vy: ArrayLike,
    mask: ArrayLike | None = None,
    sigma: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Assemble CP observations: slot states interleaved, then errors interleaved.

    Parameters
    ----------
    x, v : array_like, shape (B,) or ()
        The CP's own position (units) and velocity (units/s).
    y, vy : array_like, shape (B, N) or (N,)
        Neighbour slot positions (units) and velocities (units/s).
    mask : array_like of bool, shape (B, N) or (N,), optional
        ``True`` for real neighbours. Slots where it is ``False`` are ghosts and take the
        CP's own ``(x, v)`` whatever ``y, vy`` hold there. Default: every slot is real.
    sigma : array_like, shape (B,) or (), optional
        A signature-driven CP's signature input, appended as the last value.

    Returns
    -------
    ndarray of float64, shape (B, 4N [+ 1]), or (4N [+ 1],) for scalar ``x``
        ``(y1, v1, ..., yN, vN, x - y1, v - v1, ..., x - yN, v - vN [, sigma_v])`` per row.

    Examples
    --------
    One real neighbour at (0.2, 1.0) and two ghosts for a CP at (0.1, 0.5):

    >>> build_observation(0.1, 0.5, [0.2, 9.0, 9.0], [1.0, 9.0, 9.0],
    ...                   [True, False, False]).round(3).tolist()
    [0.2, 1.0, 0.1, 0.5, 0.1, 0.5, -0.1, -0.5, 0.0, 0.0, 0.0, 0.0]
    """
    xa = np.asarray(x, dtype=np.float64)
    va = np.asarray(v, dtype=np.float64)
    single = xa.ndim == 0
    xa = xa.reshape(-1)
    va = va.reshape(-1)
    ya = np.asarray(y, dtype=np.float64)
    vya = np.asarray(vy, dtype=np.float64)
    if single:
        ya = ya.reshape(1, -1)
        vya = vya.reshape(1, -1)
    if ya.ndim != 2 or vya.shape != ya.shape or va.shape != xa.shape or ya.shape[0] != xa.shape[0]:
        raise CyberplayerError(
            "build_observation needs x, v of shape (B,) and y, vy of shape (B, N), got "
            f"{np.shape(x)}, {np.shape(v)}, {np.shape(y)}, {np.shape(vy)}"
        )
    batch, n_slots = ya.shape
    real = np.ones(ya.shape, bool) if mask is None else np.asarray(mask, bool).reshape(ya.shape)
    size = observation_size(n_slots)
    sa = None
    if sigma is not None:
        sa = np.asarray(sigma, dtype=np.float64).reshape(-1, SIGNATURE_INPUTS)
        if sa.shape[0] != batch:
            raise CyberplayerError(
                f"build_observation needs one signature input per row ({batch}), got {sa.shape[0]}"
            )
    obs = np.empty((batch, size + (0 if sa is None else SIGNATURE_INPUTS)), dtype=np.float64)
    _assemble(xa, va, ya, vya, real, obs)  # the first 4N columns
    if sa is not None:
        obs[:, size:] = sa
    return obs[0] if single else obs


@numba.njit(cache=True)
def _assemble(x, v, y, vy, real, obs):
    # The layout of the module's table, row by row (one compiled loop: the observation is
    # built at every step of training and play, where NumPy's per-call cost dominated).
    batch, n_slots = y.shape
    half = 2 * n_slots
    for b in range(batch):
        for k in range(n_slots):
            yk = y[b, k] if real[b, k] else x[b]
            vk = vy[b, k] if real[b, k] else v[b]
            obs[b, 2 * k] = yk
            obs[b, 2 * k + 1] = vk
            obs[b, half + 2 * k] = x[b] - yk
            obs[b, half + 2 * k + 1] = v[b] - vk


def check_observation(
    obs: ArrayLike, max_neighbours: int, signature_inputs: int = 0
) -> NDArray[np.float64]:
    """Return ``obs`` as a float64 ``(batch, 4N [+ 1])`` array, or raise a clear error.

    Parameters
    ----------
    obs : array_like, shape (batch, 4N) or (4N,)
        Observations laid out as in :func:`build_observation`.
    max_neighbours : int
        Number of neighbour slots ``N`` the policy expects.
    signature_inputs : int
        Extra inputs after the ``4N`` neighbour values (the CP's own motor-signature
        velocity for a signature-driven CP; 0 for the paper's CP).

    Raises
    ------
    CyberplayerError
        When the last axis is not ``4N`` long, the array has more than 2 axes, or a value
        is not finite.

    Examples
    --------
    >>> check_observation(np.zeros(12), 3).shape
    (1, 12)
    """
    arr = np.asarray(obs, dtype=np.float64)
    size = observation_size(max_neighbours, signature_inputs)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] != size:
        k = arr.shape[-1] if arr.ndim else 1
        extra = f" + {signature_inputs} signature input(s)" if signature_inputs else ""
        raise CyberplayerError(
            f"observation has {k} values but this policy expects 4N{extra} = {size} "
            f"(N = {max_neighbours} neighbours)"
            + ("" if arr.ndim <= 2 else f"; shape {arr.shape} has more than 2 axes")
        )
    if not np.isfinite(arr).all():
        raise CyberplayerError("observation contains NaN or infinite values")
    return arr
