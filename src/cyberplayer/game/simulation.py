"""The group simulator: virtual trainers playing the multi-agent mirror game.

Every agent is updated every 0.03 s, synchronously, by the group engine
(:func:`cyberplayer.game.engine.step`): each agent's next state is computed from the current
states of all, then all are replaced at once. All agents start at rest at 0; the position
is clipped to the track after every step (docs/original.md, "Time, units, bounds").

Arrays follow one convention: ``(trials, agents, samples)`` for trajectories and
``(trials, agents, agents)`` for graphs; many trials are stepped at once.

Randomness: one root :class:`numpy.random.SeedSequence` from the seed is spawned into one
child per trial, each child into (graph, signatures); so trial ``k`` of a run is the same
whatever the number of trials.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm.auto import tqdm

from cyberplayer.core.constants import DT, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.core.limits import require_memory
from cyberplayer.game import engine
from cyberplayer.game import graphs as graphs_mod
from cyberplayer.game.optimal_control import VTParams
from cyberplayer.game.presets import VirtualTrainerSpec
from cyberplayer.game.sparse_graphs import SPARSE_FROM, neighbour_mean_operator, sparse_graph

FloatArray = NDArray[np.float64]


def stack_params(members: Sequence[VirtualTrainerSpec]) -> VTParams:
    """The members' parameters as one :class:`VTParams` of arrays, shape ``(members,)``."""
    return VTParams.stack([m.params for m in members])


@dataclass
class SimulationResult:
    """Trajectories of a batch of simulated trials.

    Attributes
    ----------
    t : ndarray, shape (samples,)
        Time of each sample, seconds (0, 0.03, ...).
    x, v : ndarray, shape (trials, agents, samples)
        Positions (track units, in [-0.5, 0.5]) and velocities (units/s).
    sigma_x, sigma_v : ndarray, shape (trials, agents, samples)
        The motor-signature reference each agent was given.
    graphs : ndarray of bool, shape (trials, agents, agents), or tuple of sparse matrices
        The interaction graph of each trial; for groups of at least
        :data:`~cyberplayer.game.sparse_graphs.SPARSE_FROM` players one
        :class:`scipy.sparse.csr_array` per trial.
    names : tuple of str
        Agent labels.
    seed : int
        Root seed of the run.
    config : dict
        Everything needed to repeat the run (written to ``meta.json``).
    """

    t: FloatArray
    x: FloatArray
    v: FloatArray
    sigma_x: FloatArray
    sigma_v: FloatArray
    graphs: NDArray[np.bool_] | tuple[Any, ...]
    names: tuple[str, ...]
    seed: int
    config: dict[str, object] = field(default_factory=dict)

    @property
    def n_trials(self) -> int:
        """Number of trials."""
        return int(self.x.shape[0])

    @property
    def is_sparse(self) -> bool:
        """Whether the graphs are sparse matrices (a large group)."""
        return not isinstance(self.graphs, np.ndarray)

    def neighbour_mean(self, agent: int) -> FloatArray:
        """Mean position of ``agent``'s neighbours in each trial, shape (trials, samples)."""
        if self.is_sparse:
            return np.stack(
                [
                    self.x[k, A.indices[A.indptr[agent] : A.indptr[agent + 1]]].mean(axis=0)
                    for k, A in enumerate(self.graphs)
                ]
            )
        W = graphs_mod.neighbour_mean_matrix(self.graphs)
        return engine.neighbour_mean_series(W[:, agent, :], self.x)


def trial_seeds(seed: int, n_trials: int) -> list[tuple[np.random.Generator, np.random.Generator]]:
    """Per-trial (graph, signature) generators spawned from one root seed."""
    root = np.random.SeedSequence(seed)
    out = []
    for child in root.spawn(n_trials):
        g, s = child.spawn(2)
        out.append((np.random.default_rng(g), np.random.default_rng(s)))
    return out


