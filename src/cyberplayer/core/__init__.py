"""Foundations every layer may use: constants of the game, errors, memory limits, progress
bars, the Ray session. No physics and no learning here."""
