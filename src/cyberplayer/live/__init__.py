"""Live multi-player mirror game: humans, cyber players and virtual trainers on the web.

``cyberplayer serve`` runs :func:`cyberplayer.live.server.create_app` on uvicorn; the game
logic without I/O is :mod:`cyberplayer.live.game`.
"""

from .game import LiveConfig, LiveGame

__all__ = ["LiveConfig", "LiveGame"]
