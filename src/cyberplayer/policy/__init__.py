"""The cyber player's policy interface: observation layout, action set, epsilon-greedy choice.

This module is NumPy only, so that the simulator, the live server and the MATLAB importer
(:mod:`cyberplayer.policy.interop`) can run a trained cyber player (CP) without PyTorch. Learning
code (PyTorch) implements :class:`Policy` on top of its own networks, or exports its
weights into an :class:`MLPPolicy`.

Action space
------------
Nine accelerations (units/s^2) indexed 0..8 (docs/original.md, "Cyber player")::

    index          0    1    2     3    4    5    6    7    8
    acceleration  -4   -2   -1  -0.5    0  0.5    1    2    4

Observation space
-----------------
For ``N`` neighbour slots the observation has ``4 N`` values (12 for the published
``N = 3`` network). With the CP's own position ``x`` (units) and velocity ``v``
(units/s) and neighbour slot states ``(y_k, v_k)``:

============  ===========  ===========  =======
index         value        range        unit
============  ===========  ===========  =======
2k            y_{k+1}      [-0.5, 0.5]  units
2k + 1        v_{k+1}      unbounded    units/s
2N + 2k       x - y_{k+1}  [-1, 1]      units
2N + 2k + 1   v - v_{k+1}  unbounded    units/s
============  ===========  ===========  =======

for ``k = 0 .. N - 1``: the neighbour states interleaved, then the errors interleaved.
Real neighbours fill the slots in player order; the remaining slots are *ghosts* holding
the CP's own ``(x, v)``, so their errors are 0. The order matters: the published network
breaks when fed the paper's grouped order ``(y1, y2, y3, v1, v2, v3, ...)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, cast, runtime_checkable

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.errors import CyberplayerError

__all__ = [
    "ACTIONS",
    "ACTION_SCALE_RANGE",
    "MLPPolicy",
    "MinMaxScaling",
    "Policy",
    "action_scale",
    "action_set",
    "build_observation",
    "check_observation",
    "check_policy",
    "epsilon_greedy",
    "observation_size",
    "policy_from_spec",
]

#: The CP's accelerations (units/s^2): a maximum of 4 and its halves, quarters, eighths.
ACTIONS: NDArray[np.float64] = np.array([-4, -2, -1, -0.5, 0, 0.5, 1, 2, 4], float)
ACTIONS.setflags(write=False)
#: Scales a CP's action set may have: ``scale * ACTIONS`` (1 is the paper's set).
ACTION_SCALE_RANGE: tuple[float, float] = (0.25, 16.0)


def action_set(scale: float = 1.0) -> NDArray[np.float64]:
    """The nine accelerations ``scale * ACTIONS`` (read-only); a CP for a fast mover needs
    more than the paper's maximum of 4 (``DQNConfig.action_range``).

    >>> action_set(2.5).tolist()
    [-10.0, -5.0, -2.5, -1.25, 0.0, 1.25, 2.5, 5.0, 10.0]
    """
    lo, hi = ACTION_SCALE_RANGE
    if isinstance(scale, bool) or not (isinstance(scale, int | float) and lo <= scale <= hi):
        raise CyberplayerError(f"action scale must be a number in [{lo:g}, {hi:g}], got {scale!r}")
    if scale == 1.0:
        return ACTIONS
    out = np.asarray(ACTIONS * float(scale), dtype=np.float64)
    out.setflags(write=False)
    return out


def action_scale(actions: ArrayLike, where: str = "actions") -> float:
    """The scale ``s`` of an action set ``s * ACTIONS``; anything else raises one line.

    >>> action_scale([-8, -4, -2, -1, 0, 1, 2, 4, 8])
    2.0
    """
    try:
        a = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError):
        a = np.zeros(0)
    lo, hi = ACTION_SCALE_RANGE
    scale = float(a[-1] / ACTIONS[-1]) if a.shape == ACTIONS.shape else float("nan")
    if not (lo <= scale <= hi) or not np.allclose(a, scale * ACTIONS, rtol=1e-9, atol=0.0):
        raise CyberplayerError(
            f"{where}: actions must be the game's {ACTIONS.tolist()} units/s^2 "
            f"times a scale in [{lo:g}, {hi:g}] (the action set s * ACTIONS), "
            f"got {np.ravel(a).tolist()}"
        )
    return scale


def observation_size(max_neighbours: int) -> int:
    """Length ``4 N`` of the observation for ``N`` neighbour slots.

    Parameters
    ----------
    max_neighbours : int
        Number of neighbour slots ``N`` (at least 1).

    Returns
    -------
    int
        ``4 * max_neighbours``: ``N`` (position, velocity) pairs, then ``N`` error pairs.

    Examples
    --------
    >>> observation_size(3)
    12
    """
    if isinstance(max_neighbours, bool) or not isinstance(max_neighbours, int | np.integer):
        raise CyberplayerError(
            f"number of neighbour slots must be an integer, got {max_neighbours!r}"
        )
    if max_neighbours < 1:
        raise CyberplayerError(
            f"number of neighbour slots must be at least 1, got {max_neighbours}"
        )
    return 4 * int(max_neighbours)


def build_observation(
    x: ArrayLike,
    v: ArrayLike,
    y: ArrayLike,
    vy: ArrayLike,
    mask: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Assemble CP observations: neighbour states interleaved, then errors interleaved.

    Parameters
    ----------
    x, v : array_like, shape (B,) or ()
        The CP's own position (units) and velocity (units/s).
    y, vy : array_like, shape (B, N) or (N,)
        Neighbour slot positions (units) and velocities (units/s).
    mask : array_like of bool, shape (B, N) or (N,), optional
        ``True`` for real neighbours. Slots where it is ``False`` are ghosts and take the
        CP's own ``(x, v)`` whatever ``y, vy`` hold there. Default: every slot is real.

    Returns
    -------
    ndarray of float64, shape (B, 4N), or (4N,) for scalar ``x``
        ``(y1, v1, ..., yN, vN, x - y1, v - v1, ..., x - yN, v - vN)`` per row.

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
    obs = np.empty((batch, 4 * n_slots), dtype=np.float64)
    _assemble(xa, va, ya, vya, real, obs)
    return obs[0] if single else obs


@numba.njit(cache=True)
def _assemble(x, v, y, vy, real, obs):
    # The layout of build_observation, row by row (one compiled loop: the observation is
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
    """Return ``obs`` as a float64 ``(batch, 4N)`` array, or raise a clear error.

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
    size = 4 * max_neighbours + signature_inputs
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


