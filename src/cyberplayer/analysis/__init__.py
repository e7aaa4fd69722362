"""The paper's coordination metrics and statistics: pure functions of trajectories and
samples, with no simulation and no learning code."""
