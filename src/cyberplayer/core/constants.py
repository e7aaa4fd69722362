"""Constants of the mirror game shared by every layer (docs/original.md, "Time, units, bounds")."""

import math

#: Update period of every agent, seconds (VT horizon, CP integration step, signature step).
DT: float = 0.03
#: The end effector moves on a track of length 1 centred at 0 (arbitrary units).
X_MIN: float = -0.5
X_MAX: float = 0.5

#: Ways of coupling the CP to the group: ``shadow`` (the paper's protocol: the CP observes
#: the target's neighbours, nobody observes the CP) and ``closed_loop`` (the CP in the
#: target's seat, observed by the target's neighbours, as in play with people).
MODES: tuple[str, ...] = ("shadow", "closed_loop")

#: Magnitudes of a validation's random CP actions (``ValidationConfig.random_actions``):
#: ``paper`` (the paper's nine accelerations, whatever the CP's action scale) or ``own``
#: (the CP's own, scaled, action set).
RANDOM_ACTIONS: tuple[str, ...] = ("paper", "own")

#: Inverse-STFT layout of the original signature generator: frame length and hop (samples).
FRAME_LEN: int = 60
HOP: int = 15


def n_steps(duration_s: float) -> int:
    """Number of 0.03 s samples in a trial of ``duration_s`` seconds.

    The original ties the trial length to its signature generator: ``F = ceil((T / DT) / HOP
    - 3)`` short-time Fourier frames give ``FRAME_LEN + HOP * (F - 1)`` samples
    (docs/original.md, "Motor signature"). Durations too short for one frame give one frame.

    >>> n_steps(60.0), n_steps(15.0)
    (2010, 510)
    """
    if not math.isfinite(duration_s) or duration_s <= 0:
        raise ValueError(f"duration must be a positive number of seconds, got {duration_s!r}")
    frames = max(1, math.ceil(round(duration_s / DT, 9) / HOP - 3))
    return FRAME_LEN + HOP * (frames - 1)
