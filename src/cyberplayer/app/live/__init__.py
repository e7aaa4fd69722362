"""Live multi-player mirror game: humans, cyber players and virtual trainers on the web.

``cyberplayer serve`` runs :func:`cyberplayer.app.live.server.create_app` on uvicorn. The game
logic without I/O is :mod:`cyberplayer.app.live.game`; a room (seats, connections, clocks,
blinding, recording) :mod:`cyberplayer.app.live.room`; trial figures
:mod:`cyberplayer.app.live.summary`; client clocks and latencies :mod:`cyberplayer.app.live.timing`;
recordings :mod:`cyberplayer.app.live.record`; experiment protocols
:mod:`cyberplayer.app.live.protocol` and the rooms that run them :mod:`cyberplayer.app.live.study`;
online studies (study link, lobby, forms, codes) :mod:`cyberplayer.app.live.online` and their
pages, login and data download :mod:`cyberplayer.app.live.portal`; defences
:mod:`cyberplayer.app.live.guard`.

The names below are imported on first use: ``cyberplayer serve --help`` builds its parser
(:mod:`cyberplayer.app.live.cli`) without importing the game.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cyberplayer.app.live.game import LiveConfig, LiveGame

__all__ = ["LiveConfig", "LiveGame"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        value = getattr(importlib.import_module("cyberplayer.app.live.game"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
