"""Plain PyTorch DQN update: the reference for the NumPy kernel, and the ``torch`` backend.

Same interface and semantics as :class:`cyberplayer.learn.numpy_learner.FastQLearner`
(losses, optimisers, scaling, double DQN), written the usual way: a ``QNetwork``
module, ``torch.optim``, autograd. Slower for this tiny network (see
``benchmarks/bench_dqn.py``) but easy to modify, e.g. for another architecture.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import NDArray

from cyberplayer.learn.numpy_learner import LOSSES, OPTIMIZERS, UpdateStats
from cyberplayer.learn.qnet import QNetwork


class TorchQLearner:
    """Online and target :class:`QNetwork` trained with ``torch.optim`` (see FastQLearner)."""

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
    ):
        if loss not in LOSSES or optimizer not in OPTIMIZERS:
            raise ValueError(f"unknown loss {loss!r} or optimizer {optimizer!r}")
        n_in, n_out = int(sizes[0]), int(sizes[-1])
        self.sizes = [int(s) for s in sizes]
        self.online = QNetwork(n_in, n_out, self.sizes[1:-1])
        self.online.set_flat(init)
        self.target = QNetwork(n_in, n_out, self.sizes[1:-1])
        self.target.set_flat(init)
        self.gamma = float(gamma)
        self.loss = loss
        self.double_dqn = double_dqn
        self.opt: torch.optim.Optimizer
        if optimizer == "sgd":
            self.opt = torch.optim.SGD(self.online.parameters(), lr=lr, momentum=momentum)
        else:
            self.opt = torch.optim.Adam(self.online.parameters(), lr=lr)

        def vec(a: NDArray[np.floating] | None, n: int, fill: float) -> torch.Tensor:
            return (
                torch.full((n,), fill) if a is None else torch.as_tensor(np.asarray(a, np.float32))
            )

        self.in_offset = vec(in_offset, n_in, 0.0)
        self.in_gain = vec(in_gain, n_in, 1.0)
        self.in_ymin = float(in_ymin)
        self.out_offset = vec(out_offset, n_out, 0.0)
        self.out_gain = vec(out_gain, n_out, 1.0)
        self.out_ymin = float(out_ymin)

    def _scale(self, obs: NDArray[np.floating]) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(obs, np.float32))
        return (x - self.in_offset) * self.in_gain + self.in_ymin

    def _unscale(self, o: torch.Tensor) -> torch.Tensor:
        return (o - self.out_ymin) / self.out_gain + self.out_offset

    @torch.no_grad()
    def q_values(self, obs: NDArray[np.floating], target: bool = False) -> NDArray[np.float32]:
        """Q-values (batch, n_actions)."""
        net = self.target if target else self.online
        out: NDArray[np.float32] = self._unscale(net(self._scale(obs))).numpy()
        return out

    def sync_target(self) -> None:
        """Copy the online parameters into the target network."""
        self.target.load_state_dict(self.online.state_dict())

    def update(
        self,
        obs: NDArray[np.float32],
        action: NDArray[np.integer],
        reward: NDArray[np.float32],
        next_obs: NDArray[np.float32],
        bootstrap: NDArray[np.float32],
    ) -> UpdateStats:
        """One DQN update on a mini-batch (paper Eq. 2)."""
        a = torch.as_tensor(np.asarray(action, np.int64))
        with torch.no_grad():
            z_next = self._scale(next_obs)
            q_next = self._unscale(self.target(z_next))
            if self.double_dqn:
                a_star = self._unscale(self.online(z_next)).argmax(dim=1, keepdim=True)
                best = q_next.gather(1, a_star).squeeze(1)
            else:
                best = q_next.max(dim=1).values
            y = torch.as_tensor(reward) + self.gamma * torch.as_tensor(bootstrap) * best
            y_scaled = (y - self.out_offset[a]) * self.out_gain[a] + self.out_ymin
        o = self.online(self._scale(obs))
        o_a = o.gather(1, a[:, None]).squeeze(1)
        if self.loss == "huber":
            value = F.smooth_l1_loss(o_a, y_scaled)
        elif self.loss == "mse":
            value = F.mse_loss(o_a, y_scaled)
        else:  # MATLAB mse over all outputs, untaken actions with zero error
            value = ((o_a - y_scaled) ** 2).sum() / o.numel()
        self.opt.zero_grad(set_to_none=True)
        value.backward()
        self.opt.step()
        with torch.no_grad():
            max_q = float(self._unscale(o).abs().max())
        return UpdateStats(loss=float(value.detach()), max_abs_q=max_q)

    def update_from(self, buffer: Any, idx: NDArray[np.integer]) -> UpdateStats:
        """:meth:`update` on the replay rows ``idx`` of ``buffer``."""
        b = buffer.take(idx)
        return self.update(b.obs, b.action, b.reward, b.next_obs, b.bootstrap)

    def greedy_action(self, obs: NDArray[np.floating]) -> int:
        """The action of largest online Q-value for one observation."""
        return int(np.argmax(self.q_values(np.reshape(obs, (1, -1)))[0]))

    def flat_params(self) -> list[NDArray[np.float32]]:
        """Online parameters in the flat layout."""
        return self.online.get_flat()
