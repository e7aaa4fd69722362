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

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.learn.vt_player import VirtualTrainerPlayer
from cyberplayer.policy import ACTIONS
from cyberplayer.policy.actions import epsilon_greedy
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


class ImitatedLaw:
    """The CP a perfect imitation would give: the law it imitates, rounded to its actions.

    Its action values are :func:`expert_scores` of ``expert`` (the imitation targets of
    training), so its greedy action is the action nearest the law's acceleration, and it
    explores as a trained CP does (:func:`cyberplayer.policy.actions.epsilon_greedy`, the
    validation's ``epsilon``). It plays the CP's part without training: the cheap stand-in
    of a trained CP on which :mod:`cyberplayer.pipelines.calibration` chooses the law's
    constants. It is never saved as a model.
    """

    def __init__(
        self,
        expert: VirtualTrainerPlayer,
        actions: NDArray[np.float64] = ACTIONS,
        name: str = "imitated-law",
    ):
        self.expert = expert
        self._actions = np.asarray(actions, dtype=np.float64)
        self.name = name

    @property
    def max_neighbours(self) -> int:
        return self.expert.max_neighbours

    @property
    def signature_inputs(self) -> int:
        return self.expert.signature_inputs

    @property
    def signature_lead(self) -> int:
        return self.expert.signature_lead

    @property
    def actions(self) -> NDArray[np.float64]:
        return self._actions

    @property
    def metadata(self) -> dict[str, Any]:
        return {"kind": "imitated-law", **self._law()}

    def _law(self) -> dict[str, Any]:
        e = self.expert
        return {
            "params": e.params.as_dict(),
            "lead": e.lead,
            "extrapolation": e.extrapolation,
            "hold": e.hold,
        }

    def q_values(self, obs: ArrayLike) -> NDArray[np.float64]:
        return expert_scores(self.expert, np.atleast_2d(obs), self._actions).astype(np.float64)

    def act(
        self, obs: ArrayLike, rng: np.random.Generator | None = None, epsilon: float = 0.0
    ) -> NDArray[np.intp]:
        return epsilon_greedy(self.q_values(obs), rng, epsilon)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "imitated-law",
            "name": self.name,
            "max_neighbours": self.max_neighbours,
            "actions": self._actions.tolist(),
            **self._law(),
        }
