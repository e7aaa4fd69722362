"""The NumPy multilayer perceptron: :class:`MLPPolicy`, MATLAB's min-max scaling
(:class:`MinMaxScaling`) and the one forward pass (:func:`mlp_forward`) that the policy,
the NumPy learner and the export checks share."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy.actions import ACTIONS, epsilon_greedy
from cyberplayer.policy.observation import check_observation, observation_size

__all__ = ["MLPPolicy", "MinMaxScaling", "mlp_forward"]


def mlp_forward(
    weights: Sequence[NDArray[Any]],
    biases: Sequence[NDArray[Any]],
    z: NDArray[Any],
    hidden: list[NDArray[Any]] | None = None,
) -> NDArray[Any]:
    """The network's output for (scaled) inputs ``z`` of shape ``(batch, in_1)``.

    ``h_0 = z``, ``h_k = tanh(h_(k-1) W_k^T + b_k)`` for the hidden layers, then the linear
    output ``h_(L-1) W_L^T + b_L``, in the dtype of the arrays (float64 for
    :class:`MLPPolicy`, float32 for the NumPy learner). ``hidden``, when given, receives
    ``h_1 .. h_(L-1)`` (for back-propagation).

    Examples
    --------
    One hidden neuron, ``tanh(0.25 - (-0.25)) = tanh(0.5)``, then ``(2 h, 1 - h)``:

    >>> W1, W2 = np.array([[1.0, -1.0]]), np.array([[2.0], [-1.0]])
    >>> z = np.array([[0.25, -0.25]])
    >>> mlp_forward([W1, W2], [np.zeros(1), np.array([0.0, 1.0])], z).round(3).tolist()
    [[0.924, 0.538]]
    """
    h = z
    last = len(weights) - 1
    for k, (w, b) in enumerate(zip(weights, biases, strict=True)):
        h = h @ w.T
        h += b
        if k < last:
            np.tanh(h, out=h)
            if hidden is not None:
                hidden.append(h)
    return h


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
        size = observation_size(self.max_neighbours, int(self.signature_inputs))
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
        h = mlp_forward(self.weights, self.biases, h)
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
            "observation_size": observation_size(self.max_neighbours, self.signature_inputs),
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
