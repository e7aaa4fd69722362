"""NumPy Q-learning kernel for the cyber player's small network.

The DQN update of paper Eq. 2 on a mini-batch of 32 transitions, written out by hand:
forward pass of the online and target networks, the TD target, the loss gradient by
back-propagation through the tanh layers, and an optimiser step, all on one flat
``float32`` parameter buffer (so an optimiser step is a few whole-buffer operations
instead of one per tensor).

Why by hand: the network has ~11k parameters; an update is some 70 operations on tiny
arrays, and PyTorch's fixed cost per operation (autograd, dispatch, optimiser loops)
is several times NumPy's. By default (``kernel="fused"``) :meth:`FastQLearner.update`
runs the same arithmetic as one compiled call (:mod:`cyberplayer.learn.fused_learner`,
about 2x faster); these NumPy operations remain the reference it is tested against.
``benchmarks/bench_dqn.py`` measures all of them; tests check that both kernels'
gradients and updates equal ``torch.autograd`` + ``torch.optim`` on the same
:class:`~cyberplayer.learn.qnet.QNetwork`.

Losses (``loss``):

``"mse"``
    ``mean_i (Q(x_i, a_i) - y_i)^2``, the standard DQN loss of Eq. 2.
``"huber"``
    Smooth-L1 with ``delta = 1`` (``torch.nn.functional.smooth_l1_loss``), mean over i.
``"mse_all"``
    MATLAB's ``mse`` performance on the full 9-output target vector in which the
    untaken actions' targets equal the current outputs (how the original trains its
    network with ``train``): ``sum_i (Q(x_i, a_i) - y_i)^2 / (B * n_actions)``.

All losses are computed on the network's *output* scale: with an output scaling
``Q = (o - ymin) / g + xoffset`` the error is ``g (Q - y)`` (MATLAB trains on
normalised targets).

Optimisers (``optimizer``): ``"sgd"`` (PyTorch semantics: ``m = mu m + grad``,
``theta -= lr m``; MATLAB's ``traingdm``, ``dX = mc dX + lr (1 - mc) grad``, is the same
with ``lr -> lr (1 - mc)``) and ``"adam"`` (Kingma & Ba 2015, PyTorch's defaults).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.learn import fused_learner as fused
from cyberplayer.learn.fast_random import NEXT_UINT32
from cyberplayer.learn.qnet import param_shapes
from cyberplayer.learn.replay import ReplayBuffer
from cyberplayer.policy.mlp import mlp_forward

F32 = NDArray[np.float32]
LOSSES = ("mse", "huber", "mse_all")
OPTIMIZERS = ("sgd", "adam")
#: How :meth:`FastQLearner.update` runs: one compiled call (``"fused"``,
#: :mod:`cyberplayer.learn.fused_learner`) or these NumPy operations (``"numpy"``, the
#: reference the fused kernel is tested against).
KERNELS = ("fused", "numpy")
#: How :meth:`FastQLearner.replay_step` draws its mini-batch rows, the same numbers either
#: way: inside the compiled step (``"compiled"``, :mod:`cyberplayer.learn.fast_random`) or
#: by ``Generator.integers`` before it (``"numpy"``; ``benchmarks/bench_fast_random.py``
#: measures the two).
SAMPLERS = ("compiled", "numpy")


@dataclass
class UpdateStats:
    """Diagnostics of one update: loss value and the largest |Q| in the batch."""

    loss: float
    max_abs_q: float


class FlatParams:
    """A flat ``float32`` buffer with per-layer views ``W1, b1, W2, b2, ...``."""

    def __init__(self, sizes: Sequence[int], values: Sequence[NDArray[np.floating]] | None = None):
        self.sizes = [int(s) for s in sizes]
        self.shapes = param_shapes(self.sizes)
        self.flat = np.zeros(sum(int(np.prod(s)) for s in self.shapes), dtype=np.float32)
        self.views: list[F32] = []
        off = 0
        for shape in self.shapes:
            n = int(np.prod(shape))
            self.views.append(self.flat[off : off + n].reshape(shape))
            off += n
        if values is not None:
            self.set(values)

    def set(self, values: Sequence[NDArray[np.floating]]) -> None:
        """Copy per-layer arrays into the buffer."""
        if len(values) != len(self.views):
            raise ValueError(f"expected {len(self.views)} arrays, got {len(values)}")
        for view, val in zip(self.views, values, strict=True):
            if view.shape != np.shape(val):
                raise ValueError(f"array of shape {np.shape(val)} for a {view.shape} slot")
            view[...] = val

    def copy_arrays(self) -> list[F32]:
        """Per-layer copies."""
        return [v.copy() for v in self.views]

    @property
    def weights(self) -> list[F32]:
        """The weight views ``W1, W2, ...``."""
        return self.views[0::2]

    @property
    def biases(self) -> list[F32]:
        """The bias views ``b1, b2, ...``."""
        return self.views[1::2]


def forward(params: FlatParams, z: F32, keep: bool = False) -> tuple[F32, list[F32]]:
    """Network output for scaled inputs ``z`` (batch, n_in) and ``[z, h_1, ...]``, the
    hidden activations only if ``keep`` (:func:`cyberplayer.policy.mlp.mlp_forward`, the
    policy's own forward pass, in float32)."""
    hs = [z]
    out = mlp_forward(params.weights, params.biases, z, hs if keep else None)
    return out, hs


def smoothness_term(o0: F32, o1: F32, row: NDArray[np.floating]) -> tuple[float, F32]:
    """The imitation loss's smoothness term and its gradient.

    ``o0`` and ``o1`` ``(batch, n)`` are the outputs at two consecutive states of each
    row's trajectory and ``row`` ``(n,)`` the linear decoding ``u = o . row + w0``: the
    term is ``mean_i (u(o1_i) - u(o0_i))^2``, the mean squared step-to-step change of the
    decoded acceleration. Returns it and its gradient with respect to ``o1`` (the one
    with respect to ``o0`` is its negative).

    >>> o0 = np.zeros((2, 3), np.float32)
    >>> o1 = np.array([[1, 0, 0], [0, 0, 2]], np.float32)
    >>> value, g = smoothness_term(o0, o1, np.array([1.0, 0.0, 0.5]))
    >>> value, g.tolist()
    (1.0, [[1.0, 0.0, 0.5], [1.0, 0.0, 0.5]])
    """
    c = np.asarray(row, np.float32)
    d = (o1 - o0) @ c
    value = float(np.mean(d.astype(np.float64) ** 2))
    grad = np.outer(d * np.float32(2.0 / d.shape[0]), c).astype(np.float32)
    return value, grad


class FastQLearner:
    """Online and target networks with a fused NumPy DQN update.

    Parameters
    ----------
    sizes : sequence of int
        Layer sizes ``[4N, 100, 50, 50, 9]``.
    init : sequence of arrays
        Initial parameters in the flat layout (see :func:`~cyberplayer.learn.qnet.init_params`).
    gamma : float
        Discount factor of Eq. 2.
    lr : float
        Learning rate (PyTorch semantics; see the module docstring).
    optimizer : {"sgd", "adam"}
    momentum : float
        SGD momentum.
    loss : {"mse", "huber", "mse_all"}
    double_dqn : bool
        Select the next action with the online network and evaluate it with the target
        network (van Hasselt et al. 2016); the paper uses plain DQN (``False``).
    in_offset, in_gain, in_ymin : arrays
        Input scaling ``z = (obs - in_offset) * in_gain + in_ymin``.
    out_offset, out_gain, out_ymin : arrays
        Output un-scaling ``Q = (o - out_ymin) / out_gain + out_offset``.
    """

    def __init__(
        self,
        sizes: Sequence[int],
        init: Sequence[NDArray[np.floating]],
        *,
        gamma: float = 0.95,
        lr: float = 1e-3,
        optimizer: str = "adam",
        momentum: float = 0.0,
        loss: str = "mse",
        double_dqn: bool = False,
        in_offset: NDArray[np.floating] | None = None,
        in_gain: NDArray[np.floating] | None = None,
        in_ymin: float = 0.0,
        out_offset: NDArray[np.floating] | None = None,
        out_gain: NDArray[np.floating] | None = None,
        out_ymin: float = 0.0,
        adam_betas: tuple[float, float] = (0.9, 0.999),
        adam_eps: float = 1e-8,
        kernel: str = "fused",
        sampler: str = "compiled",
    ):
        if loss not in LOSSES:
            raise ValueError(f"unknown loss {loss!r}; choose one of {', '.join(LOSSES)}")
        if optimizer not in OPTIMIZERS:
            raise ValueError(
                f"unknown optimizer {optimizer!r}; choose one of {', '.join(OPTIMIZERS)}"
            )
        if kernel not in KERNELS:
            raise ValueError(f"unknown kernel {kernel!r}; choose one of {', '.join(KERNELS)}")
        if sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLERS)}")
        self.kernel = kernel
        self.sampler = sampler
        self.sizes = [int(s) for s in sizes]
        n_in, n_out = self.sizes[0], self.sizes[-1]
        self.online = FlatParams(self.sizes, init)
        self.target = FlatParams(self.sizes, init)
        self.grad = FlatParams(self.sizes)
        self.m = np.zeros_like(self.online.flat)
        self.v = np.zeros_like(self.online.flat) if optimizer == "adam" else None
        self.steps = 0
        self.gamma = float(gamma)
        self.lr = float(lr)
        self.optimizer = optimizer
        self.momentum = float(momentum)
        self.loss = loss
        self.double_dqn = bool(double_dqn)
        self.betas = adam_betas
        self.eps = adam_eps
        self.in_offset = (
            np.zeros(n_in, np.float32) if in_offset is None else np.asarray(in_offset, np.float32)
        )
        self.in_gain = (
            np.ones(n_in, np.float32) if in_gain is None else np.asarray(in_gain, np.float32)
        )
        self.in_ymin = np.float32(in_ymin)
        self.out_offset = (
            np.zeros(n_out, np.float32)
            if out_offset is None
            else np.asarray(out_offset, np.float32)
        )
        self.out_gain = (
            np.ones(n_out, np.float32) if out_gain is None else np.asarray(out_gain, np.float32)
        )
        self.out_ymin = np.float32(out_ymin)
        self._acts: F32 | None = None  # the fused kernels' activation buffer
        self._layout: NDArray[np.int64] | None = None

    # ------------------------------------------------------------------ inference
    def scale_inputs(self, obs: NDArray[np.floating]) -> F32:
        """``(obs - in_offset) * in_gain + in_ymin`` as float32."""
        z = np.subtract(obs, self.in_offset, dtype=np.float32)
        z *= self.in_gain
        z += self.in_ymin
        return z

    def unscale(self, o: F32) -> F32:
        """Network outputs to Q-values."""
        q = o - self.out_ymin
        q /= self.out_gain
        q += self.out_offset
        return q

    def q_values(self, obs: NDArray[np.floating], target: bool = False) -> F32:
        """Q-values of the online (or target) network for observations (batch, 4N)."""
        o, _ = forward(self.target if target else self.online, self.scale_inputs(obs))
        return self.unscale(o)

    def sync_target(self) -> None:
        """Copy the online parameters into the target network."""
        self.target.flat[...] = self.online.flat

    # ------------------------------------------------------------------ learning
    def td_targets(self, reward: F32, next_obs: F32, bootstrap: F32) -> F32:
        """``r + gamma * bootstrap * max_a Q_target(x', a)`` (paper Eq. 2).

        ``bootstrap`` is 0 where the next state is terminal and 1 otherwise (time-limit
        truncation is not terminal: the value of the next state is still bootstrapped).
        """
        q_next = self.q_values(next_obs, target=True)
        if self.double_dqn:
            a_star = np.argmax(self.q_values(next_obs), axis=1)
            best = q_next[np.arange(q_next.shape[0]), a_star]
        else:
            best = q_next.max(axis=1)
        return reward + self.gamma * bootstrap * best

    def gradient(self, obs: F32, action: NDArray[np.integer], y: F32) -> UpdateStats:
        """Fill :attr:`grad` with the loss gradient for targets ``y``; returns diagnostics."""
        B = obs.shape[0]
        o, hs = forward(self.online, self.scale_inputs(obs), keep=True)
        rows = np.arange(B)
        # Error on the network's output scale: o - scaled(y) = g * (Q - y).
        y_scaled = (y - self.out_offset[action]) * self.out_gain[action] + self.out_ymin
        err = o[rows, action] - y_scaled
        if self.loss == "huber":
            a = np.abs(err)
            value = float(np.where(a < 1.0, 0.5 * err * err, a - 0.5).mean())
            derr = np.clip(err, -1.0, 1.0) / B
        elif self.loss == "mse":
            value = float((err * err).mean())
            derr = err * (2.0 / B)
        else:  # mse_all
            n = B * o.shape[1]
            value = float((err * err).sum() / n)
            derr = err * (2.0 / n)
        g = np.zeros_like(o)
        g[rows, action] = derr
        self._backprop(g, hs)
        max_q = float(np.abs(self.unscale(o)).max())
        return UpdateStats(loss=value, max_abs_q=max_q)

    def _backprop(self, g: F32, hs: list[F32]) -> None:
        """Fill :attr:`grad` from the loss gradient ``g`` at the (scaled) outputs."""
        Ws = self.online.weights
        gW, gb = self.grad.weights, self.grad.biases
        for k in range(len(Ws) - 1, -1, -1):
            np.matmul(g.T, hs[k], out=gW[k])
            np.sum(g, axis=0, out=gb[k])
            if k > 0:
                g = g @ Ws[k]
                g *= 1.0 - hs[k] * hs[k]

    def regression_update(
        self,
        obs: F32,
        y: F32,
        next_obs: F32 | None = None,
        smoothness: float = 0.0,
        row: NDArray[np.floating] | None = None,
    ) -> UpdateStats:
        """One optimiser step of mean-squared regression of *every* output to ``y``
        ``(batch, n_actions)`` in Q units (imitation, :mod:`cyberplayer.learn.imitation`).

        With ``smoothness > 0`` the loss adds ``smoothness`` times :func:`smoothness_term`
        of the outputs at ``obs`` and at ``next_obs`` (the next state of each row's
        trajectory), ``row`` being the decoding's weights of the outputs in Q units
        (``u = q . row + w0``); the outputs at ``next_obs`` enter only through that term.
        The reported loss is the sum. With ``smoothness = 0`` the step is the regression's
        alone, the same arithmetic as without these arguments."""
        if smoothness <= 0.0:
            o, hs = forward(self.online, self.scale_inputs(obs), keep=True)
            err = o - ((y - self.out_offset) * self.out_gain + self.out_ymin)
            self._backprop(err * np.float32(2.0 / err.size), hs)
            self.apply_gradient()
            return UpdateStats(
                loss=float((err * err).mean()), max_abs_q=float(np.abs(self.unscale(o)).max())
            )
        if next_obs is None or row is None:
            raise ValueError("a smoothness term needs next_obs and the decoding's row")
        B = obs.shape[0]
        both, hs = forward(self.online, self.scale_inputs(np.concatenate([obs, next_obs])), True)
        o = both[:B]
        err = o - ((y - self.out_offset) * self.out_gain + self.out_ymin)
        # q = (o - ymin) / gain + offset: the row on the network's output scale.
        c = (np.asarray(row, np.float64) / self.out_gain).astype(np.float32)
        value, g_next = smoothness_term(o, both[B:], c)
        g = np.empty_like(both)
        g[B:] = np.float32(smoothness) * g_next
        g[:B] = err * np.float32(2.0 / err.size) - g[B:]
        self._backprop(g, hs)
        self.apply_gradient()
        return UpdateStats(
            loss=float((err * err).mean()) + smoothness * value,
            max_abs_q=float(np.abs(self.unscale(o)).max()),
        )

    def apply_gradient(self) -> None:
        """One optimiser step with :attr:`grad` on the flat buffer."""
        g = self.grad.flat
        self.steps += 1
        if self.optimizer == "sgd":
            if self.momentum:
                self.m *= self.momentum
                self.m += g
                self.online.flat -= self.lr * self.m
            else:
                self.online.flat -= self.lr * g
            return
        b1, b2 = self.betas
        assert self.v is not None
        self.m *= b1
        self.m += (1.0 - b1) * g
        self.v *= b2
        self.v += (1.0 - b2) * (g * g)
        c1 = 1.0 - b1**self.steps
        c2 = 1.0 - b2**self.steps
        denom = np.sqrt(self.v / c2)
        denom += self.eps
        self.online.flat -= (self.lr / c1) * (self.m / denom)

    def update(
        self, obs: F32, action: NDArray[np.integer], reward: F32, next_obs: F32, bootstrap: F32
    ) -> UpdateStats:
        """One DQN update on a mini-batch (paper Eq. 2)."""
        if self.kernel == "fused":
            return self._fused_update(obs, action, reward, next_obs, bootstrap)
        y = self.td_targets(reward, next_obs, bootstrap)
        stats = self.gradient(obs, action, y)
        self.apply_gradient()
        return stats

    def _fused_args(self, batch: int) -> tuple[object, ...]:
        """The arguments of the fused kernels after the data (the activation buffer grows
        with the batch; the hyper-parameters are read at every call, so changing one takes
        effect at once)."""
        need = (2 if self.double_dqn else 1) * batch * sum(self.sizes[1:-1])
        if self._acts is None or self._acts.size < need:
            self._acts = np.empty(max(need, sum(self.sizes[1:-1])), np.float32)
            self._layout = fused.layout(self.sizes)
        return (
            self.in_offset,
            self.in_gain,
            self.in_ymin,
            self.out_offset,
            self.out_gain,
            self.out_ymin,
            self.gamma,
            self.lr,
            self.momentum,
            *self.betas,
            self.eps,
            self.steps,
            fused.LOSS_CODES[self.loss],
            fused.OPTIMIZER_CODES[self.optimizer],
            self.double_dqn,
            self._acts,
        )

    def _fused_update(
        self, obs: F32, action: NDArray[np.integer], reward: F32, next_obs: F32, bootstrap: F32
    ) -> UpdateStats:
        data = (
            np.asarray(obs, np.float32),
            np.asarray(action, np.int64),
            np.asarray(reward, np.float32),
            np.asarray(next_obs, np.float32),
            np.asarray(bootstrap, np.float32),
        )
        return self._run_fused(fused.fused_update, len(data[0]), data)

    def update_from(self, buffer: ReplayBuffer, idx: NDArray[np.integer]) -> UpdateStats:
        """:meth:`update` on the replay rows ``idx`` of ``buffer`` (with the fused kernel
        the mini-batch is gathered inside the compiled call)."""
        if self.kernel != "fused":
            b = buffer.take(idx)
            return self.update(b.obs, b.action, b.reward, b.next_obs, b.bootstrap)
        data = (
            buffer.obs,
            buffer.action,
            buffer.reward,
            buffer.next_obs,
            buffer.bootstrap,
            np.asarray(idx, np.int64),
        )
        return self._run_fused(fused.fused_update_from, len(idx), data)

    def _run_fused(self, kernel: Any, batch: int, data: tuple[Any, ...]) -> UpdateStats:
        """One optimiser step by a fused kernel on ``data`` (its batch arrays)."""
        self.steps += 1
        args = self._fused_args(batch)
        v = self.m if self.v is None else self.v  # unused by SGD
        loss, max_q = kernel(
            self.online.flat,
            self.target.flat,
            self.grad.flat,
            self.m,
            v,
            self._layout,
            *data,
            *args,
        )
        return UpdateStats(loss=float(loss), max_abs_q=float(max_q))

    def replay_step(
        self,
        buffer: ReplayBuffer,
        transition: tuple[Any, int, float, Any],
        rng: np.random.Generator,
        batch: int,
        learn_from: int,
    ) -> tuple[UpdateStats | None, int]:
        """``buffer.add(*transition)``; once the buffer holds ``learn_from`` rows,
        :meth:`update_from` on ``buffer.indices(batch, rng)``; then :meth:`greedy_action`
        of the transition's next observation: the same results, in one compiled call
        (fused kernel and a PCG64 generator only). Returns (the update's stats or None,
        the greedy action)."""
        obs, action, reward, next_obs = transition
        args = self._fused_args(batch)
        draw = self.sampler == "compiled"
        rows = min(buffer.size + 1, buffer.capacity)
        if draw or rows < learn_from:
            idx = np.empty(batch, np.int64)
        else:
            idx = rng.integers(0, rows, batch)
        v = self.m if self.v is None else self.v  # unused by SGD
        updated, loss, max_q, greedy = fused.replay_step(  # type: ignore[call-arg]
            self.online.flat,
            self.target.flat,
            self.grad.flat,
            self.m,
            v,
            self._layout,
            buffer.obs,
            buffer.action,
            buffer.reward,
            buffer.next_obs,
            buffer.bootstrap,
            buffer.pos,
            buffer.size,
            obs,
            action,
            reward,
            next_obs,
            learn_from,
            idx,
            draw,
            NEXT_UINT32,
            rng.bit_generator.ctypes.state_address,
            *args[:12],
            self.steps + 1,
            *args[13:],
        )
        buffer.pos = (buffer.pos + 1) % buffer.capacity
        buffer.size = min(buffer.size + 1, buffer.capacity)
        if not updated:
            return None, int(greedy)
        self.steps += 1
        return UpdateStats(loss=float(loss), max_abs_q=float(max_q)), int(greedy)

    def greedy_action(self, obs: NDArray[np.floating]) -> int:
        """The action of largest online Q-value for one observation (4N,) or (1, 4N)."""
        if self.kernel != "fused":
            return int(np.argmax(self.q_values(np.reshape(obs, (1, -1)))[0]))
        args = self._fused_args(1)
        return int(
            fused.greedy_action(
                self.online.flat,
                self._layout,  # type: ignore[call-arg]
                np.asarray(obs, np.float32).reshape(-1),
                *args[:6],
                self._acts,
            )
        )

    # ------------------------------------------------------------------ state
    def state(self) -> dict[str, NDArray[np.floating] | int]:
        """Everything needed to continue exactly (for checkpoints)."""
        st: dict[str, NDArray[np.floating] | int] = {
            "online": self.online.flat.copy(),
            "target": self.target.flat.copy(),
            "m": self.m.copy(),
            "steps": self.steps,
        }
        if self.v is not None:
            st["v"] = self.v.copy()
        return st

    def load_state(self, st: dict[str, NDArray[np.floating] | int]) -> None:
        """Restore :meth:`state`."""
        self.online.flat[...] = st["online"]
        self.target.flat[...] = st["target"]
        self.m[...] = st["m"]
        self.steps = int(st["steps"])
        if self.v is not None:
            self.v[...] = st["v"]
