"""Cyber-player learning: the training configuration, Q-network (PyTorch and NumPy),
replay, training by imitation or deep Q-learning."""

from cyberplayer.learn.config import TrainingConfig
from cyberplayer.learn.dqn import PRESETS, DQNConfig, DQNTrainer, TrainingDiverged, preset

__all__ = ["PRESETS", "DQNConfig", "DQNTrainer", "TrainingConfig", "TrainingDiverged", "preset"]
