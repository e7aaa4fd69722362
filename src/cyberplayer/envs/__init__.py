"""Reinforcement-learning environments of the mirror game (Gymnasium API).

Importing this package registers :class:`MirrorGameEnv` with Gymnasium as
``cyberplayer/MirrorGame-v0`` (once, however often it is imported).

Examples
--------
>>> import gymnasium
>>> import cyberplayer.envs
>>> env = gymnasium.make("cyberplayer/MirrorGame-v0", max_neighbours=3, duration_s=2.0)
>>> env.observation_space.shape, int(env.action_space.n)
((12,), 9)
"""

import gymnasium

from cyberplayer.envs.mirror_game import (
    DEFAULT_REWARD_WEIGHTS,
    ENV_ID,
    MODES,
    MirrorGameEnv,
    VectorMirrorGame,
    cp_step,
    group_step,
    tracking_reward,
)

__all__ = [
    "DEFAULT_REWARD_WEIGHTS",
    "ENV_ID",
    "MODES",
    "MirrorGameEnv",
    "VectorMirrorGame",
    "cp_step",
    "group_step",
    "tracking_reward",
]

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="cyberplayer.envs.mirror_game:MirrorGameEnv")
