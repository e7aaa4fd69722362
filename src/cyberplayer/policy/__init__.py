"""The cyber player's policy interface: actions, observation, the Policy protocol, the MLP.

This package is NumPy only, so that the simulator, the live server and the MATLAB importer
(:mod:`cyberplayer.policy.interop`) can run a trained cyber player (CP) without PyTorch.
Learning code (PyTorch) implements :class:`Policy` on top of its own networks, or exports
its weights into an :class:`MLPPolicy`. Its modules, each with one job:

:mod:`~cyberplayer.policy.actions`
    The nine accelerations (:data:`ACTIONS`), scaled action sets, epsilon-greedy choice.
:mod:`~cyberplayer.policy.observation`
    The observation: layout (the table of its values, their bounds and units), size,
    bounds of the observation space, input scaling, ghost slots, the signature input.
:mod:`~cyberplayer.policy.protocol`
    What a CP is to the rest of the package (:class:`Policy`, :func:`check_policy`).
:mod:`~cyberplayer.policy.plugins`
    A policy named ``module:attribute`` (:func:`policy_from_spec`).
:mod:`~cyberplayer.policy.mlp`
    The NumPy network (:class:`MLPPolicy`, :class:`MinMaxScaling`, :func:`mlp_forward`).

Every public name of these modules is importable from ``cyberplayer.policy``.
"""

from __future__ import annotations

from cyberplayer.policy.actions import (
    ACTION_SCALE_RANGE,
    ACTIONS,
    action_scale,
    action_set,
    epsilon_greedy,
)
from cyberplayer.policy.mlp import MinMaxScaling, MLPPolicy, mlp_forward
from cyberplayer.policy.observation import (
    SIGNATURE_INPUTS,
    build_observation,
    check_observation,
    observation_size,
)
from cyberplayer.policy.plugins import policy_from_spec
from cyberplayer.policy.protocol import POLICY_MEMBERS, Policy, check_policy

__all__ = [
    "ACTIONS",
    "ACTION_SCALE_RANGE",
    "POLICY_MEMBERS",
    "SIGNATURE_INPUTS",
    "MLPPolicy",
    "MinMaxScaling",
    "Policy",
    "action_scale",
    "action_set",
    "build_observation",
    "check_observation",
    "check_policy",
    "epsilon_greedy",
    "mlp_forward",
    "observation_size",
    "policy_from_spec",
]
