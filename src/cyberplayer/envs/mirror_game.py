"""The multi-agent mirror game as a reinforcement-learning environment for the cyber player.

One cyber player (CP) learns to move like a target virtual trainer (VT) of a group
(paper section 3; docs/original.md, "Cyber player (the DQN agent)"). Two classes share one
implementation:

:class:`MirrorGameEnv`
    A :class:`gymnasium.Env`, registered as ``cyberplayer/MirrorGame-v0`` by
    ``import cyberplayer.envs``. Its docstring is the specification of the task.
:class:`VectorMirrorGame`
    ``B`` independent trials stepped at once with arrays, for fast training and
    evaluation. :class:`MirrorGameEnv` is this class with ``B = 1``.

The group is moved by the group engine (:func:`cyberplayer.game.engine.step`), the CP's
observation built by :func:`cyberplayer.game.engine.observe` and its reward is paper Eq. 1
(:func:`cyberplayer.game.engine.tracking_reward`), all on arrays of ``B`` trials.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import DT, MODES, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs.render import RENDER_MODES, HumanViewer, frame, has_display
from cyberplayer.game import engine
from cyberplayer.game import graphs as graphs_mod
from cyberplayer.game.engine import DEFAULT_REWARD_WEIGHTS
from cyberplayer.game.group import Group
from cyberplayer.game.optimal_control import VTParams
from cyberplayer.game.presets import VirtualTrainerSpec
from cyberplayer.policy import ACTIONS, action_scale, action_set
from cyberplayer.policy import observation as observation_mod
from cyberplayer.policy.actuation import SET, Actuation

__all__ = [
    "ENV_ID",
    "MODES",
    "MirrorGameEnv",
    "VectorMirrorGame",
]

FloatArray = NDArray[np.float64]

#: Gymnasium id under which ``import cyberplayer`` registers :class:`MirrorGameEnv`.
ENV_ID = "cyberplayer/MirrorGame-v0"
#: Sources of a signature-driven CP's own signature velocity (an extra observation input,
#: beyond the paper): None (the paper's CP, no extra input), "target" (the target VT's own
#: signature in this trial: for training, so the CP can learn the target's control law) or
#: "independent" (a fresh draw from the target's signature model: for validation and play).
#: "detached" (training): an independent draw, also given to a detached copy of the
#: target that observes the target's neighbours and is observed by nobody (in shadow mode
#: an extra player, as the CP; in closed loop the shadow target itself, whose neighbours
#: then follow the CP); the reward compares the CP with that copy, so the CP learns how the
#: target moves with a given signature without the signature carrying information about
#: the group (the target's own signature does in shadow mode: its neighbours follow it).
CP_SIGNATURES: tuple[str | None, ...] = (None, "target", "independent", "detached")

#: Draws of a random graph before giving up on one whose target has at most N neighbours.
_MAX_GRAPH_DRAWS = 1000
#: How a random graph sets the target's number of neighbours: as the topology draws it
#: (``"graph"``, the validation protocol), or uniform on 1..N (``"uniform"``: each count
#: gets the same share of a training's trials, docs/method.md, "Finding: group size").
TARGET_DEGREES = ("graph", "uniform")


# ---------------------------------------------------------------------- configuration


@dataclass(frozen=True, eq=False)
class _Setup:
    """Validated options shared by :class:`MirrorGameEnv` and :class:`VectorMirrorGame`."""

    members: tuple[VirtualTrainerSpec, ...]
    target: int
    n_slots: int
    topology: graphs_mod.Topology
    fixed_graph: NDArray[np.bool_] | None
    duration_s: float
    n_samples: int
    mode: str
    weights: tuple[float, float, float]
    params: VTParams
    cp_signature: str | None = None
    target_degrees: str = "graph"

    @property
    def n_players(self) -> int:
        return len(self.members)


def _setup(
    max_neighbours: int,
    group: str | Group | None,
    members: Sequence[VirtualTrainerSpec] | None,
    target: int | None,
    topology: str | None,
    adjacency: ArrayLike | None,
    centre: int | None,
    p: float | None,
    duration_s: float,
    mode: str,
    reward_weights: Sequence[float],
    cp_signature: str | None = None,
    seats: Sequence[int] | None = None,
    target_degrees: str = "graph",
) -> _Setup:
    """Validated options; ``seats``: the players whose neighbours must fit the ``N`` slots
    (default: the target); ``target_degrees``: :data:`TARGET_DEGREES`."""
    n_slots = observation_mod.check_neighbour_slots(max_neighbours)
    if isinstance(group, Group):
        given = {"topology": topology, "adjacency": adjacency, "centre": centre, "p": p}
        if any(v is not None for v in given.values()):
            named = ", ".join(k for k, v in given.items() if v is not None)
            raise CyberplayerError(f"a Group carries its topology: give {named} in it, not here")
        topology, centre, p = group.topology, group.centre, group.p
        adjacency = None if group.adjacency is None else np.array(group.adjacency, dtype=bool)
    agents, target = _players(group, members, target, seats)
    n = len(agents)
    if mode not in MODES:
        raise CyberplayerError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
    if cp_signature not in CP_SIGNATURES:
        raise CyberplayerError(
            f"unknown cp_signature {cp_signature!r}; choose None, 'target', 'independent' "
            "or 'detached'"
        )
    if topology is None:
        topology = "random" if adjacency is None else "custom"
    if adjacency is not None and topology != "custom":
        raise CyberplayerError(f"adjacency applies only to topology='custom', not {topology!r}")
    topo = graphs_mod.Topology(topology, centre=centre, p=p, adjacency=cast(Any, adjacency))
    if target_degrees not in TARGET_DEGREES:
        raise CyberplayerError(
            f"unknown target_degrees {target_degrees!r}; choose one of {', '.join(TARGET_DEGREES)}"
        )
    if target_degrees != "graph" and not topo.is_random:
        raise CyberplayerError(
            f"target_degrees={target_degrees!r} needs a random topology, not {topology!r}"
        )
    fixed = None
    if not topo.is_random:
        fixed = topo.graph(n)
        fixed.setflags(write=False)
        _check_degrees(fixed, topology, n_slots, target, seats)
    try:
        samples = n_steps(duration_s)
    except ValueError as exc:
        raise CyberplayerError(str(exc)) from None
    weights = tuple(float(w) for w in reward_weights)
    if len(weights) != 3 or not all(np.isfinite(w) and w >= 0 for w in weights):
        raise CyberplayerError(
            f"reward_weights must be three finite non-negative numbers (a, b, eta), "
            f"got {tuple(reward_weights)!r}"
        )
    return _Setup(
        members=agents,
        target=int(target),
        n_slots=n_slots,
        topology=topo,
        fixed_graph=fixed,
        duration_s=float(duration_s),
        n_samples=samples,
        mode=mode,
        weights=cast(tuple[float, float, float], weights),
        params=VTParams.stack([m.params for m in agents]),
        cp_signature=cp_signature,
        target_degrees=target_degrees,
    )


def _players(
    group: str | Group | None,
    members: Sequence[VirtualTrainerSpec] | None,
    target: int | None,
    seats: Sequence[int] | None,
) -> tuple[tuple[VirtualTrainerSpec, ...], int]:
    """The group's players and the target's index (default: the last), checked."""
    if members is not None and group is not None:
        raise CyberplayerError("give either a group preset name or a members list, not both")
    if members is None:
        agents = tuple(_group(group).vt_specs())
    else:
        agents = tuple(members)
        if not all(isinstance(m, VirtualTrainerSpec) for m in agents):
            raise CyberplayerError("members must be a list of VirtualTrainerSpec")
    n = len(agents)
    if n < 2:
        raise CyberplayerError(f"a group needs at least two players, got {n}")
    if target is None:
        target = n - 1
    if isinstance(target, bool) or not isinstance(target, int | np.integer):
        raise CyberplayerError(f"target must be an integer player index, got {target!r}")
    if not 0 <= target < n:
        raise CyberplayerError(f"target must be a player index in 0..{n - 1}, got {target}")
    if seats is not None and not all(0 <= i < n for i in seats):
        raise CyberplayerError(f"seats must be player indices in 0..{n - 1}, got {list(seats)}")
    return agents, int(target)


def _group(group: str | Group | None) -> Group:
    """``group`` as a :class:`~cyberplayer.game.group.Group` (default: ``"training"``)."""
    return group if isinstance(group, Group) else Group.parse(group or "training")


def _check_degrees(
    graph: NDArray[np.bool_], topology: str, n_slots: int, target: int, seats: Sequence[int] | None
) -> None:
    """Refuse a fixed graph giving the target (or any of ``seats``) more than ``N`` neighbours."""
    for seat in [target] if seats is None else seats:
        degree = int(graph[seat].sum())
        if degree > n_slots:
            who = f"the target (player {seat})" if seats is None else f"player {seat}"
            raise CyberplayerError(
                f"{who} has {degree} neighbours in the {topology!r} graph but "
                f"max_neighbours is {n_slots}; use max_neighbours >= {degree}"
            )


def _with_uniform_target_degree(
    graph: NDArray[np.bool_], setup: _Setup, rng: np.random.Generator
) -> NDArray[np.bool_]:
    """``graph`` with the target's edges redrawn: a degree uniform on 1..min(N, n - 1),
    then that many neighbours chosen uniformly (``target_degrees="uniform"``; a player
    left isolated makes the caller draw again)."""
    t, n = setup.target, setup.n_players
    degree = int(rng.integers(1, min(setup.n_slots, n - 1) + 1))
    others = np.array([j for j in range(n) if j != t])
    chosen = rng.choice(others, degree, replace=False)
    g = graph.copy()
    g[t, :] = False
    g[:, t] = False
    g[t, chosen] = True
    g[chosen, t] = True
    return g


def _draw_trial(
    setup: _Setup, rng: np.random.Generator, seats: Sequence[int] | None = None
) -> tuple[NDArray[np.bool_], FloatArray, FloatArray | None]:
    """One trial's graph and signature velocities, from two generators spawned off ``rng``.

    Spawning both children whatever the topology keeps the signatures of a seed the same
    under every topology. A random graph is redrawn until every seat of ``seats`` (default:
    the target) has at most ``setup.n_slots`` neighbours.
    """
    graph_rng, signature_rng = rng.spawn(2)
    rows = [setup.target] if seats is None else list(seats)
    if setup.fixed_graph is not None:
        graph = setup.fixed_graph
    else:
        for _ in range(_MAX_GRAPH_DRAWS):
            graph = setup.topology.graph(setup.n_players, graph_rng)
            connected = True
            if setup.target_degrees == "uniform":
                graph = _with_uniform_target_degree(graph, setup, graph_rng)
                connected = bool(graph.any(axis=1).all())
            if connected and graph[rows].sum(axis=1).max() <= setup.n_slots:
                break
        else:
            who = "the target" if seats is None else f"players {rows}"
            raise CyberplayerError(
                f"no {setup.topology.name!r} graph in {_MAX_GRAPH_DRAWS} draws gave {who} "
                f"at most max_neighbours = {setup.n_slots} neighbours"
            )
    v_sigma = np.empty((setup.n_players, setup.n_samples))
    for i, member in enumerate(setup.members):
        _, vel = member.signature.generate(setup.duration_s, signature_rng)
        if vel.shape[0] < setup.n_samples:
            raise CyberplayerError(
                f"signature of {member.name} gave {vel.shape[0]} samples for "
                f"{setup.duration_s} s, expected {setup.n_samples}"
            )
        v_sigma[i] = vel[: setup.n_samples]
    cp_sigma = None
    if setup.cp_signature == "target":
        cp_sigma = v_sigma[setup.target].copy()
    elif setup.cp_signature in ("independent", "detached"):
        # A third child, spawned after the first two, leaves graphs and VT signatures as
        # they are without a CP signature.
        (cp_rng,) = rng.spawn(1)
        _, vel = setup.members[setup.target].signature.generate(setup.duration_s, cp_rng)
        cp_sigma = np.asarray(vel[: setup.n_samples], dtype=float)
    return graph, v_sigma, cp_sigma


def _seed_generators(
    seed: int | Sequence[int] | None, num_envs: int
) -> list[np.random.Generator] | None:
    """Per-trial generators as Gymnasium makes them; ``None`` keeps the current ones."""
    if seed is None:
        return None
    if isinstance(seed, int | np.integer):
        seeds = [int(seed) + b for b in range(num_envs)]
    else:
        seeds = [int(s) for s in seed]
        if len(seeds) != num_envs:
            raise CyberplayerError(f"got {len(seeds)} seeds for {num_envs} trials")
    return [seeding.np_random(s)[0] for s in seeds]


# ---------------------------------------------------------------------- the game


class VectorMirrorGame:
    """``B`` independent trials of :class:`MirrorGameEnv`, stepped at once with arrays.

    Same options, dynamics, observation and reward as :class:`MirrorGameEnv` (which is
    this class with ``B = 1``); all trials share the group, target, topology and mode
    but each draws its own graph and signatures. Every trial has the same length, so all
    are truncated together; there is no auto-reset: call :meth:`reset` again.

    Parameters
    ----------
    num_envs : int
        Number of trials ``B``, at least 1.
    actions : array_like, optional
        Acceleration of each action index: the paper's :data:`cyberplayer.policy.ACTIONS`
        (default) or a CP's scaled set (:func:`cyberplayer.policy.action_set`).
    actuation : Actuation, optional
        The CP's actuator between the commanded and the applied acceleration
        (:mod:`cyberplayer.policy.actuation`; default: none, the command applied as it
        is); its state, the last applied acceleration, starts at 0 at every reset.
    **kwargs
        The arguments of :class:`MirrorGameEnv`.

    Attributes
    ----------
    num_envs : int
        ``B``.
    single_observation_space, single_action_space : gymnasium.spaces.Space
        The spaces of one trial (those of :class:`MirrorGameEnv`).
    observation_space : gymnasium.spaces.Box
        Shape ``(B, 4N)``, float64.
    action_space : gymnasium.spaces.MultiDiscrete
        ``B`` action indices into :attr:`actions`.

    Notes
    -----
    Seeding follows Gymnasium's vector environments: ``reset(seed=s)`` seeds trial ``b``
    with ``s + b`` (or ``seed[b]`` for a list), so trial ``b`` is the episode that
    ``MirrorGameEnv.reset(seed=s + b)`` gives, for the same actions. ``reset()`` without a
    seed continues every trial's generator (fresh entropy the first time).

    Examples
    --------
    >>> game = VectorMirrorGame(4, max_neighbours=3, duration_s=2.0)
    >>> obs, info = game.reset(seed=0)
    >>> obs.shape, info["n_neighbours"].shape
    ((4, 12), (4,))
    >>> obs, reward, terminated, truncated, info = game.step(np.full(4, 8))
    >>> reward.shape, bool(terminated.any()), bool(truncated.any()), info["step"]
    ((4,), False, False, 1)
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "render_fps": 1.0 / DT}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_neighbours: int = 3,
        group: str | Group | None = None,
        members: Sequence[VirtualTrainerSpec] | None = None,
        target: int | None = None,
        topology: str | None = None,
        adjacency: ArrayLike | None = None,
        centre: int | None = None,
        p: float | None = None,
        duration_s: float = 15.0,
        mode: str = "shadow",
        reward_weights: Sequence[float] = DEFAULT_REWARD_WEIGHTS,
        cp_signature: str | None = None,
        cp_signature_lead: int = 0,
        target_lead: int = 0,
        actions: ArrayLike | None = None,
        target_degrees: str = "graph",
        actuation: Actuation = SET,
    ) -> None:
        if not isinstance(actuation, Actuation):
            raise CyberplayerError(f"actuation must be an Actuation, got {actuation!r}")
        #: The CP's actuation; its actuator turns commands into applied accelerations.
        self.actuation = actuation
        #: Acceleration of each action index (the paper's :data:`ACTIONS` unless a CP's
        #: own scaled set, :func:`cyberplayer.policy.action_set`).
        self.actions = ACTIONS if actions is None else action_set(action_scale(actions))
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer):
            raise CyberplayerError(f"num_envs must be an integer, got {num_envs!r}")
        if num_envs < 1:
            raise CyberplayerError(f"num_envs must be at least 1, got {num_envs}")
        self.num_envs = int(num_envs)
        self._actuator = actuation.actuator(self.num_envs)
        if cp_signature_lead < 0:
            raise CyberplayerError(f"cp_signature_lead must be >= 0, got {cp_signature_lead}")
        self._lead = int(cp_signature_lead)
        if target_lead < 0 or (target_lead and mode != "shadow"):
            raise CyberplayerError(
                f"target_lead must be >= 0 and needs mode='shadow', got {target_lead} ({mode})"
            )
        self._target_lead = int(target_lead)
        self._setup = s = _setup(
            max_neighbours,
            group,
            members,
            target,
            topology,
            adjacency,
            centre,
            p,
            duration_s,
            mode,
            reward_weights,
            cp_signature,
            target_degrees=target_degrees,
        )
        low, high = observation_mod.bounds(
            s.n_slots, observation_mod.signature_inputs(bool(cp_signature))
        )
        self.single_observation_space = spaces.Box(low, high, dtype=np.float64)
        self.single_action_space = spaces.Discrete(len(ACTIONS))
        B = self.num_envs
        self.observation_space = spaces.Box(
            np.tile(low, (B, 1)), np.tile(high, (B, 1)), dtype=np.float64
        )
        self.action_space = spaces.MultiDiscrete(np.full(B, len(ACTIONS)))
        target_params = s.members[s.target].params
        self._hkb = cast(
            tuple[float, float, float, float],
            tuple(float(getattr(target_params, n)) for n in ("omega", "alpha", "beta", "gamma")),
        )
        self._rngs: list[np.random.Generator] | None = None
        self._k = -1  # sample index of the current state; -1 before the first reset

    # -------------------------------------------------------------- properties

    @property
    def mode(self) -> str:
        """``"shadow"`` or ``"closed_loop"``."""
        return self._setup.mode

    @property
    def max_neighbours(self) -> int:
        """Number of neighbour slots ``N``; observations have ``4 N`` values."""
        return self._setup.n_slots

    @property
    def target(self) -> int:
        """Index of the target VT's seat in the group."""
        return self._setup.target

    @property
    def members(self) -> tuple[VirtualTrainerSpec, ...]:
        """The VTs of the group, in player order."""
        return self._setup.members

    @property
    def n_samples(self) -> int:
        """Samples per trial, ``n_steps(duration_s)``; an episode has one step fewer."""
        return self._setup.n_samples

    @property
    def graphs(self) -> NDArray[np.bool_]:
        """The current episode's graphs, shape ``(B, n, n)``, read-only."""
        self._require_reset()
        return self._graphs

    # ----------------------------------------------------------------- episode

    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        """Start new trials: draw graphs and signatures, put every agent at rest at 0.

        Parameters
        ----------
        seed : int or sequence of int, optional
            See the class Notes.
        options : dict, optional
            Unused; accepted for Gymnasium compatibility.

        Returns
        -------
        obs : ndarray, shape (B, 4N)
        info : dict
            See :meth:`step`.
        """
        rngs = _seed_generators(seed, self.num_envs)
        if rngs is not None:
            self._rngs = rngs
        elif self._rngs is None:
            children = np.random.SeedSequence().spawn(self.num_envs)
            self._rngs = [np.random.default_rng(c) for c in children]
        return self._start(self._rngs)

    def step(
        self, actions: ArrayLike
    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Advance every trial by one 0.03 s step.

        Parameters
        ----------
        actions : array_like of int, shape (B,)
            Indices into :attr:`actions`.

        Returns
        -------
        obs : ndarray, shape (B, 4N)
            Observations of the new state.
        reward : ndarray, shape (B,)
            Paper Eq. 1 on the new state.
        terminated : ndarray of bool, shape (B,)
            Always False (the task has no terminal state).
        truncated : ndarray of bool, shape (B,)
            True for every trial on the last step of the trial.
        info : dict
            ``t`` (s) and ``step`` of the new state, and per trial: ``graph``
            (``(B, n, n)``), ``n_neighbours`` M, ``target_position``,
            ``target_velocity``, ``neighbour_mean`` (mean position of the target's
            neighbours), ``cp_position``, ``cp_velocity``.
        """
        obs, reward = self._advance(self.actions[self.check_actions(actions)])
        done = self._k == self._setup.n_samples - 1
        B = self.num_envs
        return obs, reward, np.zeros(B, bool), np.full(B, done), self._info()

    def check_actions(self, actions: ArrayLike) -> NDArray[np.integer[Any]]:
        """``actions`` as ``B`` valid action indices; anything else raises
        :class:`~cyberplayer.core.errors.CyberplayerError`."""
        a = np.asarray(actions)
        if a.shape != (self.num_envs,) or a.dtype.kind not in "iu":
            raise CyberplayerError(
                f"actions must be {self.num_envs} integers, got {a.dtype} array of shape {a.shape}"
            )
        if a.size and (a.min() < 0 or a.max() >= len(ACTIONS)):
            raise CyberplayerError(f"actions must be in 0..{len(ACTIONS) - 1}, got {a.tolist()}")
        return a

    def step_unchecked(self, actions: NDArray[np.integer[Any]]) -> tuple[FloatArray, FloatArray]:
        """:meth:`step` without argument checks or ``info``: ``(obs, reward)`` only.

        For tight training loops that produce valid action indices themselves; the
        trial is over when :attr:`steps_left` reaches 0.
        """
        return self._advance(self.actions[actions])

    def step_accelerations(self, u: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """:meth:`step_unchecked` with the CP's commanded accelerations ``(B,)`` (units/s^2)
        instead of action indices: for players outside the discrete action set (e.g.
        :class:`cyberplayer.learn.vt_player.VirtualTrainerPlayer`, a continuous decoding)."""
        a = np.asarray(u, dtype=np.float64).reshape(self.num_envs)
        if not np.isfinite(a).all():
            raise CyberplayerError("CP accelerations must be finite")
        return self._advance(a)

    @property
    def steps_left(self) -> int:
        """Steps remaining in the current trials."""
        return self._setup.n_samples - 1 - self._k

    def positions(self) -> tuple[FloatArray, FloatArray]:
        """Current positions: the CP's ``(B,)`` and every VT's ``(B, n)``.

        In closed-loop mode the target's column holds its shadow copy.
        """
        if self._setup.mode == "shadow":
            return self._x, self._X[self._k]
        return self._x, self._xg

    def velocities(self) -> tuple[FloatArray, FloatArray]:
        """Current velocities: the CP's ``(B,)`` and every VT's ``(B, n)``.

        See :meth:`positions` for closed-loop mode.
        """
        if self._setup.mode == "shadow":
            return self._v, self._V[self._k]
        return self._v, self._vg

    def shadow_trajectories(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The whole shadow-mode trial, played at reset.

        Returns
        -------
        positions : ndarray (B, n, S)
            Every VT's position.
        reference : ndarray (B, S)
            The reward reference: the target's position (or, with
            ``cp_signature="detached"``, its detached copy's), ``target_lead`` samples ahead.
        neighbour_mean : ndarray (B, S)
            Mean position of the target's neighbours.
        """
        self._require_reset()
        if self._setup.mode != "shadow":
            raise CyberplayerError("shadow_trajectories() needs mode='shadow'")
        return self._X.transpose(1, 2, 0), self._Ytp.T, self._mean.T

    @property
    def target_neighbours(self) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
        """Slot indices ``(B, N)`` of the target's neighbours and the real-slot mask."""
        return self._idx, self._mask

    def close(self) -> None:
        """Nothing to release."""

    # --------------------------------------------------------------- internals

    def _require_reset(self) -> None:
        if self._k < 0:
            raise ResetNeeded("call reset() before step()")

    def _start(self, rngs: Sequence[np.random.Generator]) -> tuple[FloatArray, dict[str, Any]]:
        """Reset from one generator per trial (the single env passes its ``np_random``)."""
        s = self._setup
        B, n, N, S, tgt = self.num_envs, s.n_players, s.n_slots, s.n_samples, s.target
        drawn = [_draw_trial(s, rng) for rng in rngs]
        graphs = np.stack([g for g, _, _ in drawn])
        graphs.setflags(write=False)
        self._graphs = graphs
        self._graph0 = graphs[0]
        self._W = graphs_mod.neighbour_mean_matrix(graphs)
        self._W_target = np.ascontiguousarray(self._W[:, tgt, :])
        self._v_sigma = np.stack([vs for _, vs, _ in drawn])
        cp_draws = [cs for _, _, cs in drawn if cs is not None]
        self._cp_sigma = None
        if cp_draws:
            # Seen ``lead`` samples ahead (the CP's own intended motion, known in advance).
            cs = engine.signature_ahead(np.stack(cp_draws), self._lead)  # (B, S)
            self._cp_sigma = np.ascontiguousarray(cs.T)  # (S, B)
            if s.cp_signature == "detached" and s.mode == "closed_loop":
                # The shadow target, seen by nobody, becomes the detached copy.
                self._v_sigma[:, tgt] = np.stack(cp_draws)
        idx, mask = engine.neighbour_slots(graphs, tgt, N)
        self._idx, self._mask = idx, mask
        self._m = mask.sum(axis=1)
        self._m.setflags(write=False)
        self._neighbours0 = tuple(int(j) for j in idx[0, : self._m[0]])
        self._x = np.zeros(B)
        self._v = np.zeros(B)
        self._actuator.reset()
        self._xg = np.zeros((B, n))
        self._vg = np.zeros((B, n))
        if s.mode == "shadow":
            # Nothing depends on the CP: play the whole VT trial now, all trials at once.
            W, v_sigma, params, m = self._W, self._v_sigma, s.params, n
            if s.cp_signature == "detached":
                # One more player: a copy of the target seeing the target's neighbours
                # (its row of W), seen by nobody (a zero column), with the CP's signature.
                m = n + 1
                W = np.zeros((B, m, m))
                W[:, :n, :n] = self._W
                W[:, n, :n] = self._W[:, tgt, :]
                assert cp_draws
                v_sigma = np.concatenate([self._v_sigma, np.stack(cp_draws)[:, None, :]], axis=1)
                params = s.params.append(tgt)
            XT, VT = engine.play_vts(W, v_sigma, params, S)  # (B, m, S)
            X, V = XT.transpose(2, 0, 1), VT.transpose(2, 0, 1)  # (S, B, m) views
            ref = n if s.cp_signature == "detached" else tgt
            # Reward reference, optionally ``target_lead`` samples ahead (anticipation).
            ahead = np.minimum(np.arange(S) + self._target_lead, S - 1)
            self._Ytp = np.ascontiguousarray(X[ahead, :, ref])  # (S, B)
            self._Vtp = np.ascontiguousarray(V[ahead, :, ref])
            X, V = X[:, :, :n], V[:, :, :n]
            rows = np.arange(B)[:, None]
            self._Y = np.ascontiguousarray(X[:, rows, idx])  # (S, B, N)
            self._VY = np.ascontiguousarray(V[:, rows, idx])
            self._mean = engine.neighbour_mean_series(self._W_target, X.transpose(1, 2, 0)).T
            self._X, self._V = X, V
        self._k = 0
        self._y_tp = np.zeros(B)
        self._v_tp = np.zeros(B)
        self._nb_mean = np.zeros(B)
        y = np.zeros((B, N))
        return self._observe(self._x, self._v, y, y), self._info()

    def _advance(self, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Move every trial from sample ``k`` to ``k + 1`` with CP accelerations ``u``."""
        k = self._k
        s = self._setup
        if k < 0:
            raise ResetNeeded("call reset() before step()")
        if k >= s.n_samples - 1:
            raise ResetNeeded("the trial is over (truncated); call reset()")
        u = self._actuator.apply(u)
        if s.mode == "shadow":
            k1 = k + 1
            y, vy = self._Y[k1], self._VY[k1]
            self._y_tp, self._v_tp, self._nb_mean = self._Ytp[k1], self._Vtp[k1], self._mean[k1]
        else:
            # Synchronous update: the VTs react to the CP's state at k, which the target's
            # neighbours see in the target's seat; the shadow target keeps its own state.
            tgt = s.target
            x_seen = self._xg.copy()
            v_seen = self._vg.copy()
            x_seen[:, tgt] = self._x
            v_seen[:, tgt] = self._v
            nxt = engine.step(
                self._xg, self._vg, self._W, self._v_sigma[:, :, k], s.params, seen=(x_seen, v_seen)
            )
            self._xg, self._vg = nxt.x, nxt.v
            y = np.take_along_axis(self._xg, self._idx, axis=1)
            vy = np.take_along_axis(self._vg, self._idx, axis=1)
            self._y_tp = self._xg[:, tgt].copy()
            self._v_tp = self._vg[:, tgt].copy()
            self._nb_mean = engine.neighbour_mean_series(self._W_target, self._xg)
        reward = np.empty(self.num_envs)
        engine.cp_step_with_reward(
            self._x, self._v, u, self._hkb, self._y_tp, self._v_tp, s.weights, reward
        )
        self._k = k + 1
        return self._observe(self._x, self._v, y, vy), reward

    def _observe(self, x: FloatArray, v: FloatArray, y: FloatArray, vy: FloatArray) -> FloatArray:
        """The CP's observation at the current sample (:func:`cyberplayer.game.engine.observe`)."""
        sigma = None if self._cp_sigma is None else self._cp_sigma[self._k]
        return engine.observe(x, v, y, vy, self._mask, sigma)

    def _info(self) -> dict[str, Any]:
        return {
            "t": self._k * DT,
            "step": self._k,
            "graph": self._graphs.copy(),
            "n_neighbours": self._m.copy(),
            "target_position": self._y_tp.copy(),
            "target_velocity": self._v_tp.copy(),
            "neighbour_mean": np.array(self._nb_mean),
            "cp_position": self._x.copy(),
            "cp_velocity": self._v.copy(),
        }


class MirrorGameEnv(gym.Env[NDArray[Any], int | np.integer[Any]]):
    """A cyber player learning to play the multi-agent mirror game like a target VT.

    ## Description

    The mirror game of Lombardi, Liuzza & di Bernardo (2021): players move end effectors
    along a track ``[-0.5, 0.5]`` and try to move together with the players they see. The
    group is made of virtual trainers (VTs, HKB oscillators under the optimal control of
    paper Eq. 4 driven by a motor signature, :mod:`cyberplayer.game.optimal_control`)
    connected by an undirected graph (:mod:`cyberplayer.game.graphs`). The agent is a
    cyber player (CP): an HKB oscillator (paper Eq. 3) with the target VT's parameters
    (``omega = 0.75`` for VT4), moved by one classical RK4 step of 0.03 s per decision
    under the chosen acceleration; its position is clipped to the track after each step
    (its velocity is not). It must learn to move like the target VT, seeing only the
    target's neighbours.

    Two couplings (``mode``):

    * ``"shadow"`` (the paper's training and validation protocol, docs/original.md): the VTs,
      target included, play among themselves and never observe the CP; the CP observes
      the target's neighbours and is rewarded for matching the target. As nothing
      depends on the CP, the whole VT trial is simulated at :meth:`reset`.
    * ``"closed_loop"`` (what playing with people needs): the CP takes the target's seat,
      so the target's neighbours observe the CP in place of the target; a shadow copy of
      the target VT still plays, observing the same neighbours and observed by nobody,
      to provide the reward reference. The VTs are stepped at every :meth:`step`.

    All agents update synchronously: the state at ``t + 0.03`` s is computed from the
    states at ``t``.

    ## Action Space

    ``Discrete(9)``: the index of the CP's acceleration ``u`` (units/s^2) in
    :data:`cyberplayer.policy.ACTIONS`:

    | index | 0  | 1  | 2  | 3    | 4 | 5   | 6 | 7 | 8 |
    |-------|----|----|----|------|---|-----|---|---|---|
    | u     | -4 | -2 | -1 | -0.5 | 0 | 0.5 | 1 | 2 | 4 |

    ## Observation Space

    ``Box(4N,)`` of float64 (the simulation's precision; cast for a float32 network), for
    ``N = max_neighbours`` slots (12 values for ``N = 3``), laid out as
    :func:`cyberplayer.policy.build_observation`: the slot states interleaved, then the
    errors interleaved. With the CP at ``(x, v)`` and slot ``k = 1..N`` holding
    ``(y_k, v_k)``:

    | index        | name                                  | min  | max | unit    |
    |--------------|---------------------------------------|------|-----|---------|
    | 2k - 2       | ``y_k``, position of slot k           | -0.5 | 0.5 | units   |
    | 2k - 1       | ``v_k``, velocity of slot k           | -inf | inf | units/s |
    | 2N + 2k - 2  | ``x - y_k``, position error to slot k | -1   | 1   | units   |
    | 2N + 2k - 1  | ``v - v_k``, velocity error to slot k | -inf | inf | units/s |

    For ``N = 3``: ``(y1, v1, y2, v2, y3, v3, x - y1, v - v1, x - y2, v - v2, x - y3,
    v - v3)``. The target's ``M`` real neighbours in the episode's graph fill the first
    ``M`` slots in player order (increasing index); the other ``N - M`` slots are *ghosts*
    holding the CP's own ``(x, v)``, so their errors are 0 (paper section 3).

    If the target can have more than ``N`` neighbours: a fixed topology raises at
    construction; a random topology is redrawn until the target has at most ``N``
    (which conditions the graph distribution; never needed with
    ``N >= len(group) - 1``).

    ## Rewards

    Paper Eq. 1 with the multi-agent weights, on the state *after* the step (the CP's
    new state against the target VT's new state, and the acceleration just applied):

    ``r = -0.7 (x - y_TP)^2 - 0.3 (v - v_TP)^2 - 1e-4 u^2``  (always <= 0),

    where ``(y_TP, v_TP)`` is the target VT's state (its shadow copy in closed loop).
    Example: CP at ``x = 0.10, v = 0.20``, target at ``y_TP = 0.05, v_TP = 0.10`` after
    action 7 (``u = 2``): ``r = -0.7 * 0.05^2 - 0.3 * 0.10^2 - 1e-4 * 2^2
    = -0.00175 - 0.003 - 0.0004 = -0.00515`` (:func:`cyberplayer.game.engine.tracking_reward`).

    ## Starting State

    Every agent at rest at position 0 (docs/original.md), so the first observation is all
    zeros. Each reset draws a new graph (for ``topology="random"``; fixed topologies keep
    theirs) and new motor signatures for every VT.

    ## Episode End

    * Termination: never (the task has no terminal state).
    * Truncation: after ``n_steps(duration_s) - 1`` steps, when the trial's last sample
      is reached: 509 steps for 15 s, 2009 for 60 s. The environment truncates itself
      (no ``TimeLimit`` wrapper, as the length depends on ``duration_s``); stepping
      further raises :class:`gymnasium.error.ResetNeeded`.

    ``info`` (after :meth:`reset` and every :meth:`step`): ``t`` (s) and ``step`` of the
    new state, ``graph`` (a copy of the episode's adjacency, ``(n, n)`` bool),
    ``neighbours`` (the target's neighbours, player order), ``n_neighbours`` (M),
    ``target_position``, ``target_velocity``, ``neighbour_mean`` (mean position of the
    target's neighbours, the series the paper's metrics compare against),
    ``cp_position``, ``cp_velocity``.

    ## Arguments

    ``gymnasium.make("cyberplayer/MirrorGame-v0", max_neighbours=3, mode="shadow")``

    * ``max_neighbours`` (int, default 3): neighbour slots ``N >= 1``.
    * ``group`` (str, default ``"training"``): preset of :data:`cyberplayer.game.presets.GROUPS`
      (``"training"`` = VT1..VT4, ``"validation"`` = VT5, VT6, VT7, VT4) or a members list
      (``"5,6*2,4"``), or a :class:`~cyberplayer.game.group.Group`, whose topology and
      signatures are then the game's (``topology``, ``adjacency``, ``centre``, ``p`` not
      given).
    * ``members`` (list of :class:`~cyberplayer.game.presets.VirtualTrainerSpec`): a custom
      group instead of ``group``.
    * ``target`` (int, default last = the VT4 seat): index of the target VT.
    * ``topology`` (str, default ``"random"``, or ``"custom"`` when ``adjacency`` is
      given): a name of :data:`cyberplayer.game.graphs.TOPOLOGIES`; the random ones draw a new
      graph every episode, the others are fixed. ``centre`` (star hub), ``p``
      (Erdos-Renyi edge probability) and ``adjacency`` (custom matrix) as in
      :class:`cyberplayer.game.graphs.Topology`.
    * ``duration_s`` (float, default 15.0): trial length, seconds.
    * ``mode`` (str, default ``"shadow"``): ``"shadow"`` or ``"closed_loop"``.
    * ``reward_weights`` ((a, b, eta), default ``(0.7, 0.3, 1e-4)``).
    * ``cp_signature`` (default ``None``, the paper's CP): beyond the paper, append the
      CP's own motor-signature velocity (units/s) as observation index ``4N``:
      ``"target"`` (the target VT's own signature this trial), ``"independent"`` (a fresh
      draw from the target's signature model: validation and play) or ``"detached"``
      (training: the same fresh draw also drives a detached copy of the target, observing
      the target's neighbours and observed by nobody, which replaces the target as the
      reward reference; in closed loop that copy is the shadow target). See
      :data:`CP_SIGNATURES`.
    * ``cp_signature_lead`` (int, default 0): the signature input is taken this many
      samples ahead. ``target_lead`` (int, default 0, shadow mode): the reward compares
      the CP with the target's state this many samples ahead (anticipation).
    * ``render_mode`` (default None): ``"rgb_array"`` (:meth:`render` returns an RGB
      frame, a lane per player with the CP's dot in red, :mod:`cyberplayer.envs.render`)
      or ``"human"`` (a Matplotlib window, refused without a display). An instance's
      ``metadata["render_modes"]`` lists the modes it can render on this machine.
    * ``actuation`` (:class:`cyberplayer.policy.actuation.Actuation`, default the
      paper's): the CP's actuator between the commanded and the applied acceleration (a
      first-order lag, a jerk limit); with decoding ``"continuous"`` the action space is
      ``Box(1,)``, the commanded acceleration in [-4, 4] units/s^2. A model's own is
      ``actuation_of(policy)``.

    Bad values raise :class:`~cyberplayer.core.errors.CyberplayerError` (a ``ValueError``).

    Randomness: :meth:`reset` spawns two generators from ``self.np_random`` (seeded by
    ``super().reset(seed=seed)``), one for the graph and one for the signatures; the same
    seed gives the same episode.

    ## Version History

    * v0: initial version; later the render modes and the vector entry point
      (:class:`cyberplayer.envs.vector.MirrorGameVectorEnv`), observations and rewards
      unchanged.

    Examples
    --------
    >>> env = MirrorGameEnv(max_neighbours=3, duration_s=2.0)
    >>> obs, info = env.reset(seed=1)
    >>> obs.shape, float(abs(obs).max()), info["t"]
    ((12,), 0.0, 0.0)
    >>> obs, reward, terminated, truncated, info = env.step(8)
    >>> reward <= 0.0, terminated, truncated, round(info["t"], 2)
    (True, False, False, 0.03)
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 1.0 / DT}  # noqa: RUF012
    observation_space: spaces.Box
    action_space: spaces.Discrete

    def __init__(
        self,
        *,
        max_neighbours: int = 3,
        group: str | Group | None = None,
        members: Sequence[VirtualTrainerSpec] | None = None,
        target: int | None = None,
        topology: str | None = None,
        adjacency: ArrayLike | None = None,
        centre: int | None = None,
        p: float | None = None,
        duration_s: float = 15.0,
        mode: str = "shadow",
        reward_weights: Sequence[float] = DEFAULT_REWARD_WEIGHTS,
        cp_signature: str | None = None,
        cp_signature_lead: int = 0,
        target_lead: int = 0,
        render_mode: str | None = None,
        actuation: Actuation = SET,
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise CyberplayerError(
                f"unknown render_mode {render_mode!r}; choose None, 'rgb_array' or 'human'"
            )
        self._viewer = HumanViewer(1.0 / DT) if render_mode == "human" else None
        self.render_mode = render_mode
        if not has_display():
            # What this instance can render here (gymnasium's check_env makes each mode).
            self.metadata = {**type(self).metadata, "render_modes": ["rgb_array"]}
        self._game = VectorMirrorGame(
            1,
            max_neighbours=max_neighbours,
            group=group,
            members=members,
            target=target,
            topology=topology,
            adjacency=adjacency,
            centre=centre,
            p=p,
            duration_s=duration_s,
            mode=mode,
            reward_weights=reward_weights,
            cp_signature=cp_signature,
            cp_signature_lead=cp_signature_lead,
            target_lead=target_lead,
            actuation=actuation,
        )
        self.observation_space = self._game.single_observation_space
        self.action_space = self._game.single_action_space
        self._continuous = actuation.decoding != "set"
        if self._continuous:
            self.action_space = spaces.Box(  # type: ignore[assignment]
                ACTIONS[0], ACTIONS[-1], shape=(1,), dtype=np.float64
            )
        self._last = self._game.n_samples - 1
        self._u = np.zeros(1)

    @property
    def game(self) -> VectorMirrorGame:
        """The underlying one-trial :class:`VectorMirrorGame`."""
        return self._game

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        """Start a new trial; see the class docstring (Starting State)."""
        super().reset(seed=seed)
        obs, _ = self._game._start([self.np_random])
        if self._viewer is not None:
            self.render()
        return obs[0], self._info()

    def step(
        self, action: int | np.integer[Any]
    ) -> tuple[FloatArray, float, bool, bool, dict[str, Any]]:
        """Apply acceleration ``ACTIONS[action]`` for 0.03 s (through the actuation's
        actuator; with a ``"continuous"`` decoding ``action`` is the acceleration itself,
        clipped to [-4, 4]); see the class docstring."""
        if self._continuous:
            try:
                u = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
            except (TypeError, ValueError, IndexError):
                u = float("nan")
            if not np.isfinite(u):
                raise CyberplayerError(f"action must be a finite acceleration, got {action!r}")
            self._u[0] = min(max(u, ACTIONS[0]), ACTIONS[-1])
            return self._after_step()
        try:
            a = operator.index(action)
        except TypeError:
            raise CyberplayerError(f"action must be an integer index, got {action!r}") from None
        if not 0 <= a < 9:
            raise CyberplayerError(f"action must be in 0..8, got {a}")
        self._u[0] = ACTIONS[a]
        return self._after_step()

    def _after_step(self) -> tuple[FloatArray, float, bool, bool, dict[str, Any]]:
        obs, reward = self._game._advance(self._u)
        if self._viewer is not None:
            self.render()
        return obs[0], float(reward[0]), False, self._game._k == self._last, self._info()

    def render(self) -> NDArray[np.uint8] | None:
        """The current state as a picture (:func:`cyberplayer.envs.render.frame`).

        ``"rgb_array"``: returns the frame, uint8 of shape ``(24 (n + 1), 320, 3)``: a
        lane per VT, then the CP's (red). ``"human"``: shows it (also done by every
        :meth:`reset` and :meth:`step`) and returns None. No render mode: None.
        """
        if self.render_mode is None:
            gym.logger.warn("render() needs a render_mode ('rgb_array' or 'human') at construction")
            return None
        self._game._require_reset()
        cp_x, vt_x = self._game.positions()
        img = frame(float(cp_x[0]), vt_x[0], self._game.target)
        if self._viewer is not None:
            self._viewer.show(img)
            return None
        return img

    def close(self) -> None:
        """Close the ``"human"`` window, if any."""
        if self._viewer is not None:
            self._viewer.close()

    def _info(self) -> dict[str, Any]:
        g = self._game
        return {
            "t": g._k * DT,
            "step": g._k,
            "graph": g._graph0.copy(),
            "neighbours": g._neighbours0,
            "n_neighbours": int(g._m[0]),
            "target_position": float(g._y_tp[0]),
            "target_velocity": float(g._v_tp[0]),
            "neighbour_mean": float(g._nb_mean[0]),
            "cp_position": float(g._x[0]),
            "cp_velocity": float(g._v[0]),
        }
