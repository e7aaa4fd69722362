"""Cyber-player learning: Q-network (PyTorch and NumPy), replay, deep-Q training."""

from cyberplayer.learn.dqn import PRESETS, DQNConfig, DQNTrainer, TrainingDiverged, preset

__all__ = ["PRESETS", "DQNConfig", "DQNTrainer", "TrainingDiverged", "preset"]
