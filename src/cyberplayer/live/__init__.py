"""Live multi-player mirror game: humans, cyber players and virtual trainers on the web.

``cyberplayer serve`` runs :func:`cyberplayer.live.server.create_app` on uvicorn. The game
logic without I/O is :mod:`cyberplayer.live.game`; a room (seats, connections, clocks,
blinding, recording) :mod:`cyberplayer.live.room`; trial figures
:mod:`cyberplayer.live.summary`; client clocks and latencies :mod:`cyberplayer.live.timing`;
recordings :mod:`cyberplayer.live.record`; experiment protocols
:mod:`cyberplayer.live.protocol` and the rooms that run them :mod:`cyberplayer.live.study`;
defences :mod:`cyberplayer.live.guard`.
"""

from .game import LiveConfig, LiveGame

__all__ = ["LiveConfig", "LiveGame"]
