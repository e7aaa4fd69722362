"""Experience replay (paper section 3.2): a circular buffer sampled uniformly at random."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from cyberplayer.core.limits import require_memory
from cyberplayer.learn.fast_random import uniform_indices


class Batch(NamedTuple):
    """A mini-batch of transitions ``(x_k, u_k, r_k, x_{k+1})``.

    ``bootstrap`` is 0 where ``x_{k+1}`` is terminal and 1 otherwise; the mirror game
    has no terminal state (episodes end by time limit), so it is always 1 there.
    """

    obs: NDArray[np.float32]
    action: NDArray[np.int64]
    reward: NDArray[np.float32]
    next_obs: NDArray[np.float32]
    bootstrap: NDArray[np.float32]


class ReplayBuffer:
    """Preallocated circular buffer of transitions.

    Parameters
    ----------
    capacity : int
        Number of transitions kept (200,000 in the paper); the oldest are overwritten.
    obs_size : int
        Length of an observation (``4N``).

    Examples
    --------
    >>> buf = ReplayBuffer(3, 2)
    >>> for k in range(4):
    ...     buf.add(np.full(2, k), k, -k, np.full(2, k + 1))
    >>> len(buf), sorted(buf.action[: len(buf)].tolist())
    (3, [1, 2, 3])
    """

    def __init__(self, capacity: int, obs_size: int):
        if capacity < 1:
            raise ValueError(f"replay capacity must be at least 1, got {capacity}")
        # Two float32 observations, an int64 action, a float32 reward and bootstrap a row.
        require_memory(
            float(capacity) * (8 * obs_size + 16),
            f"a replay buffer of {capacity} transitions of {obs_size} inputs (buffer_size)",
        )
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_size), np.float32)
        self.next_obs = np.zeros((capacity, obs_size), np.float32)
        self.action = np.zeros(capacity, np.int64)
        self.reward = np.zeros(capacity, np.float32)
        self.bootstrap = np.ones(capacity, np.float32)
        self.pos = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: NDArray[np.floating],
        action: int,
        reward: float,
        next_obs: NDArray[np.floating],
        terminal: bool = False,
    ) -> None:
        """Store one transition."""
        i = self.pos
        self.obs[i] = obs
        self.next_obs[i] = next_obs
        self.action[i] = action
        self.reward[i] = reward
        self.bootstrap[i] = 0.0 if terminal else 1.0
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """``batch_size`` transitions drawn uniformly with replacement."""
        return self.take(self.indices(batch_size, rng))

    def indices(self, batch_size: int, rng: np.random.Generator) -> NDArray[np.int64]:
        """The rows :meth:`sample` takes (the same draws from ``rng``)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return uniform_indices(rng, self.size, batch_size)

    def take(self, idx: NDArray[np.integer]) -> Batch:
        """The transitions of rows ``idx``."""
        return Batch(
            self.obs[idx],
            self.action[idx],
            self.reward[idx],
            self.next_obs[idx],
            self.bootstrap[idx],
        )

    def state(self) -> dict[str, NDArray[np.generic] | int]:
        """Contents for a checkpoint (only the filled part)."""
        n = self.size
        return {
            "obs": self.obs[:n].copy(),
            "next_obs": self.next_obs[:n].copy(),
            "action": self.action[:n].copy(),
            "reward": self.reward[:n].copy(),
            "bootstrap": self.bootstrap[:n].copy(),
            "pos": self.pos,
            "size": n,
        }

    def load_state(self, st: dict[str, NDArray[np.generic] | int]) -> None:
        """Restore :meth:`state`."""
        n = int(st["size"])
        if n > self.capacity:
            raise ValueError(
                f"checkpoint holds {n} transitions, buffer capacity is {self.capacity}"
            )
        for name in ("obs", "next_obs", "action", "reward", "bootstrap"):
            getattr(self, name)[:n] = st[name]
        self.pos = int(st["pos"])
        self.size = n
