"""The group simulator: virtual trainers playing the multi-agent mirror game.

Every agent is updated every 0.03 s, synchronously: each agent's next state is computed
from the current states of all agents, then all are replaced at once (REFERENCE.md).
A virtual trainer's inputs at each step are (REFERENCE.md, "Virtual trainer")::

    r_p     = mean neighbour position + mean neighbour velocity * dt
    r_v     = mean neighbour velocity
    v_sigma = the VT's own signature velocity at this step

with unweighted means over the VT's graph neighbours. All agents start at rest at 0; the
position is clipped to the track after every step.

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

from . import graphs as graphs_mod
from .constants import DT, X_MAX, X_MIN, n_steps
from .errors import CyberplayerError
from .optimal_control import optimal_control_step
from .presets import VirtualTrainerSpec

FloatArray = NDArray[np.float64]

_PARAM_NAMES = ("omega", "theta_p", "theta_s", "theta_v", "alpha", "beta", "gamma", "eta")


def stack_params(agents: Sequence[VirtualTrainerSpec]) -> dict[str, Any]:
    """Per-agent trainer parameters as arrays of shape ``(agents,)``, keyed by name."""
    return {
        name: np.array([getattr(a.params, name) for a in agents], dtype=float)
        for name in _PARAM_NAMES
    }


def neighbour_references(
    W: FloatArray, x: FloatArray, v: FloatArray, dt: float = DT
) -> tuple[FloatArray, FloatArray]:
    """Position and velocity references of every agent from its neighbours.

    Parameters
    ----------
    W : ndarray, shape (..., n, n)
        Row-normalised neighbour matrix (``W[i, j] = 1 / deg(i)`` for neighbours).
    x, v : ndarray, shape (..., n)
        Current positions and velocities.

    Returns
    -------
    r_p, r_v : ndarray, shape (..., n)
        ``r_v = W v`` and ``r_p = W x + dt W v``: the neighbours' mean position predicted
        at the end of the horizon (REFERENCE.md).
    """
    mean_x = np.einsum("...ij,...j->...i", W, x)
    mean_v = np.einsum("...ij,...j->...i", W, v)
    return mean_x + dt * mean_v, mean_v


def vt_step(
    x: FloatArray,
    v: FloatArray,
    W: FloatArray,
    v_sigma: FloatArray,
    params: dict[str, Any],
    dt: float = DT,
    *,
    x_seen: FloatArray | None = None,
    v_seen: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """One synchronous step of a group of virtual trainers (clipped to the track).

    ``x, v, v_sigma`` have shape ``(..., n)``; ``W`` shape ``(..., n, n)``; each entry of
    ``params`` broadcasts against ``(..., n)``. Every VT steers its own state ``(x, v)``
    towards references computed from the states the others *see*, ``(x_seen, v_seen)``
    (default: ``(x, v)``); closed-loop play writes the CP's state into a seat of ``seen``.
    """
    r_p, r_v = neighbour_references(
        W, x if x_seen is None else x_seen, v if v_seen is None else v_seen, dt
    )
    x_next, v_next = optimal_control_step(x, v, r_p, r_v, v_sigma, dt=dt, **params)
    return np.clip(x_next, X_MIN, X_MAX), v_next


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
    graphs : ndarray of bool, shape (trials, agents, agents)
        The interaction graph of each trial.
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
    graphs: NDArray[np.bool_]
    names: tuple[str, ...]
    seed: int
    config: dict[str, object] = field(default_factory=dict)

    @property
    def n_trials(self) -> int:
        """Number of trials."""
        return int(self.x.shape[0])

    def neighbour_mean(self, agent: int) -> FloatArray:
        """Mean position of ``agent``'s neighbours in each trial, shape (trials, samples)."""
        A = self.graphs[:, agent, :].astype(float)
        return np.einsum("tj,tjs->ts", A / A.sum(axis=1, keepdims=True), self.x)


def trial_seeds(seed: int, n_trials: int) -> list[tuple[np.random.Generator, np.random.Generator]]:
    """Per-trial (graph, signature) generators spawned from one root seed."""
    root = np.random.SeedSequence(seed)
    out = []
    for child in root.spawn(n_trials):
        g, s = child.spawn(2)
        out.append((np.random.default_rng(g), np.random.default_rng(s)))
    return out


def simulate(
    agents: Sequence[VirtualTrainerSpec],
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
    agents : sequence of VirtualTrainerSpec
        The players (at least two).
    duration_s : float
        Trial length in seconds; the number of samples is :func:`cyberplayer.constants.n_steps`
        (60 s gives 2010).
    n_trials : int
        Number of independent trials.
    topology : str
        A name of :data:`cyberplayer.graphs.TOPOLOGIES`; ``"random"`` draws a new graph of
        the original kind for every trial, ``"custom"`` uses ``adjacency``.
    seed : int
        Root seed; the same seed gives the same result.
    progress : bool or None
        Show a progress bar over time steps (``None``: only on a terminal).

    Returns
    -------
    SimulationResult
    """
    n = len(agents)
    if n < 2:
        raise CyberplayerError(f"a group needs at least two players, got {n}")
    if n_trials < 1:
        raise CyberplayerError(f"the number of trials must be at least 1, got {n_trials}")
    try:
        steps = n_steps(duration_s)
    except ValueError as exc:
        raise CyberplayerError(str(exc)) from None
    rngs = trial_seeds(seed, n_trials)
    opts = dict(topology_options or {})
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
        for i, agent in enumerate(agents):
            px, pv = agent.signature.generate(duration_s, s_rng)
            sigma_x[k, i], sigma_v[k, i] = px[:steps], pv[:steps]

    params = stack_params(agents)
    x = np.zeros((n_trials, n, steps))
    v = np.zeros((n_trials, n, steps))
    for s in tqdm(range(steps - 1), disable=not progress if progress is not None else None,
                  desc="simulating", unit="step", leave=False):  # fmt: skip
        x[:, :, s + 1], v[:, :, s + 1] = vt_step(
            x[:, :, s], v[:, :, s], W, sigma_v[:, :, s], params, dt
        )
    config: dict[str, object] = {
        "agents": [a.describe() for a in agents],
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
        names=tuple(a.name for a in agents),
        seed=seed,
        config=config,
    )
