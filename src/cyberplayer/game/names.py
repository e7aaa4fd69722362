"""The game's named choices: VT roles, groups of the paper's VTs, interaction-graph
topologies and the kinematic features of signatures. Plain Python (no NumPy, no Numba,
no SciPy), so that the command line offers them as choices before it imports the game;
:mod:`cyberplayer.game.presets`, :mod:`cyberplayer.game.graphs` and
:mod:`cyberplayer.game.signature.fit` give the same names."""

from __future__ import annotations

#: A virtual trainer's role in the group.
ROLES: tuple[str, ...] = ("joint_improviser", "leader", "follower")

#: Named groups of paper VTs (group name -> VT numbers; the target VT4 last).
GROUPS: dict[str, tuple[int, ...]] = {
    "training": (1, 2, 3, 4),
    "validation": (5, 6, 7, 4),
    "all": (1, 2, 3, 5, 6, 7, 4),
}

#: Names accepted by :class:`~cyberplayer.game.graphs.Topology`,
#: :func:`~cyberplayer.game.graphs.make_topology` and
#: :func:`~cyberplayer.game.graphs.sample_graphs`.
TOPOLOGIES: tuple[str, ...] = (
    "complete",
    "ring",
    "path",
    "star",
    "random",
    "erdos-renyi",
    "custom",
)

#: Kinematic features known to :func:`~cyberplayer.game.signature.fit.feature_values`.
FEATURES: tuple[str, ...] = ("velocity", "position", "speed", "acceleration")
