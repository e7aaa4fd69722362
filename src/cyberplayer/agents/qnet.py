"""The cyber player's Q-network: 4N -> 100 -> 50 -> 50 -> 9, tanh hidden layers.

Paper section 3.1: three sigmoidal hidden layers of 100, 50 and 50 nodes and one output
per action; docs/original.md: MATLAB ``tansig`` (= tanh) hidden layers, linear output, with
min-max input scaling before the first layer and output un-scaling after the last.

Two implementations share one flat parameter layout (``W1, b1, W2, b2, ...``, weights as
``(out, in)`` like ``torch.nn.Linear`` and MATLAB):

- :class:`QNetwork`, a ``torch.nn.Module``: the reference, the saved format and the
  ``torch`` training backend;
- :class:`cyberplayer.agents.numpy_learner.FastQLearner`, a NumPy implementation of the same
  forward pass, backward pass and optimiser steps, which the default training backend
  uses because a batch-32 update of this ~11k-parameter network is some 70 tiny
  operations whose fixed per-operation cost in PyTorch dominates (see
  ``benchmarks/bench_dqn.py``). Tests check that both give the same gradients and updates.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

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
    MATLAB network's layer stack.
    """

    def __init__(self, n_inputs: int, n_actions: int = 9, hidden: Sequence[int] = HIDDEN):
        super().__init__()
        sizes = layer_sizes(n_inputs, n_actions, hidden)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(sizes))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """Network output for scaled inputs ``z`` of shape ``(batch, n_inputs)``."""
        h = z
        for layer in self.layers[:-1]:
            h = torch.tanh(layer(h))
        out: torch.Tensor = self.layers[-1](h)
        return out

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
