"""The cyber player's actions: nine accelerations, their scaled sets, epsilon-greedy choice.

Nine accelerations (units/s^2) indexed 0..8 (docs/original.md, "Cyber player")::

    index          0    1    2     3    4    5    6    7    8
    acceleration  -4   -2   -1  -0.5    0  0.5    1    2    4
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.errors import CyberplayerError

__all__ = [
    "ACTIONS",
    "ACTION_SCALE_RANGE",
    "action_scale",
    "action_set",
    "epsilon_greedy",
    "exploration_draws",
]

#: The CP's accelerations (units/s^2): a maximum of 4 and its halves, quarters, eighths.
ACTIONS: NDArray[np.float64] = np.array([-4, -2, -1, -0.5, 0, 0.5, 1, 2, 4], float)
ACTIONS.setflags(write=False)
#: Scales a CP's action set may have: ``scale * ACTIONS`` (1 is the paper's set).
ACTION_SCALE_RANGE: tuple[float, float] = (0.25, 16.0)


def action_set(scale: float = 1.0) -> NDArray[np.float64]:
    """The nine accelerations ``scale * ACTIONS`` (read-only); a CP for a fast mover needs
    more than the paper's maximum of 4 (``DQNConfig.action_range``).

    >>> action_set(2.5).tolist()
    [-10.0, -5.0, -2.5, -1.25, 0.0, 1.25, 2.5, 5.0, 10.0]
    """
    lo, hi = ACTION_SCALE_RANGE
    if isinstance(scale, bool) or not (isinstance(scale, int | float) and lo <= scale <= hi):
        raise CyberplayerError(f"action scale must be a number in [{lo:g}, {hi:g}], got {scale!r}")
    if scale == 1.0:
        return ACTIONS
    out = np.asarray(ACTIONS * float(scale), dtype=np.float64)
    out.setflags(write=False)
    return out


def action_scale(actions: ArrayLike, where: str = "actions") -> float:
    """The scale ``s`` of an action set ``s * ACTIONS``; anything else raises one line.

    >>> action_scale([-8, -4, -2, -1, 0, 1, 2, 4, 8])
    2.0
    """
    try:
        a = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError):
        a = np.zeros(0)
    lo, hi = ACTION_SCALE_RANGE
    scale = float(a[-1] / ACTIONS[-1]) if a.shape == ACTIONS.shape else float("nan")
    if not (lo <= scale <= hi) or not np.allclose(a, scale * ACTIONS, rtol=1e-9, atol=0.0):
        raise CyberplayerError(
            f"{where}: actions must be the game's {ACTIONS.tolist()} units/s^2 "
            f"times a scale in [{lo:g}, {hi:g}] (the action set s * ACTIONS), "
            f"got {np.ravel(a).tolist()}"
        )
    return scale


def epsilon_greedy(
    q: ArrayLike, rng: np.random.Generator | None = None, epsilon: float = 0.0
) -> NDArray[np.intp]:
    """Choose action indices from Q-values, exploring with probability ``epsilon``.

    Parameters
    ----------
    q : array_like, shape (batch, n_actions)
        Action values.
    rng : numpy.random.Generator, optional
        Source of the exploration draws; required when ``epsilon > 0``.
    epsilon : float
        Probability in [0, 1] that a row takes an action drawn uniformly from all
        ``n_actions`` (possibly the greedy one) instead of the greedy action.

    Returns
    -------
    ndarray of intp, shape (batch,)
        Greedy actions are ``argmax`` over the row, ties going to the lowest index.

    Notes
    -----
    With ``epsilon > 0`` each call draws ``batch`` uniforms (explore or not), then
    ``batch`` integers (the random actions), whatever the outcome, so that a seeded
    generator gives the same stream for the same sequence of calls. ``epsilon = 0``
    draws nothing.

    Examples
    --------
    >>> epsilon_greedy([[1.0, 3.0, 3.0], [0.0, 0.0, -1.0]]).tolist()
    [1, 0]
    """
    qa = np.asarray(q, dtype=np.float64)
    if qa.ndim != 2 or qa.shape[1] == 0:
        raise CyberplayerError(f"Q-values must have shape (batch, n_actions), got {qa.shape}")
    greedy = np.argmax(qa, axis=1)
    if float(epsilon) == 0.0:
        _check_epsilon(epsilon)
        return greedy
    explore, random_action = exploration_draws(qa.shape[0], qa.shape[1], rng, epsilon)
    return np.where(explore, random_action, greedy)


def _check_epsilon(epsilon: float) -> float:
    eps = float(epsilon)
    if not 0.0 <= eps <= 1.0:
        raise CyberplayerError(f"epsilon must be in [0, 1], got {epsilon!r}")
    return eps


def exploration_draws(
    batch: int, n_actions: int, rng: np.random.Generator | None, epsilon: float
) -> tuple[NDArray[np.bool_], NDArray[np.intp]]:
    """The random-action draws of :func:`epsilon_greedy` for ``batch`` rows: which rows
    explore (probability ``epsilon``) and the uniformly drawn action index of every row,
    in that order (``batch`` uniforms, then ``batch`` integers) whatever the outcome."""
    eps = _check_epsilon(epsilon)
    if rng is None:
        raise CyberplayerError(
            f"epsilon = {eps} > 0 needs a numpy.random.Generator (rng) for exploration"
        )
    explore = rng.random(batch) < eps
    return explore, rng.integers(0, n_actions, size=batch)
