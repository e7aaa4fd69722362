"""What every page of the live server shares: the static pages, their headers, and the
``Host``/``Origin`` checks of a request (:meth:`Room.check_web` of the first room)."""

from __future__ import annotations

import functools
from importlib import resources
from typing import Any

from starlette.requests import Request
from starlette.responses import PlainTextResponse, Response


def check_web(app: Any, headers: Any, scheme: str, websocket: bool) -> str | None:
    """Why a request's ``Host`` (and a WebSocket's ``Origin``) is refused, or None."""
    return next(iter(app.state.rooms.values())).check_web(headers, scheme, websocket)


@functools.cache
def page(name: str) -> str:
    return resources.files("cyberplayer.app.live").joinpath("static", name).read_text("utf-8")


HEADERS = {
    "Cache-Control": "no-store",
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
}


def refused(request: Request) -> Response | None:
    """A 400 response for a request to a ``Host`` not of this server, else None."""
    reason = check_web(request.app, request.headers, request.url.scheme, False)
    return None if reason is None else PlainTextResponse(reason, status_code=400)
