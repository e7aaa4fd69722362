"""How far ahead a signature-driven CP should aim: the anticipation lead of its target.

A signature-driven CP learns from a *detached copy* of its target VT: the same control law
and an independent draw of the same motor signature, watching the same neighbours, but
watched by nobody (shadow mode; see :data:`cyberplayer.envs.mirror_game.CP_SIGNATURES`).
The real target is followed by its neighbours and so lags them less than the copy does.
How much less depends on the target: a VT with a strong, fast signature drives its
neighbours (the built-in VT4: the copy lags the target by about 4.5 samples), a slow mover
mostly follows them (``reference2.mat`` recording 1: about 0.75 samples).

:func:`calibrate_lead` measures that delay in simulation and turns it into the lead of the
training reward and of the CP's signature input::

    d = lag of the copy behind the target (samples), pooled over n_trials trials
    lead = round(gain * d),    gain = 5/4

``d`` is the difference of the peaks of the trial-averaged normalised cross-covariances
(target vs neighbour mean and copy vs neighbour mean, paper section 4.2), each refined by
parabolic interpolation, so it resolves fractions of a sample.

The gain is empirical (docs/lab/experiments.md, "The lead calibrated per target"): a
trained CP lags the copy it imitates a little more than the copy lags the target.
``5/4`` turns the measured delays of the two targets it was chosen on into the leads that
passed validation (built-in VT4: ``d`` 4.3-5.1 over calibration seeds -> 6;
``reference2.mat@1``: ``d`` 0.66-0.91 -> 1); held-out
recordings are reported there. The calibration seed is fixed, so a target always gets the
same lead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.analysis import metrics as M
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.presets import VirtualTrainerSpec
from cyberplayer.game.presets import group as group_preset

#: Root seed of the calibration trials: fixed, so the lead is a property of the target VT
#: and the group, not of a training seed.
CALIBRATION_SEED = 20_210_611
#: Lead per sample of measured delay (module docstring).
GAIN = 1.25
#: Calibration trials played at once (trial b is always on seed + b, whatever the batch).
_BATCH = 25


@dataclass(frozen=True)
class LeadCalibration:
    """Result of :func:`calibrate_lead`.

    Attributes
    ----------
    lead : int
        Anticipation lead, samples of 0.03 s.
    copy_delay : float
        How much the detached copy lags the target, samples (``d``).
    target_lag_s, copy_lag_s : float
        Pooled cross-covariance lag of the target and of the copy behind the mean position
        of the target's neighbours, s (negative: behind).
    gain : float
    n_trials : int
    duration_s : float
    seed : int
    """

    lead: int
    copy_delay: float
    target_lag_s: float
    copy_lag_s: float
    gain: float
    n_trials: int
    duration_s: float
    seed: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (``meta.json``)."""
        return asdict(self)


def _pooled_peak(curve: NDArray[np.float64], lags_s: NDArray[np.float64]) -> float:
    """Lag (s) of the peak of the trial-averaged cross-covariance, parabolic refinement."""
    c = np.nanmean(curve, axis=0)
    k = int(np.nanargmax(c))
    dt = float(lags_s[1] - lags_s[0])
    if 0 < k < c.size - 1:
        a, b, e = c[k - 1], c[k], c[k + 1]
        den = a - 2.0 * b + e
        shift = 0.5 * (a - e) / den if den < 0 else 0.0
    else:
        shift = 0.0
    return float(lags_s[k] + shift * dt)


#: Most player-steps (trials x steps x players) a lead calibration may play: 16 players
#: at the default 200 trials of 60 s (about 40 s on one core); beyond it the command
#: would sit silent for minutes, so it is refused with the estimate.
MAX_CALIBRATION_WORK = 200 * 2000 * 16


def calibrate_lead(
    members: Sequence[VirtualTrainerSpec] | None = None,
    *,
    group: str = "training",
    topology: str = "random",
    max_neighbours: int = 3,
    n_trials: int = 200,
    duration_s: float = 60.0,
    seed: int = CALIBRATION_SEED,
    gain: float = GAIN,
    progress: bool | None = False,
) -> LeadCalibration:
    """Measure how much a detached copy of the target lags the target; derive the lead.

    Parameters
    ----------
    members : sequence of VirtualTrainerSpec, optional
        The group, target last (default: the ``group`` preset).
    group, topology : str
        Group preset and interaction graph (the training set-up).
    max_neighbours : int
        The CP's neighbour slots (a random graph gives the target at most this many).
    n_trials, duration_s : int, float
        Calibration trials and their length, s (200 x 60 s: about 8 s on one core).
    seed : int
        Root seed of the calibration trials.
    gain : float
        Lead per sample of delay.
    progress : bool or None, default False
        A progress bar on stderr (None: only on a terminal). The trials are played in
        batches (trial ``b`` always on seed ``seed + b``), so the result is the same.

    Returns
    -------
    LeadCalibration

    Examples
    --------
    The built-in VT4 drives its neighbours: its copy lags it by several samples.

    >>> from cyberplayer.game.presets import group
    >>> cal = calibrate_lead(group("training"), n_trials=20, duration_s=30.0)
    >>> cal.copy_delay > 2.0, cal.lead >= 3
    (True, True)
    """
    from cyberplayer.core.constants import DT
    from cyberplayer.envs.mirror_game import VectorMirrorGame

    if n_trials < 1:
        raise CyberplayerError(f"calibration needs at least one trial, got {n_trials}")
    if not gain > 0:
        raise CyberplayerError(f"gain must be positive, got {gain}")
    n_players = len(members) if members is not None else len(group_preset(group))
    work = n_trials * round(duration_s / DT) * n_players
    if work > MAX_CALIBRATION_WORK:
        raise CyberplayerError(
            f"the lead calibration would play {n_trials} trials of {duration_s:g} s with "
            f"{n_players} players ({work:.3g} player-steps, more than the limit of "
            f"{MAX_CALIBRATION_WORK:.3g}, several minutes); use a smaller group, or "
            "anticipation=fixed with signature_lead and target_lead"
        )
    from cyberplayer.core.progress import bar as progress_bar

    curves_target, curves_copy = [], []
    lags_s = np.zeros(0)
    with progress_bar(n_trials, "calibrating the lead", "trial", progress) as bar:
        for first in range(0, n_trials, _BATCH):
            game = VectorMirrorGame(
                min(_BATCH, n_trials - first),
                max_neighbours=max_neighbours,
                group=None if members is not None else group,
                members=members,
                topology=topology,
                duration_s=duration_s,
                mode="shadow",
                cp_signature="detached",
            )
            game.reset(seed=seed + first)
            positions, copy, nb_mean = game.shadow_trajectories()
            xc_target = M.cross_covariance(nb_mean, positions[:, game.target])
            curves_target.append(xc_target.curve)
            curves_copy.append(M.cross_covariance(nb_mean, copy).curve)
            lags_s = xc_target.lags_s
            bar.update(game.num_envs)
    target_lag = _pooled_peak(np.concatenate(curves_target), lags_s)
    copy_lag = _pooled_peak(np.concatenate(curves_copy), lags_s)
    delay = (target_lag - copy_lag) / DT
    return LeadCalibration(
        lead=max(0, round(gain * delay)),
        copy_delay=float(delay),
        target_lag_s=target_lag,
        copy_lag_s=copy_lag,
        gain=float(gain),
        n_trials=int(n_trials),
        duration_s=float(duration_s),
        seed=int(seed),
    )
