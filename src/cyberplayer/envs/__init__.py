"""Reinforcement-learning environments of the mirror game (Gymnasium API).

``import cyberplayer`` registers :class:`MirrorGameEnv` with Gymnasium as
``cyberplayer/MirrorGame-v0`` (without importing this package until the environment is
made). Adapters, each in its own module so that this package imports neither
Stable-Baselines3 nor PettingZoo: :mod:`cyberplayer.envs.vector` (the
``gymnasium.make_vec`` entry point), :mod:`cyberplayer.envs.sb3` (an SB3 ``VecEnv``) and
:mod:`cyberplayer.envs.pettingzoo` (several cyber players in one group).

Examples
--------
>>> import gymnasium
>>> import cyberplayer
>>> env = gymnasium.make("cyberplayer/MirrorGame-v0", max_neighbours=3, duration_s=2.0)
>>> env.observation_space.shape, int(env.action_space.n)
((12,), 9)
"""

from cyberplayer.envs.mirror_game import (
    CP_SIGNATURES,
    ENV_ID,
    MODES,
    MirrorGameEnv,
    VectorMirrorGame,
)

__all__ = ["CP_SIGNATURES", "ENV_ID", "MODES", "MirrorGameEnv", "VectorMirrorGame"]