def epsilon_greedy(
    q: ArrayLike, rng: np.random.Generator | None = None, epsilon: float = 0.0
) -> NDArray[np.intp]:
    """Choose action indices from Q-values, exploring with probability ``epsilon``.

    Parameters
    ----------
    q : array_like, shape (batch, n_actions)
        Action values.
    rng : numpy.random.Generator, optional
        Source of the exploration draws; required when ``epsilon > 0``.
    epsilon : float
        Probability in [0, 1] that a row takes an action drawn uniformly from all
        ``n_actions`` (possibly the greedy one) instead of the greedy action.

    Returns
    -------
    ndarray of intp, shape (batch,)
        Greedy actions are ``argmax`` over the row, ties going to the lowest index.

    Notes
    -----
    With ``epsilon > 0`` each call draws ``batch`` uniforms (explore or not), then
    ``batch`` integers (the random actions), whatever the outcome, so that a seeded
    generator gives the same stream for the same sequence of calls. ``epsilon = 0``
    draws nothing.

    Examples
    --------
    >>> epsilon_greedy([[1.0, 3.0, 3.0], [0.0, 0.0, -1.0]]).tolist()
    [1, 0]
    """
    qa = np.asarray(q, dtype=np.float64)
    if qa.ndim != 2 or qa.shape[1] == 0:
        raise CyberplayerError(f"Q-values must have shape (batch, n_actions), got {qa.shape}")
    eps = float(epsilon)
    if not 0.0 <= eps <= 1.0:
        raise CyberplayerError(f"epsilon must be in [0, 1], got {epsilon!r}")
    greedy = np.argmax(qa, axis=1)
    if eps == 0.0:
        return greedy
    if rng is None:
        raise CyberplayerError(
            f"epsilon = {eps} > 0 needs a numpy.random.Generator (rng) for exploration"
        )
    explore = rng.random(qa.shape[0]) < eps
    random_action = rng.integers(0, qa.shape[1], size=qa.shape[0])
    return np.where(explore, random_action, greedy)