def simulate(
    members: Sequence[VirtualTrainerSpec],
    *,
    duration_s: float = 60.0,
    n_trials: int = 1,
    topology: str = "random",
    seed: int = 0,
    adjacency: NDArray[np.bool_] | None = None,
    topology_options: dict[str, object] | None = None,
    progress: bool | None = False,
    dt: float = DT,
) -> SimulationResult:
    """Simulate ``n_trials`` trials of the mirror game played by ``agents``, all at once.

    Parameters
    ----------
    members : sequence of VirtualTrainerSpec
        The players (at least two).
    duration_s : float
        Trial length in seconds; the number of samples is :func:`cyberplayer.core.constants.n_steps`
        (60 s gives 2010).
    n_trials : int
        Number of independent trials.
    topology : str
        A name of :data:`cyberplayer.game.graphs.TOPOLOGIES`; ``"random"`` draws a new graph of
        the original kind for every trial, ``"custom"`` uses ``adjacency``.
    seed : int
        Root seed; the same seed gives the same result.
    progress : bool or None
        Show a progress bar over time steps (``None``: only on a terminal).

    Returns
    -------
    SimulationResult
    """
    n = len(members)
    if n < 2:
        raise CyberplayerError(f"a group needs at least two players, got {n}")
    if n_trials < 1:
        raise CyberplayerError(f"the number of trials must be at least 1, got {n_trials}")
    try:
        steps = n_steps(duration_s)
    except ValueError as exc:
        raise CyberplayerError(str(exc)) from None
    # x, v, signature position and velocity per trial, player and sample, plus the graphs
    # (dense ones; a large group's sparse graphs grow with their edges).
    sparse = n >= SPARSE_FROM
    what = f"simulating {n_trials} trial(s) of {steps} samples with {n} players"
    require_memory(8.0 * n_trials * n * (4 * steps + (0 if sparse else n)), what)
    rngs = trial_seeds(seed, n_trials)
    opts = dict(topology_options or {})
    graphs: NDArray[np.bool_] | tuple[Any, ...]
    if sparse:
        topo = graphs_mod.Topology(topology, adjacency=adjacency, **opts)  # type: ignore[arg-type]
        graphs = tuple(sparse_graph(topo, n, g_rng) for g_rng, _ in rngs)
        W = neighbour_mean_operator(graphs)
    else:
        graphs = np.stack(
            [
                graphs_mod.make_topology(topology, n, rng=g_rng, adjacency=adjacency, **opts)  # type: ignore[arg-type]
                for g_rng, _ in rngs
            ]
        ).astype(bool)
        W = graphs_mod.neighbour_mean_matrix(graphs)

    sigma_x = np.empty((n_trials, n, steps))
    sigma_v = np.empty((n_trials, n, steps))
    for k, (_, s_rng) in enumerate(rngs):
        for i, member in enumerate(members):
            px, pv = member.signature.generate(duration_s, s_rng)
            sigma_x[k, i], sigma_v[k, i] = px[:steps], pv[:steps]

    params = stack_params(members)
    bar = tqdm(
        total=steps - 1,
        disable=not progress if progress is not None else None,
        desc="simulating",
        unit="step",
        leave=False,
    )
    with bar:
        if sparse:
            x = np.zeros((n_trials, n, steps))
            v = np.zeros((n_trials, n, steps))
            for s in range(steps - 1):
                nxt = engine.step(x[:, :, s], v[:, :, s], W, sigma_v[:, :, s], params, dt=dt)
                x[:, :, s + 1], v[:, :, s + 1] = nxt.x, nxt.v
                bar.update(1)
        else:  # the same steps in one compiled loop
            x, v = engine.play_vts(W, sigma_v, params, steps, dt=dt, progress=bar)
    config: dict[str, object] = {
        "agents": [m.describe() for m in members],
        "duration_s": duration_s,
        "n_samples": steps,
        "dt": dt,
        "n_trials": n_trials,
        "topology": topology,
        "topology_options": opts,
        "seed": seed,
    }
    return SimulationResult(
        t=np.arange(steps, dtype=np.float64) * dt,
        x=x,
        v=v,
        sigma_x=sigma_x,
        sigma_v=sigma_v,
        graphs=graphs,
        names=tuple(m.name for m in members),
        seed=seed,
        config=config,
    )
