"""A Stable-Baselines3 DQN as a cyber player, for ``cyberplayer validate --policy``.

Train a DQN on ``cyberplayer/MirrorGame-v0`` (500 steps here: a smoke run, not a CP that
plays well) and validate it with the paper's protocol, from this folder::

    python sb3_policy.py dqn_cp.zip 500
    SB3_DQN_MODEL=dqn_cp.zip cyberplayer validate --policy sb3_policy:make_policy \\
        --trials 2 --duration 10 --out sb3-validation

``SB3Policy`` is the whole adapter: the members of :class:`cyberplayer.policy.Policy`
over the DQN's Q-network, for the environment's default observation (N = 3 neighbour
slots, no signature input: 12 values).
"""

from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np
import torch
from stable_baselines3 import DQN

from cyberplayer.policy import ACTIONS, epsilon_greedy


class SB3Policy:
    """The :class:`cyberplayer.policy.Policy` protocol over a saved SB3 ``DQN``."""

    max_neighbours, signature_inputs, signature_lead, actions = 3, 0, 0, ACTIONS
    name = "sb3-dqn"

    def __init__(self, path: str) -> None:
        self.model = DQN.load(path, device="cpu")
        self.metadata: dict[str, Any] = {"sb3_model": os.path.abspath(path)}

    def q_values(self, obs: Any) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(-1, 12))
        with torch.no_grad():
            return self.model.q_net(x).double().numpy()

    def act(self, obs: Any, rng: Any = None, epsilon: float = 0.0) -> np.ndarray:
        return epsilon_greedy(self.q_values(obs), rng, epsilon)

    def describe(self) -> dict[str, Any]:
        return {"kind": "stable-baselines3 DQN", "name": self.name, **self.metadata}


def make_policy() -> SB3Policy:
    """The zero-argument factory ``--policy sb3_policy:make_policy`` calls."""
    return SB3Policy(os.environ.get("SB3_DQN_MODEL", "dqn_cp.zip"))


def train(path: str, steps: int = 500, seed: int = 0) -> None:
    """Train a DQN (SB3's defaults, learning from step 100) and save it to ``path``."""
    import gymnasium as gym

    import cyberplayer  # noqa: F401  (registers cyberplayer/MirrorGame-v0)

    env = gym.make("cyberplayer/MirrorGame-v0")
    model = DQN("MlpPolicy", env, learning_starts=100, seed=seed, device="cpu")
    model.learn(total_timesteps=steps)
    model.save(path)


if __name__ == "__main__":
    train(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 500)
