"""The mirror game as a PettingZoo ``ParallelEnv``: several cyber players in one group.

Importing this module imports ``pettingzoo``; ``import cyberplayer`` and
``import cyberplayer.envs`` do not.

Examples
--------
>>> env = MirrorGameParallelEnv(controlled=(2, 3), duration_s=0.5)
>>> obs, infos = env.reset(seed=0)
>>> env.agents, obs["player_3"].shape
(['player_2', 'player_3'], (12,))
>>> obs, rewards, terminations, truncations, infos = env.step({"player_2": 8, "player_3": 0})
>>> sorted(rewards), all(r <= 0 for r in rewards.values()), infos["player_3"]["step"]
(['player_2', 'player_3'], True, 1)
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from numpy.typing import ArrayLike, NDArray
from pettingzoo import ParallelEnv

from cyberplayer.core.constants import DT, X_MAX, X_MIN
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs import render
from cyberplayer.envs.mirror_game import _draw_trial, _group, _setup
from cyberplayer.game import engine
from cyberplayer.game import graphs as graphs_mod
from cyberplayer.game.engine import DEFAULT_REWARD_WEIGHTS
from cyberplayer.game.group import Group
from cyberplayer.game.optimal_control import VTParams
from cyberplayer.game.presets import VirtualTrainerSpec
from cyberplayer.policy import ACTIONS
from cyberplayer.policy import observation as observation_mod
from cyberplayer.policy.actuation import SET, Actuation

__all__ = ["MirrorGameParallelEnv"]

FloatArray = NDArray[np.float64]


class MirrorGameParallelEnv(ParallelEnv[str, FloatArray, int]):
    """The multi-agent mirror game with any seats played by learning agents.

    ## Description

    The group of :class:`~cyberplayer.envs.MirrorGameEnv` (VTs on a graph, a new random
    graph per episode) in which the seats listed in ``controlled`` are played by agents
    (``"player_<seat>"``), each a cyber player of the single environment: an HKB
    oscillator with its seat's VT parameters, moved by one RK4 step of 0.03 s under the
    chosen acceleration; the other seats are VTs driven by the optimal-control law of
    paper Eq. 4 and their motor signatures, as in the simulator. One synchronous step of
    the whole group is :func:`cyberplayer.game.engine.step`.

    Each controlled seat keeps a *reference*: its own VT, playing the seat as it would
    without the agent, with its signature. In ``"closed_loop"`` (default) the agents sit
    in their seats, their neighbours (VTs or agents) see them, and each reference is a
    shadow copy observing the seat's neighbours and observed by nobody (the single
    environment's closed loop, for several CPs). In ``"shadow"`` the VTs play every seat
    among themselves, nobody sees the agents, and each agent's reference is its seat's
    VT (the paper's protocol, one independent task per agent).

    ## Action Space

    Per agent ``Discrete(9)``: indices into :data:`cyberplayer.policy.ACTIONS`; with
    ``actuation`` of decoding ``"continuous"`` (:mod:`cyberplayer.policy.actuation`), a
    ``Box(1,)`` acceleration in [-4, 4] units/s^2. The command goes through the
    actuation's actuator (a lag, a jerk limit; none by default) before it moves the agent.

    ## Observation Space

    Per agent ``Box(4N,)``, exactly the CP's observation of the single environment: the
    seat's real neighbours in the first slots (player order), ghost slots holding the
    agent's own state (zero errors), the states as seen after the step.

    ## Rewards

    Per agent the single environment's (paper Eq. 1, :func:`cyberplayer.game.engine.
    tracking_reward`): ``-0.7 (x - y_ref)^2 - 0.3 (v - v_ref)^2 - 1e-4 u^2`` against its
    reference after the step.

    ## Starting State, Episode End

    Every player at rest at 0; a new graph (random topologies, redrawn until every
    controlled seat has at most ``N`` neighbours) and new signatures per episode. No
    termination; every agent is truncated after ``n_steps(duration_s) - 1`` steps, after
    which :attr:`agents` is empty.

    ## Arguments

    ``controlled`` (seats played by agents; default every seat) and ``render_mode``
    (None or ``"rgb_array"``: a lane per seat, then per reference; agents red, references
    orange, VTs blue); ``max_neighbours``, ``group``, ``members``, ``topology``,
    ``adjacency``, ``centre``, ``p``, ``duration_s``, ``mode``, ``reward_weights`` and
    ``actuation`` as in :class:`~cyberplayer.envs.MirrorGameEnv` (the signature inputs
    are not offered).

    Randomness: :meth:`reset` seeds one generator (``reset(seed=s)``; without a seed the
    generator continues) and draws each episode from it as the single environment does,
    so with one controlled seat, the target, the episode of a seed is the single
    environment's.

    ``infos[agent]``: the keys of the single environment's info (``target_*`` is the
    agent's reference, ``cp_*`` the agent).

    :meth:`state`: positions then velocities of the ``n + c`` rows: the ``n`` seats as
    played, then the ``c`` references (closed loop) or agents (shadow).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "cyberplayer_mirror_game_v0",
        "render_modes": ["rgb_array"],
        "render_fps": 1.0 / DT,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        *,
        controlled: Sequence[int] | None = None,
        max_neighbours: int = 3,
        group: str | Group | None = None,
        members: Sequence[VirtualTrainerSpec] | None = None,
        topology: str | None = None,
        adjacency: ArrayLike | None = None,
        centre: int | None = None,
        p: float | None = None,
        duration_s: float = 15.0,
        mode: str = "closed_loop",
        reward_weights: Sequence[float] = DEFAULT_REWARD_WEIGHTS,
        render_mode: str | None = None,
        actuation: Actuation = SET,
    ) -> None:
        if not isinstance(actuation, Actuation):
            raise CyberplayerError(f"actuation must be an Actuation, got {actuation!r}")
        self.actuation = actuation
        if render_mode not in (None, "rgb_array"):
            raise CyberplayerError(
                f"unknown render_mode {render_mode!r}; choose None or 'rgb_array'"
            )
        self.render_mode = render_mode
        members = None if members is None else list(members)
        seats = self._seats(controlled, members, group)
        s = _setup(
            max_neighbours,
            group,
            members,
            None,
            topology,
            adjacency,
            centre,
            p,
            duration_s,
            mode,
            reward_weights,
            seats=seats,
        )
        self._s = s
        self.seats = seats
        n, c = s.n_players, len(seats)
        self.possible_agents = [f"player_{i}" for i in seats]
        self.agents: list[str] = []
        extra = n + np.arange(c)
        self._cp_rows = np.array(seats) if mode == "closed_loop" else extra
        self._ref_rows = extra if mode == "closed_loop" else np.array(seats)
        self._params = VTParams.stack(
            [m.params for m in s.members] + [s.members[i].params for i in seats]
        )
        low, high = observation_mod.bounds(s.n_slots)
        self.observation_spaces = {
            a: spaces.Box(low, high, dtype=np.float64) for a in self.possible_agents
        }
        self._actuator = actuation.actuator(c)
        space: spaces.Space[Any] = (
            spaces.Discrete(len(ACTIONS))
            if actuation.decoding == "set"
            else spaces.Box(ACTIONS[0], ACTIONS[-1], shape=(1,), dtype=np.float64)
        )
        self.action_spaces = dict.fromkeys(self.possible_agents, space)
        m = n + c
        self.state_space = spaces.Box(
            np.r_[np.full(m, X_MIN), np.full(m, -np.inf)],
            np.r_[np.full(m, X_MAX), np.full(m, np.inf)],
            dtype=np.float64,
        )
        self._np_random: np.random.Generator | None = None
        self._k = -1

    @staticmethod
    def _seats(
        controlled: Sequence[int] | None, members: list[Any] | None, group: str | Group | None
    ) -> list[int]:
        """The controlled seats, sorted (every seat by default); ranges checked by _setup."""
        if controlled is None:
            return list(range(len(members) if members is not None else len(_group(group))))
        try:
            seats = sorted(operator.index(i) for i in controlled)
        except TypeError:
            raise CyberplayerError(f"controlled must be seat indices, got {controlled!r}") from None
        if not seats or len(set(seats)) != len(seats):
            raise CyberplayerError(
                f"controlled must be distinct seat indices, at least one, got {controlled!r}"
            )
        return seats

    # ----------------------------------------------------------- spaces, state

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        """The agent's ``Box(4N,)`` (the single environment's observation space)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space[Any]:
        """The agent's ``Discrete(9)``."""
        return self.action_spaces[agent]

    def state(self) -> FloatArray:
        """Positions then velocities of every row (class docstring)."""
        self._require_reset()
        return np.concatenate([self._x, self._v])

    # ---------------------------------------------------------------- episode

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, FloatArray], dict[str, dict[str, Any]]]:
        """Start an episode: draw the graph and signatures, everyone at rest at 0."""
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        s, seats = self._s, self.seats
        n, c = s.n_players, len(seats)
        graph, v_sigma, _ = _draw_trial(s, self._np_random, seats)
        self._graph = graph
        W = np.zeros((1, n + c, n + c))
        W[0, :n, :n] = graphs_mod.neighbour_mean_matrix(graph)
        if s.mode == "closed_loop":
            W[0, n:, :n] = W[0, seats, :n]  # each reference sees its seat's neighbours
        self._W = W
        # The references play their seats' signatures; agents' rows ignore theirs.
        self._sigma = (
            np.concatenate([v_sigma, v_sigma[seats]])
            if s.mode == "closed_loop"
            else np.concatenate([v_sigma, np.zeros((c, s.n_samples))])
        )
        slots = [engine.neighbour_slots(graph, i, s.n_slots) for i in seats]
        self._idx = np.concatenate([i for i, _ in slots])
        self._mask = np.concatenate([mk for _, mk in slots])
        self._neighbours = [tuple(int(j) for j in np.flatnonzero(graph[i])) for i in seats]
        self._x = np.zeros(n + c)
        self._v = np.zeros(n + c)
        self._u = np.zeros(c)
        self._actuator.reset()
        self._k = 0
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos()

    def step(
        self, actions: dict[str, int]
    ) -> tuple[
        dict[str, FloatArray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Move every player by 0.03 s; ``actions`` maps every live agent to an index."""
        self._require_reset()
        if not self.agents:
            raise ResetNeeded("the episode is over (truncated); call reset()")
        self._u = self._actuator.apply(self._commands(actions))
        s, k = self._s, self._k
        nxt = engine.step(
            self._x[None],
            self._v[None],
            self._W,
            self._sigma[None, :, k],
            self._params,
            cp=self._cp_rows,
            cp_accel=self._u[None],
        )
        self._x, self._v = nxt.x[0], nxt.v[0]
        self._k = k + 1
        cp, ref = self._cp_rows, self._ref_rows
        reward = engine.tracking_reward(
            self._x[cp], self._v[cp], self._u, self._x[ref], self._v[ref], s.weights
        )
        done = self._k == s.n_samples - 1
        obs, infos = self._observations(), self._infos()
        agents = self.agents
        if done:
            self.agents = []
        return (
            obs,
            {a: float(r) for a, r in zip(agents, reward.tolist(), strict=True)},
            dict.fromkeys(agents, False),
            dict.fromkeys(agents, done),
            infos,
        )

    def render(self) -> NDArray[np.uint8] | None:
        """A frame of every row (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None:
            return None
        self._require_reset()
        colours = [render.VT_COLOUR] * self._x.size
        for row in self._cp_rows:
            colours[row] = render.CP_COLOUR
        for row in self._ref_rows:
            colours[row] = render.TARGET_COLOUR
        return render.lanes(self._x, colours)

    def close(self) -> None:
        """Nothing to release."""

    # --------------------------------------------------------------- internals

    def _require_reset(self) -> None:
        if self._k < 0:
            raise ResetNeeded("call reset() before step()")

    def _commands(self, actions: dict[str, Any]) -> FloatArray:
        """The agents' commanded accelerations: the chosen actions' (decoding ``"set"``)
        or the accelerations given (``"continuous"``, clipped to the action range)."""
        if self.actuation.decoding == "set":
            return np.asarray(ACTIONS[self._check_actions(actions)], dtype=np.float64)
        self._check_agents(actions)
        out = np.empty(len(self.agents))
        for j, agent in enumerate(self.agents):
            try:
                u = float(np.asarray(actions[agent], dtype=np.float64).reshape(-1)[0])
            except (TypeError, ValueError, IndexError):
                u = math.nan
            if not math.isfinite(u):
                raise CyberplayerError(
                    f"action of {agent} must be a finite acceleration, got {actions[agent]!r}"
                )
            out[j] = min(max(u, ACTIONS[0]), ACTIONS[-1])
        return out

    def _check_agents(self, actions: dict[str, Any]) -> None:
        if not isinstance(actions, dict):
            raise CyberplayerError(f"actions must be a dict agent -> action index, got {actions!r}")
        unknown = sorted(set(actions) - set(self.agents))
        missing = [a for a in self.agents if a not in actions]
        if unknown or missing:
            raise CyberplayerError(
                f"actions must name every live agent: missing {missing}, unknown {unknown}"
            )

    def _check_actions(self, actions: dict[str, int]) -> NDArray[np.intp]:
        self._check_agents(actions)
        out = np.empty(len(self.agents), dtype=np.intp)
        for j, agent in enumerate(self.agents):
            a = actions[agent]
            if isinstance(a, bool) or not isinstance(a, int | np.integer) or not 0 <= a < 9:
                raise CyberplayerError(f"action of {agent} must be an index in 0..8, got {a!r}")
            out[j] = a
        return out

    def _observations(self) -> dict[str, FloatArray]:
        cp = self._cp_rows
        y, vy = self._x[self._idx], self._v[self._idx]
        obs = engine.observe(self._x[cp], self._v[cp], y, vy, self._mask)
        return dict(zip(self.possible_agents, obs, strict=True))

    def _infos(self) -> dict[str, dict[str, Any]]:
        n = self._s.n_players
        cp, ref = self._cp_rows, self._ref_rows
        means = self._W[0, self.seats, :n] @ self._x[:n]
        return {
            agent: {
                "t": self._k * DT,
                "step": self._k,
                "graph": self._graph.copy(),
                "neighbours": self._neighbours[j],
                "n_neighbours": len(self._neighbours[j]),
                "target_position": float(self._x[ref[j]]),
                "target_velocity": float(self._v[ref[j]]),
                "neighbour_mean": float(means[j]),
                "cp_position": float(self._x[cp[j]]),
                "cp_velocity": float(self._v[cp[j]]),
            }
            for j, agent in enumerate(self.possible_agents)
        }
