"""The cyber player's Q-network: 4N -> 100 -> 50 -> 50 -> 9, tanh hidden layers.

Paper section 3.1: three sigmoidal hidden layers of 100, 50 and 50 nodes and one output
per action; docs/original.md: MATLAB ``tansig`` (= tanh) hidden layers, linear output, with
min-max input scaling before the first layer and output un-scaling after the last.

Two implementations share one flat parameter layout (``W1, b1, W2, b2, ...``, weights as
``(out, in)`` like ``torch.nn.Linear`` and MATLAB):

- :class:`QNetwork`, a ``torch.nn.Module``: the reference, the saved format and the
  ``torch`` training backend;
- :class:`cyberplayer.learn.numpy_learner.FastQLearner`, a NumPy implementation of the same
  forward pass, backward pass and optimiser steps, which the default training backend
  uses because a batch-32 update of this ~11k-parameter network is some 70 tiny
  operations whose fixed per-operation cost in PyTorch dominates (see
  ``benchmarks/bench_dqn.py``). Tests check that both give the same gradients and updates.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import TYPE_CHECKING, cast

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

if TYPE_CHECKING:
    from cyberplayer.policy import MinMaxScaling, MLPPolicy

#: Hidden layer sizes of the paper's network (section 3.1).
HIDDEN: tuple[int, ...] = (100, 50, 50)


def layer_sizes(n_inputs: int, n_actions: int, hidden: Sequence[int] = HIDDEN) -> list[int]:
    """``[n_inputs, *hidden, n_actions]``."""
    return [int(n_inputs), *map(int, hidden), int(n_actions)]


def param_shapes(sizes: Sequence[int]) -> list[tuple[int, ...]]:
    """Shapes of ``W1, b1, W2, b2, ...`` in the flat layout."""
    out: list[tuple[int, ...]] = []
    for n_in, n_out in itertools.pairwise(sizes):
        out += [(n_out, n_in), (n_out,)]
    return out


def init_params(sizes: Sequence[int], rng: np.random.Generator) -> list[NDArray[np.float32]]:
    """Initial weights: PyTorch's ``nn.Linear`` rule, ``U(-1/sqrt(in), 1/sqrt(in))``.

    Drawn from ``rng`` (not torch's global generator) so runs are reproducible.
    """
    out: list[NDArray[np.float32]] = []
    for shape in param_shapes(sizes):
        fan_in = shape[1] if len(shape) == 2 else out[-1].shape[1]
        bound = 1.0 / np.sqrt(fan_in)
        out.append(rng.uniform(-bound, bound, size=shape).astype(np.float32))
    return out


class QNetwork(nn.Module):
    """PyTorch form of the cyber player's Q-network.

    Parameters
    ----------
    n_inputs : int
        ``4N`` for ``N`` neighbour slots.
    n_actions : int
        Number of discrete accelerations (9).
    hidden : sequence of int
        Hidden layer sizes (paper: 100, 50, 50).

    Notes
    -----
    ``forward`` maps *scaled* inputs to *unscaled-space* network outputs; the min-max
    input scaling and output un-scaling of docs/original.md are applied outside the module
    (:class:`cyberplayer.policy.MLPPolicy` does both) so that the module is exactly the
    MATLAB network's layer stack. :class:`PolicyNetwork` wraps it with both, for export.
    """

    def __init__(self, n_inputs: int, n_actions: int = 9, hidden: Sequence[int] = HIDDEN):
        super().__init__()
        sizes = layer_sizes(n_inputs, n_actions, hidden)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(sizes))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """Network output for scaled inputs ``z`` of shape ``(batch, n_inputs)``."""
        # An index test, not ``self.layers[:-1]``: TorchScript cannot slice a ModuleList.
        last = len(self.layers) - 1
        h = z
        for k, layer in enumerate(self.layers):
            h = layer(h)
            if k < last:
                h = torch.tanh(h)
        return h

    def set_flat(self, params: Sequence[NDArray[np.floating]]) -> None:
        """Load parameters given in the flat layout ``W1, b1, W2, b2, ...``."""
        tensors = list(self.parameters())  # W1, b1, W2, b2, ... (nn.Linear order)
        if len(tensors) != len(params):
            raise ValueError(f"expected {len(tensors)} parameter arrays, got {len(params)}")
        with torch.no_grad():
            for t, p in zip(tensors, params, strict=True):
                if tuple(t.shape) != tuple(p.shape):
                    raise ValueError(f"parameter of shape {p.shape} for a {tuple(t.shape)} slot")
                t.copy_(torch.from_numpy(np.asarray(p, dtype=np.float32)))

    def get_flat(self) -> list[NDArray[np.float32]]:
        """Parameters in the flat layout, as NumPy copies."""
        return [p.detach().cpu().numpy().astype(np.float32, copy=True) for p in self.parameters()]


class PolicyNetwork(nn.Module):
    """A cyber player's whole Q-function as one module: raw observation -> Q-values.

    Parameters
    ----------
    net : QNetwork
        The layer stack.
    input_scaling, output_scaling : MinMaxScaling, optional
        Applied to the raw observation before ``net`` and reversed on its outputs (as
        :meth:`cyberplayer.policy.MLPPolicy.q_values` does); none: identity.

    Notes
    -----
    ``forward(obs) = (net((obs - xoffset_in) * gain_in + ymin_in) - ymin_out) / gain_out
    + xoffset_out``, the operations of :class:`~cyberplayer.policy.MLPPolicy` in its order,
    so that in float64 the two agree to rounding (about 1e-15). The scalings are buffers
    and the flags constants, so ``torch.jit.script`` and ``torch.onnx.export`` take them
    into the graph: an exported model needs no preprocessing.

    Examples
    --------
    >>> import numpy as np, cyberplayer
    >>> cp = cyberplayer.load_policy(cyberplayer.pretrained_policy_path())
    >>> obs = np.zeros((1, 13))
    >>> q = PolicyNetwork.from_policy(cp)(torch.from_numpy(obs)).detach().numpy()
    >>> bool(np.abs(q - cp.q_values(obs)).max() < 1e-12)
    True
    """

    # Constants: TorchScript compiles the branches they skip away.
    __constants__ = ("scale_in", "unscale_out")

    def __init__(
        self,
        net: QNetwork,
        input_scaling: MinMaxScaling | None = None,
        output_scaling: MinMaxScaling | None = None,
    ):
        super().__init__()
        self.net = net
        self.scale_in = input_scaling is not None
        self.unscale_out = output_scaling is not None
        first, last = cast(nn.Linear, net.layers[0]), cast(nn.Linear, net.layers[-1])
        # Missing scalings are identities: x - 0, x * 1 and x + 0 are exact (and skipped).
        self.in_offset, self.in_gain, self.in_ymin = _buffers(input_scaling, first.in_features)
        self.out_offset, self.out_gain, self.out_ymin = _buffers(output_scaling, last.out_features)

    @classmethod
    def from_policy(cls, policy: MLPPolicy, dtype: torch.dtype = torch.float64) -> PolicyNetwork:
        """The module computing ``policy.q_values``, with weights and buffers in ``dtype``
        (float64 default: the NumPy policy's own precision; float32 rounds a little)."""
        sizes = policy.layer_sizes
        net = QNetwork(sizes[0], sizes[-1], sizes[1:-1]).to(dtype)
        with torch.no_grad():
            for layer, w, b in zip(net.layers, policy.weights, policy.biases, strict=True):
                cast(nn.Linear, layer).weight.copy_(torch.from_numpy(np.array(w)))
                cast(nn.Linear, layer).bias.copy_(torch.from_numpy(np.array(b)))
        return cls(net, policy.input_scaling, policy.output_scaling).to(dtype).eval()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Q-values, shape ``(batch, n_actions)``, for raw observations ``(batch, 4N [+ 1])``."""
        h = obs
        if self.scale_in:
            h = (h - self.in_offset) * self.in_gain + self.in_ymin
        h = self.net(h)
        if self.unscale_out:
            h = (h - self.out_ymin) / self.out_gain + self.out_offset
        return h


def _buffers(s: MinMaxScaling | None, n: int) -> tuple[nn.Buffer, nn.Buffer, nn.Buffer]:
    """``xoffset``, ``gain``, ``ymin`` of a scaling as float64 buffers (identity if None)."""
    off, gain, ymin = (np.zeros(n), np.ones(n), 0.0) if s is None else (s.xoffset, s.gain, s.ymin)
    off_b, gain_b, ymin_b = (
        nn.Buffer(torch.tensor(a, dtype=torch.float64)) for a in (off, gain, ymin)
    )
    return off_b, gain_b, ymin_b