@runtime_checkable
class Policy(Protocol):
    """What the simulator, the environments and the live server need from a cyber player.

    Implementations map observations laid out by :func:`build_observation` to one value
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
        ("signature_inputs", sig, 0, 1),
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
    obs = np.zeros((2, 4 * int(obj.max_neighbours) + int(obj.signature_inputs)))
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


def policy_from_spec(spec: str) -> Policy:
    """The policy named by ``module:attribute``: a :class:`Policy` object, or a class or
    zero-argument function returning one (called once), checked by :func:`check_policy`.

    The module is imported by name, the current folder searched first (as ``python -m``
    does); ``attribute`` may be dotted (``module:Class.create``).

    Raises
    ------
    CyberplayerError
        One line: a malformed spec, a module that cannot be imported (or fails while
        importing), a missing attribute, a factory that fails, an object that is not a
        usable Policy.

    Examples
    --------
    >>> policy_from_spec("cyberplayer.policy:ACTIONS")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    cyberplayer.core.errors.CyberplayerError: cyberplayer.policy:ACTIONS: 'ndarray' object ...
    """
    import importlib
    import inspect
    import os
    import sys

    module_name, _, attr = (part.strip() for part in spec.partition(":"))
    if not module_name or not attr:
        raise CyberplayerError(
            f"a policy is named module:attribute (e.g. sb3_policy:make_policy), got {spec!r}"
        )
    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        obj: Any = importlib.import_module(module_name)
    except (Exception, SystemExit) as exc:  # ImportError, or whatever the module raises
        verb = "cannot import" if isinstance(exc, ImportError) else "error while importing"
        raise CyberplayerError(
            f"{spec}: {verb} module {module_name!r} ({_first_line(exc)})"
        ) from None
    parts = attr.split(".")
    for k, part in enumerate(parts):
        if not hasattr(obj, part):
            owner = ":".join([module_name, ".".join(parts[:k])]) if k else module_name
            raise CyberplayerError(f"{spec}: {owner!r} has no attribute {part!r}")
        obj = getattr(obj, part)
    if inspect.isclass(obj) or (callable(obj) and not isinstance(obj, Policy)):
        try:
            obj = obj()
        except (Exception, SystemExit) as exc:  # a plugin's sys.exit() is its failure too
            raise CyberplayerError(
                f"{spec}: the policy factory {attr}() failed ({_first_line(exc)})"
            ) from None
    return check_policy(obj, spec)


@dataclass(frozen=True, eq=False)
class MinMaxScaling:
    """Per-element affine map of MATLAB's ``mapminmax`` (no clipping).

    Forward (:meth:`apply`): ``y = (x - xoffset) * gain + ymin``; reverse
    (:meth:`reverse`): ``x = (y - ymin) / gain + xoffset``. MATLAB fits it as
    ``xoffset = xmin``, ``gain = (ymax - ymin) / (xmax - xmin)`` so that ``[xmin, xmax]``
    maps to ``[ymin, ymax]``, but values outside ``[xmin, xmax]`` map outside
    ``[ymin, ymax]`` and are *not* clipped.

    Examples
    --------
    >>> s = MinMaxScaling.from_range([0.0, 1.0], [2.0, 3.0])
    >>> s.apply([2.0, 5.0]).tolist(), s.reverse([1.0, -1.0]).tolist()
    ([1.0, 3.0], [2.0, 1.0])
    """

    #: Offset subtracted first (MATLAB ``xoffset``), shape ``(n,)``.
    xoffset: NDArray[np.float64]
    #: Gain (MATLAB ``gain``), non-zero, shape ``(n,)``.
    gain: NDArray[np.float64]
    #: Lower end of the scaled range (MATLAB ``ymin``, -1 by default).
    ymin: float = -1.0

    def __post_init__(self) -> None:
        off = _frozen_vector(self.xoffset, "xoffset")
        gain = _frozen_vector(self.gain, "gain")
        if off.shape != gain.shape:
            raise CyberplayerError(
                f"mapminmax xoffset and gain differ in length: {off.shape[0]} and {gain.shape[0]}"
            )
        if np.any(gain == 0.0):
            raise CyberplayerError("mapminmax gain has zero entries")
        ymin = float(self.ymin)
        if not np.isfinite(ymin):
            raise CyberplayerError(f"mapminmax ymin must be finite, got {self.ymin!r}")
        object.__setattr__(self, "xoffset", off)
        object.__setattr__(self, "gain", gain)
        object.__setattr__(self, "ymin", ymin)

    @classmethod
    def from_range(
        cls, xmin: ArrayLike, xmax: ArrayLike, ymin: float = -1.0, ymax: float = 1.0
    ) -> MinMaxScaling:
        """The map sending ``[xmin, xmax]`` to ``[ymin, ymax]`` element by element."""
        lo = np.asarray(xmin, dtype=np.float64)
        hi = np.asarray(xmax, dtype=np.float64)
        return cls(xoffset=lo, gain=(ymax - ymin) / (hi - lo), ymin=ymin)

    @property
    def size(self) -> int:
        """Number of elements ``n``."""
        return int(self.xoffset.shape[0])

    def apply(self, x: ArrayLike) -> NDArray[np.float64]:
        """``(x - xoffset) * gain + ymin`` along the last axis."""
        out = np.subtract(x, self.xoffset)
        out *= self.gain
        out += self.ymin
        return out

    def reverse(self, y: ArrayLike) -> NDArray[np.float64]:
        """``(y - ymin) / gain + xoffset`` along the last axis."""
        out = np.subtract(y, self.ymin, dtype=np.float64)
        out /= self.gain
        out += self.xoffset
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready ``{"xoffset": [...], "gain": [...], "ymin": float}``."""
        return {"xoffset": self.xoffset.tolist(), "gain": self.gain.tolist(), "ymin": self.ymin}


