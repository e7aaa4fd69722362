"""How large a CP's accelerations must be: the action scale of its target.

The paper's CP picks one of nine accelerations, at most 4 units/s^2
(:data:`cyberplayer.policy.ACTIONS`). That covers the built-in VTs (the 99th percentile of
VT4's |acceleration| in its training group is about 2) and the slow movers of the
mirror-game recordings (2.0-3.2), but not a fast mover: a VT carrying the signature of a
``reference1.mat`` person accelerates at 6.6-10 units/s^2 in its 99th percentile, and a
CP limited to 4 cannot follow it.

:func:`calibrate_action_scale` plays the training group with the target in simulation
and scales the action set so that its largest action covers the target's 99th
percentile::

    q99   = 99th percentile of |dv/dt| of the target, pooled over n_trials trials
    scale = max(1, q99 / 4), rounded up to a multiple of 1/4

so a target the paper's set already covers keeps it (scale 1, bit for bit the paper's
actions), and every other target gets the paper's nine accelerations times ``scale``
(:func:`cyberplayer.policy.action_set`). The calibration seed is fixed, so a target
always gets the same scale.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.presets import VirtualTrainerSpec
from cyberplayer.learn.anticipation import CALIBRATION_SEED
from cyberplayer.policy import ACTION_SCALE_RANGE, ACTIONS

#: Percentile of the target's |acceleration| the largest action must cover.
QUANTILE = 99.0
#: Scales are rounded up to a multiple of this.
STEP = 0.25


@dataclass(frozen=True)
class ActionCalibration:
    """Result of :func:`calibrate_action_scale`.

    Attributes
    ----------
    scale : float
        The action scale (the CP's accelerations are ``scale * ACTIONS``).
    target_accel_q99 : float
        99th percentile of the target's |acceleration|, units/s^2.
    n_trials, duration_s, seed
        The calibration trials.
    """

    scale: float
    target_accel_q99: float
    n_trials: int
    duration_s: float
    seed: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (``meta.json``)."""
        return asdict(self)


def scale_for(q99: float) -> float:
    """The action scale whose largest action covers an acceleration ``q99``.

    >>> scale_for(2.0), scale_for(4.0), scale_for(9.46)
    (1.0, 1.0, 2.5)
    """
    if not (math.isfinite(q99) and q99 >= 0):
        raise CyberplayerError(f"acceleration percentile must be finite and >= 0, got {q99!r}")
    hi = ACTION_SCALE_RANGE[1]
    raw = q99 / float(ACTIONS[-1])
    return float(min(hi, max(1.0, math.ceil(raw / STEP - 1e-9) * STEP)))


def calibrate_action_scale(
    members: Sequence[VirtualTrainerSpec],
    *,
    topology: str = "random",
    n_trials: int = 40,
    duration_s: float = 60.0,
    seed: int = CALIBRATION_SEED,
) -> ActionCalibration:
    """Measure the target's (last member's) accelerations in simulation; derive the scale.

    About 2 s for 40 trials of 60 s in a group of four.

    Examples
    --------
    The built-in VT4 is covered by the paper's actions:

    >>> from cyberplayer.game.presets import group
    >>> calibrate_action_scale(group("training"), n_trials=5).scale
    1.0
    """
    from cyberplayer.game.simulation import simulate

    if n_trials < 1:
        raise CyberplayerError(f"calibration needs at least one trial, got {n_trials}")
    res = simulate(
        list(members), duration_s=duration_s, n_trials=n_trials, topology=topology, seed=seed
    )
    v = np.asarray(res.v)[:, -1]
    q99 = float(np.percentile(np.abs(np.diff(v, axis=-1)) / DT, QUANTILE))
    return ActionCalibration(scale_for(q99), q99, int(n_trials), float(duration_s), int(seed))
