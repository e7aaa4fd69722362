"""Imitation of the target VT's control law: pre-training targets for the Q-network.

In simulation the target's control law is known: at any state the CP visits, the VT's
optimal acceleration (paper Eq. 4) given the CP's position and velocity, the mean state of
its neighbours and its signature is what the target would do there
(:class:`cyberplayer.learn.vt_player.VirtualTrainerPlayer`). Imitation
(``TrainingConfig.algorithm = "imitation"``, or a Q-learning run's first
``imitation_trials``) regresses every output of the Q-network to a score that
is highest for the action nearest that acceleration, on the states the CP itself visits
(the replay buffer of its own play, so the learner sees the consequences of its own
mistakes, as in DAgger). The network keeps the DQN's architecture and file format, and
deep Q-learning can continue from it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cyberplayer.learn.vt_player import VirtualTrainerPlayer
from cyberplayer.policy import ACTIONS
from cyberplayer.policy.actuation import SCORE_SCALE

F32 = NDArray[np.float32]

#: Scale of the scores: ``-((a - u*) / SCORE_SCALE)^2`` lies in [-1, 0] for |u*| <= 4
#: (for a scaled action set, ``SCORE_SCALE`` is scaled alike); defined with the decodings
#: that invert it (:mod:`cyberplayer.policy.actuation`).
__all__ = ["SCORE_SCALE", "expert_scores"]


def expert_scores(
    expert: VirtualTrainerPlayer,
    obs: NDArray[np.floating],
    actions: NDArray[np.float64] = ACTIONS,
) -> F32:
    """Per-action scores ``(batch, n_actions)``: highest for the action nearest the VT's
    optimal acceleration at ``obs`` (clipped to the range of ``actions``)."""
    u = np.clip(expert.accelerations(obs), actions[0], actions[-1])
    d = (actions[None, :] - u[:, None]) / (SCORE_SCALE * float(actions[-1] / ACTIONS[-1]))
    return np.asarray(-(d * d), dtype=np.float32)
