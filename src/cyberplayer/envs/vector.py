"""The mirror game as a Gymnasium vector environment (``gymnasium.make_vec``).

:class:`MirrorGameVectorEnv` is the ``vector_entry_point`` of ``cyberplayer/MirrorGame-v0``:
``gymnasium.make_vec("cyberplayer/MirrorGame-v0", num_envs=64)`` gives ``num_envs``
trials of :class:`~cyberplayer.envs.MirrorGameEnv` stepped at once with arrays by
:class:`~cyberplayer.envs.VectorMirrorGame`, with the results (observations, rewards,
infos and the autoreset) of ``gymnasium.vector.SyncVectorEnv`` over single environments,
many times faster. The Stable-Baselines3 adapter (:mod:`cyberplayer.envs.sb3`) drives
the same game.

Examples
--------
>>> import gymnasium
>>> import cyberplayer
>>> envs = gymnasium.make_vec("cyberplayer/MirrorGame-v0", num_envs=8, duration_s=2.0)
>>> obs, infos = envs.reset(seed=0)
>>> obs.shape, envs.metadata["autoreset_mode"].name
((8, 12), 'NEXT_STEP')
>>> for _ in range(74):  # a 2 s trial: 75 samples, 74 steps
...     obs, rewards, terminations, truncations, infos = envs.step(envs.action_space.sample())
>>> bool(truncations.all()), int(infos["step"][0])
(True, 74)
>>> obs, rewards, terminations, truncations, infos = envs.step(envs.action_space.sample())
>>> int(infos["step"][0]), float(abs(obs).max()), float(abs(rewards).max())  # the reset
(0, 0.0, 0.0)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs.mirror_game import VectorMirrorGame
from cyberplayer.envs.render import frame

__all__ = ["MirrorGameVectorEnv"]

FloatArray = NDArray[np.float64]


class MirrorGameVectorEnv(VectorEnv[FloatArray, NDArray[np.int64], NDArray[Any]]):
    """``num_envs`` trials of :class:`~cyberplayer.envs.MirrorGameEnv` as a Gymnasium
    :class:`~gymnasium.vector.VectorEnv`.

    Parameters
    ----------
    num_envs : int
        Number of sub-environments (trials), at least 1.
    render_mode : {None, "rgb_array"}
        ``"rgb_array"``: :meth:`render` returns one frame per trial.
    **kwargs
        The other arguments of :class:`~cyberplayer.envs.MirrorGameEnv` (``max_neighbours``,
        ``group``, ``mode``, ``duration_s``, ...), shared by every trial.

    Attributes
    ----------
    game : VectorMirrorGame
        The batched game that steps the trials.
    single_observation_space, single_action_space : gymnasium.spaces.Space
        Those of :class:`~cyberplayer.envs.MirrorGameEnv`: ``Box(4N,)``, ``Discrete(9)``.
    observation_space, action_space : gymnasium.spaces.Space
        Their batches: ``Box(num_envs, 4N)``, ``MultiDiscrete([9] * num_envs)``.

    Notes
    -----
    Episodes are trials. ``reset(seed=s)`` seeds sub-environment ``b`` with ``s + b`` (or
    ``seed[b]`` for a list), each from its own generator, so sub-environment ``b`` plays
    the episodes that ``MirrorGameEnv`` plays after ``reset(seed=s + b)`` followed by
    unseeded resets.

    Autoreset is Gymnasium's default, ``AutoresetMode.NEXT_STEP``
    (``metadata["autoreset_mode"]``): the step that ends a trial returns its last
    observation with ``truncated`` True; the next :meth:`step` ignores its actions and
    returns the first observation of the next trial (from the trial's generator), reward
    0, ``terminated`` and ``truncated`` False, and the reset's ``infos``. Every trial has
    the same length and none terminates, so all sub-environments end, and reset, together.

    ``infos`` are those of ``SyncVectorEnv``: for each key of the single environment's
    info an array over sub-environments and its mask ``"_key"`` (all True).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012
        "render_modes": ["rgb_array"],
        "render_fps": 1.0 / DT,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(self, num_envs: int = 1, *, render_mode: str | None = None, **kwargs: Any):
        if render_mode not in (None, "rgb_array"):
            raise CyberplayerError(
                f"unknown render_mode {render_mode!r} for the vector environment; "
                "choose None or 'rgb_array'"
            )
        self.game = VectorMirrorGame(num_envs, **kwargs)
        self.num_envs = self.game.num_envs
        self.render_mode = render_mode
        self.single_observation_space = self.game.single_observation_space
        self.single_action_space = self.game.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = False
        self._neighbours = np.full(self.num_envs, None, dtype=object)
        self._masks = np.ones(self.num_envs, dtype=bool)
        self._masks.setflags(write=False)

    def reset(
        self,
        *,
        seed: int | Sequence[int] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[FloatArray, dict[str, Any]]:
        """Start new trials in every sub-environment (see the class Notes for seeding).

        ``options`` is accepted for the API and unused.
        """
        obs, _ = self.game.reset(seed=seed)
        self._autoreset = False
        return obs, self._restarted()

    def step(
        self, actions: ArrayLike
    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """One 0.03 s step of every trial, or the autoreset after the last one.

        Parameters
        ----------
        actions : array_like of int, shape (num_envs,)
            Indices into :data:`cyberplayer.policy.ACTIONS`.
        """
        a = self.game.check_actions(actions)
        B = self.num_envs
        if self._autoreset:
            obs, _ = self.game.reset()
            self._autoreset = False
            return obs, np.zeros(B), np.zeros(B, bool), np.zeros(B, bool), self._restarted()
        obs, reward = self.game.step_unchecked(a)
        self._autoreset = self.game.steps_left == 0
        return obs, reward, np.zeros(B, bool), np.full(B, self._autoreset), self._infos()

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """One frame per trial (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None:
            return None
        return tuple(self.frames())

    def frames(self) -> list[NDArray[np.uint8]]:
        """The current state of every trial as an RGB frame
        (:func:`cyberplayer.envs.render.frame`)."""
        self.game._require_reset()
        cp_x, vt_x = self.game.positions()
        return [frame(float(cp_x[b]), vt_x[b], self.game.target) for b in range(self.num_envs)]

    # ---------------------------------------------------------------- infos

    def info_columns(self) -> dict[str, Any]:
        """The single environment's info for every trial: key -> array over trials."""
        info = self.game._info()
        B = self.num_envs
        out: dict[str, Any] = {}
        for key, value in info.items():
            out[key] = np.full(B, value) if np.ndim(value) == 0 else value
            if key == "graph":
                out["neighbours"] = self._neighbours.copy()
        return out

    def _restarted(self) -> dict[str, Any]:
        """Infos after a reset, with the new trials' neighbour lists."""
        idx, mask = self.game.target_neighbours
        counts = mask.sum(axis=1)
        for b in range(self.num_envs):
            self._neighbours[b] = tuple(int(j) for j in idx[b, : counts[b]])
        return self._infos()

    def _infos(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in self.info_columns().items():
            out[key] = value
            out[f"_{key}"] = self._masks.copy()
        return out
