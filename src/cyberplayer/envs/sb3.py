"""A Stable-Baselines3 ``VecEnv`` of the mirror game, stepped at once with arrays.

:class:`MirrorGameVecEnv` gives SB3's algorithms ``num_envs`` trials of
:class:`~cyberplayer.envs.MirrorGameEnv` from one :class:`~cyberplayer.envs.VectorMirrorGame`,
with the semantics of SB3's ``DummyVecEnv`` over single environments (auto-reset,
``terminal_observation`` and ``TimeLimit.truncated`` in the infos, ``seed``,
``get_attr``, ``env_method``, ...) and without its per-environment Python loop
(``benchmarks/bench_sb3_vec.py`` measures the difference).

Importing this module needs ``stable-baselines3`` (``pip install stable-baselines3``);
``import cyberplayer`` and ``import cyberplayer.envs`` do not.

Examples
--------
>>> venv = MirrorGameVecEnv(4, duration_s=2.0)
>>> venv.seed(0)
[0, 1, 2, 3]
>>> obs = venv.reset()
>>> for _ in range(74):  # a 2 s trial: 74 steps
...     obs, rewards, dones, infos = venv.step(np.full(4, 4))
>>> bool(dones.all()), infos[0]["terminal_observation"].shape, float(abs(obs).max())
(True, (12,), 0.0)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

try:
    from stable_baselines3.common.vec_env import VecEnv
    from stable_baselines3.common.vec_env.base_vec_env import (
        VecEnvIndices,
        VecEnvObs,
        VecEnvStepReturn,
    )
except ImportError as exc:  # pragma: no cover - stable-baselines3 is a dev dependency
    raise ImportError(
        "cyberplayer.envs.sb3 needs stable-baselines3: pip install stable-baselines3"
    ) from exc

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs.mirror_game import MirrorGameEnv
from cyberplayer.envs.vector import MirrorGameVectorEnv

__all__ = ["MirrorGameVecEnv"]

#: Attributes every trial shares with the game (read by ``get_attr``).
_SHARED = ("mode", "max_neighbours", "target", "members", "n_samples", "steps_left")


class TrialView:
    """What SB3 sees as sub-environment ``index``: the single environment's attributes.

    ``get_attr``, ``set_attr`` and ``env_method`` act on these views; attributes set on a
    view are kept there (the game's options are fixed at construction).
    """

    def __init__(self, owner: MirrorGameVecEnv, index: int) -> None:
        self._owner = owner
        self.index = index
        venv = owner.venv
        self.observation_space = venv.single_observation_space
        self.action_space = venv.single_action_space
        self.metadata = {**MirrorGameEnv.metadata, "render_modes": ["rgb_array"]}
        self.spec = None

    @property
    def render_mode(self) -> str | None:
        """The adapter's render mode (None or ``"rgb_array"``)."""
        return self._owner.venv.render_mode

    @property
    def graph(self) -> NDArray[np.bool_]:
        """This trial's interaction graph, ``(n, n)`` bool, read-only."""
        return self._owner.venv.game.graphs[self.index]

    def render(self) -> NDArray[np.uint8] | None:
        """This trial's frame (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None:
            return None
        return self._owner.venv.frames()[self.index]

    def get_wrapper_attr(self, name: str) -> Any:
        """``getattr`` (there are no wrappers), as ``gymnasium.Env.get_wrapper_attr``."""
        return getattr(self, name)

    def __getattr__(self, name: str) -> Any:
        if name in _SHARED:
            return getattr(self._owner.venv.game, name)
        raise AttributeError(f"a mirror-game trial has no attribute {name!r}")


class MirrorGameVecEnv(VecEnv):
    """``num_envs`` mirror-game trials as a Stable-Baselines3 ``VecEnv``.

    Parameters
    ----------
    num_envs : int
        Number of trials, at least 1.
    render_mode : {None, "rgb_array"}
        ``"rgb_array"``: ``render()`` tiles the trials' frames, ``get_images()`` lists them.
    **kwargs
        The other arguments of :class:`~cyberplayer.envs.MirrorGameEnv`, shared by every
        trial.

    Attributes
    ----------
    venv : cyberplayer.envs.vector.MirrorGameVectorEnv
        The Gymnasium vector environment whose game is stepped (``venv.game``).

    Notes
    -----
    SB3's semantics: :meth:`reset` takes the seeds given to :meth:`seed` (trial ``b``
    gets ``seed + b``, as ``DummyVecEnv`` seeds its environments) once; on the step that
    ends the trials (all end together: they have the same length), ``dones`` is True,
    each info holds ``terminal_observation`` (the trial's last observation) and
    ``TimeLimit.truncated`` True (the game has no terminal state, so algorithms
    bootstrap from it), and the returned observation is the first of the next trial.
    Infos also hold every key of :class:`~cyberplayer.envs.MirrorGameEnv`'s info.
    For SB3's episode statistics wrap in ``VecMonitor``.
    """

    def __init__(self, num_envs: int = 1, *, render_mode: str | None = None, **kwargs: Any):
        self.venv = MirrorGameVectorEnv(num_envs, render_mode=render_mode, **kwargs)
        self.game = self.venv.game
        self._views = [TrialView(self, b) for b in range(self.venv.num_envs)]
        self._actions: NDArray[np.integer[Any]] | None = None
        super().__init__(
            self.venv.num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )

    # -------------------------------------------------------------- stepping

    def reset(self) -> VecEnvObs:
        """Start new trials, seeded by the last :meth:`seed` call if any."""
        given = [int(s) for s in self._seeds if s is not None]
        if given and len(given) != self.num_envs:
            raise CyberplayerError("seed every trial or none (use seed(s) for s, s + 1, ...)")
        obs, _ = self.venv.reset(seed=given or None)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = self._info_dicts()
        return obs

    def step_async(self, actions: NDArray[Any]) -> None:
        """Store the actions (``num_envs`` indices into :data:`cyberplayer.policy.ACTIONS`)."""
        self._actions = self.game.check_actions(np.asarray(actions).reshape(-1))

    def step_wait(self) -> VecEnvStepReturn:
        """Step every trial; at the end of the trials, record and reset (class Notes)."""
        if self._actions is None:
            raise CyberplayerError("call step_async(actions) before step_wait()")
        obs, reward = self.game.step_unchecked(self._actions)
        self._actions = None
        done = self.game.steps_left == 0
        infos = self._info_dicts()
        for b, info in enumerate(infos):
            info["TimeLimit.truncated"] = done
            if done:
                info["terminal_observation"] = obs[b]
        if done:
            obs, _ = self.venv.reset()
            self.reset_infos = self._info_dicts()
        return obs, reward.astype(np.float32), np.full(self.num_envs, done), infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next :meth:`reset`: ``seed + b`` for trial ``b`` (fresh entropy
        from :class:`numpy.random.SeedSequence` when None)."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._seeds = [int(seed) + b for b in range(self.num_envs)]
        return self._seeds

    def close(self) -> None:
        """Nothing to release."""
        self.venv.close()

    # ---------------------------------------------------- sub-environments

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """``attr_name`` of each trial's :class:`TrialView`."""
        return [getattr(self._views[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` on each trial's :class:`TrialView`."""
        for i in self._get_indices(indices):
            setattr(self._views[i], attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call ``method_name`` of each trial's :class:`TrialView`."""
        return [
            getattr(self._views[i], method_name)(*method_args, **method_kwargs)
            for i in self._get_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """Always False: the trials are not Gymnasium environments with wrappers."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[NDArray[np.uint8] | None]:
        """Every trial's frame (``render_mode="rgb_array"``), else Nones."""
        if self.venv.render_mode is None:
            return [None] * self.num_envs
        return self.venv.frames()

    # -------------------------------------------------------------- internals

    def _info_dicts(self) -> list[dict[str, Any]]:
        """The single environment's info of every trial."""
        cols = self.venv.info_columns()
        keys = list(cols)
        values = [
            cols[k].tolist() if cols[k].ndim == 1 and k != "neighbours" else list(cols[k])
            for k in keys
        ]
        return [dict(zip(keys, row, strict=True)) for row in zip(*values, strict=True)]
