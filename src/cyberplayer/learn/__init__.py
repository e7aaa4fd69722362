"""Cyber-player learning: the training configuration, Q-network (PyTorch and NumPy),
replay, training by imitation or deep Q-learning.

The names below are imported on first use, so that a light module of this package
(:mod:`cyberplayer.learn.preset_names`, read by the command line's parsers) does not
import PyTorch."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cyberplayer.learn.config import TrainingConfig
    from cyberplayer.learn.dqn import PRESETS, DQNConfig, DQNTrainer, TrainingDiverged, preset

#: Public name -> the module that defines it.
_LAZY: dict[str, str] = {
    "TrainingConfig": "cyberplayer.learn.config",
    "PRESETS": "cyberplayer.learn.dqn",
    "DQNConfig": "cyberplayer.learn.dqn",
    "DQNTrainer": "cyberplayer.learn.dqn",
    "TrainingDiverged": "cyberplayer.learn.dqn",
    "preset": "cyberplayer.learn.dqn",
}

__all__ = ["PRESETS", "DQNConfig", "DQNTrainer", "TrainingConfig", "TrainingDiverged", "preset"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