@dataclass(frozen=True, eq=False)
class MLPPolicy:
    """A multilayer perceptron Q-network evaluated with NumPy.

    Hidden layers ``h_k = tanh(W_k h_{k-1} + b_k)``, linear output layer, optional
    min-max scaling of the input before the first layer and un-scaling of the output
    after the last. This is MATLAB's shallow ``network`` with ``tansig`` hidden layers,
    ``purelin`` output and ``mapminmax`` processing, and any trained network whose
    weights are exported to arrays.

    Parameters
    ----------
    weights : sequence of ndarray
        ``W_k`` of shape ``(out_k, in_k)``, ``in_1 = 4 N``, ``in_{k+1} = out_k``,
        ``out_last = len(actions)``.
    biases : sequence of ndarray
        ``b_k`` of shape ``(out_k,)``.
    max_neighbours : int
        Number of neighbour slots ``N``.
    actions : ndarray, optional
        Acceleration of each output, units/s^2 (default :data:`ACTIONS`).
    input_scaling, output_scaling : MinMaxScaling, optional
        Applied (``apply``) to the ``4 N`` inputs and reversed (``reverse``) on the outputs.
    name : str
        Short label for logs and result files.
    metadata : dict
        JSON-ready facts about the source (file, training), copied into :meth:`describe`.

    Notes
    -----
    With ``s`` the scaled input and ``L`` layers::

        s   = (obs - xoffset_in) * gain_in + ymin_in
        h_0 = s,   h_k = tanh(W_k h_{k-1} + b_k)   (k < L),   z = W_L h_{L-1} + b_L
        Q   = (z - ymin_out) / gain_out + xoffset_out

    MATLAB's ``tansig(n) = 2 / (1 + exp(-2 n)) - 1`` equals ``tanh(n)`` up to rounding.

    Examples
    --------
    A single linear layer copying the first neighbour's position into every action value
    except the last, which gets its velocity:

    >>> W = np.zeros((9, 4)); W[:8, 0] = 1.0; W[8, 1] = 1.0
    >>> p = MLPPolicy([W], [np.zeros(9)], max_neighbours=1)
    >>> p.q_values([0.2, 0.5, 0.0, 0.0]).round(2).tolist()
    [[0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.5]]
    >>> p.act([0.2, 0.5, 0.0, 0.0]).tolist(), float(p.actions[8])
    ([8], 4.0)
    """

    weights: Sequence[NDArray[np.float64]]
    biases: Sequence[NDArray[np.float64]]
    max_neighbours: int
    actions: NDArray[np.float64] = field(default_factory=lambda: ACTIONS)
    input_scaling: MinMaxScaling | None = None
    output_scaling: MinMaxScaling | None = None
    name: str = "mlp"
    metadata: dict[str, Any] = field(default_factory=dict)
    #: Extra inputs after the ``4N`` neighbour values: 1 for a signature-driven CP (its own
    #: motor-signature velocity, beyond the paper), 0 for the paper's CP.
    signature_inputs: int = 0

    def __post_init__(self) -> None:
        size = observation_size(self.max_neighbours) + int(self.signature_inputs)
        actions = _frozen_vector(self.actions, "actions")
        if len(self.weights) == 0 or len(self.weights) != len(self.biases):
            raise CyberplayerError(
                f"an MLP needs as many bias vectors as weight matrices (at least one), "
                f"got {len(self.weights)} and {len(self.biases)}"
            )
        weights: list[NDArray[np.float64]] = []
        biases: list[NDArray[np.float64]] = []
        n_in = size
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True), start=1):
            wa = np.array(w, dtype=np.float64, order="C")
            ba = np.array(b, dtype=np.float64).reshape(-1)
            if wa.ndim != 2 or wa.shape[1] != n_in:
                raise CyberplayerError(
                    f"layer {k} weights have shape {wa.shape} but need (out, {n_in})"
                )
            if ba.shape != (wa.shape[0],):
                raise CyberplayerError(
                    f"layer {k} bias has {ba.size} values but the layer has {wa.shape[0]} neurons"
                )
            if not (np.isfinite(wa).all() and np.isfinite(ba).all()):
                raise CyberplayerError(f"layer {k} has NaN or infinite weights or biases")
            wa.setflags(write=False)
            ba.setflags(write=False)
            weights.append(wa)
            biases.append(ba)
            n_in = wa.shape[0]
        if n_in != actions.shape[0]:
            raise CyberplayerError(
                f"the network has {n_in} outputs but there are {actions.shape[0]} actions"
            )
        if self.input_scaling is not None and self.input_scaling.size != size:
            raise CyberplayerError(
                f"input scaling has {self.input_scaling.size} elements but the input has {size}"
            )
        if self.output_scaling is not None and self.output_scaling.size != n_in:
            raise CyberplayerError(
                f"output scaling has {self.output_scaling.size} elements "
                f"but the network has {n_in} outputs"
            )
        object.__setattr__(self, "max_neighbours", int(self.max_neighbours))
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "weights", tuple(weights))
        object.__setattr__(self, "biases", tuple(biases))
        object.__setattr__(self, "metadata", dict(self.metadata))

    @property
    def signature_lead(self) -> int:
        """Samples ahead at which the CP sees its own signature (from its metadata)."""
        return int(self.metadata.get("signature_lead", 0)) if self.signature_inputs else 0

    @property
    def layer_sizes(self) -> list[int]:
        """``[4N, hidden..., n_actions]``, e.g. ``[12, 100, 50, 50, 9]``."""
        return [int(self.weights[0].shape[1])] + [int(w.shape[0]) for w in self.weights]

    def q_values(self, obs: ArrayLike) -> NDArray[np.float64]:
        """Action values, shape ``(batch, n_actions)``, for ``obs`` of shape ``(batch, 4N)``
        or ``(4N,)`` (treated as a batch of one); see the class Notes for the formula.

        Raises
        ------
        CyberplayerError
            When ``obs`` does not have ``4N`` values per row, or has NaN/inf values.
        """
        h = check_observation(obs, self.max_neighbours, self.signature_inputs)
        if self.input_scaling is not None:
            h = self.input_scaling.apply(h)
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w.T
            h += b
            if k < last:
                np.tanh(h, out=h)
        if self.output_scaling is not None:
            h = self.output_scaling.reverse(h)
        return h

    def act(
        self, obs: ArrayLike, rng: np.random.Generator | None = None, epsilon: float = 0.0
    ) -> NDArray[np.intp]:
        """Action indices, shape ``(batch,)``: greedy in :meth:`q_values` (ties to the
        lowest index), or uniformly random with probability ``epsilon`` drawn from ``rng``
        (see :func:`epsilon_greedy`)."""
        return epsilon_greedy(self.q_values(obs), rng, epsilon)

    def describe(self) -> dict[str, Any]:
        """JSON-ready description: kind, name, sizes, activations, scalings, metadata."""
        return {
            "kind": "MLPPolicy",
            "name": self.name,
            "max_neighbours": self.max_neighbours,
            "observation_size": 4 * self.max_neighbours + self.signature_inputs,
            "signature_inputs": self.signature_inputs,
            "actions": self.actions.tolist(),
            "layer_sizes": self.layer_sizes,
            "hidden_activation": "tanh",
            "output_activation": "linear",
            "input_scaling": None if self.input_scaling is None else self.input_scaling.to_dict(),
            "output_scaling": (
                None if self.output_scaling is None else self.output_scaling.to_dict()
            ),
            "metadata": dict(self.metadata),
        }


def _frozen_vector(values: ArrayLike, what: str) -> NDArray[np.float64]:
    """A read-only, finite, non-empty 1-D float64 copy of ``values``."""
    arr = np.array(values, dtype=np.float64).reshape(-1)
    if arr.size == 0 or not np.isfinite(arr).all():
        raise CyberplayerError(f"{what} must be a non-empty vector of finite numbers")
    arr.setflags(write=False)
    return arr
