"""The live web server: a Starlette app with its rooms, their pages and WebSocket endpoints.

Routes
------
``GET /play/<room>``            the participant page (``static/play.html``)
``GET /experimenter/<room>``    the experimenter page (``static/experimenter.html``)
``WS  /ws/<room>?seat=<k>&token=<t>[&pid=<id>]``  a human seat (contract in the README)
``WS  /ws/<room>/experimenter?token=<t>``       the experimenter's live view and control
``GET /api/<room>/stats?token=<t>[&since=<n>]`` tick timing (after the first n ticks) and
                                                input counters (experimenter)
``GET /study?token=<t>``, ``/api/study?token=<t>``  every room's state (the study's token)

Every room (:class:`cyberplayer.app.live.room.Room`) has its own game loop, an asyncio task
ticking every :data:`cyberplayer.core.constants.DT` seconds on absolute deadlines. Every
connection has its own bounded send queue (a slow client loses its oldest frames, never
delays the tick or the others) and its own input checks.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import secrets
from collections.abc import AsyncIterator, Mapping, Sequence
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket

from cyberplayer.app.live.game import LiveConfig, parse_position
from cyberplayer.app.live.guard import MAX_MESSAGE_BYTES as MAX_MESSAGE_BYTES
from cyberplayer.app.live.guard import ConnectionGuard, decode_message, message_size
from cyberplayer.app.live.guard import ServerThread as ServerThread
from cyberplayer.app.live.guard import uvicorn_config as uvicorn_config
from cyberplayer.app.live.room import (
    CLOSE_REPLACED,
    SEND_QUEUE,
    SYNC_WINDOW_S,
    Client,
    Room,
    check_query,
    close_ws,
)
from cyberplayer.app.live.web import HEADERS as _HEADERS
from cyberplayer.app.live.web import check_web as check_web
from cyberplayer.app.live.web import page as _page
from cyberplayer.app.live.web import refused as _refused
from cyberplayer.core.constants import DT, X_MAX, X_MIN
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy import Policy

__all__ = ["SEND_QUEUE", "SYNC_WINDOW_S", "Client", "Room", "ServerThread", "create_app"]

#: Messages a client may send per second; more are dropped (counted as throttled) ...
MAX_RATE = 200
#: ... and a client sending more than this many in one second is disconnected (1008).
DROP_RATE = 2 * MAX_RATE
#: Messages an experimenter connection may send per second (more are answered with an
#: error and dropped), and the rate that closes it (1008).
EXPERIMENTER_RATE = 10
EXPERIMENTER_DROP_RATE = 50
#: Experimenter connections open at once; a new one closes the oldest.
MAX_EXPERIMENTERS = 8
CLOSE_POLICY = 1008
CLOSE_TOO_BIG = 1009


def load_policy_for(config: LiveConfig) -> Policy | None:
    """The CP policy of ``config`` (``--model``, else the shipped closed-loop CP: with people
    the CP is always in the loop), or None without CPs."""
    if config.cp == 0:
        return None
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.policy.pretrained import pretrained_policy_path

    path = config.model if config.model is not None else pretrained_policy_path("closed_loop")
    return load_policy(path)


# ------------------------------------------------------------------ handlers


def _room(app: Any, name: str) -> Room | None:
    rooms: dict[str, Room] = app.state.rooms
    return rooms.get(name)


def ws_precheck(app: Any, scope: Mapping[str, Any]) -> str | None:
    """Why a WebSocket upgrade to ``/ws/...`` would be refused by its handler, or None.

    Run by the HTTP protocol before the handshake (:mod:`.guard`); the handlers check
    again. None also for paths it does not know (routing answers those).
    """
    from urllib.parse import parse_qs

    from starlette.datastructures import Headers

    parts = str(scope.get("path", "")).split("/")
    if len(parts) not in (3, 4) or parts[1] != "ws" or parts[3:] not in ([], ["experimenter"]):
        return None
    try:
        query = parse_qs(bytes(scope.get("query_string", b"")).decode("latin-1"))
    except ValueError:
        return None
    token = query.get("token", [None])[-1]
    reason = check_web(app, Headers(raw=list(scope.get("headers", []))), "ws", True)
    if reason is not None:
        return reason
    room = _room(app, parts[2])
    if len(parts) == 4:
        ok = room is not None and room.check_experimenter(parts[2], token)
        return None if ok else "unknown room or wrong token"
    seat = None if room is None else room.check_seat(parts[2], query.get("seat", [None])[-1], token)
    return None if seat is not None else "unknown room or seat, or wrong token"


async def _admit(ws: WebSocket, authorised: bool, refusal: str) -> bool:
    """Accept ``ws``; close it (1008, with the reason) unless its Host, Origin and token
    are right. An accepted one is trusted by the connection guard (no deadline)."""
    await ws.accept()
    reason = check_web(ws.app, ws.headers, ws.url.scheme, websocket=True)
    if reason is None and not authorised:
        reason = refusal
    if reason is not None:
        await close_ws(ws, CLOSE_POLICY, reason)
        return False
    ws.app.state.guard.trust(ws.client)
    return True


async def _player_ws(ws: WebSocket) -> None:
    name, query = ws.path_params["room"], ws.query_params
    room = _room(ws.app, name)
    seat = None if room is None else room.check_seat(name, query.get("seat"), query.get("token"))
    try:
        pid = check_query(ws.query_params)
    except CyberplayerError:
        seat = None
    if not await _admit(ws, seat is not None, "unknown room or seat, or wrong token"):
        return
    assert seat is not None and room is not None
    g = room.game
    client = Client(ws, g.stats[seat], room.server_now)
    room.attach(seat, client, pid)
    labels = room.config.labels
    client.push(
        json.dumps(
            {
                "type": "welcome",
                "seat": seat,
                "kind": "human",
                "name": room.names[seat],
                "participant": room.participant[seat],
                "labels": labels,
                "neighbours": [int(j) if labels else room.aliases[j] for j in g.neighbours[seat]],
                "dt": DT,
                "duration": g.n_samples * DT,
                "track": [X_MIN, X_MAX],
                "x": float(g.x[seat]),
                "server_time": room.server_now(),
                **room.welcome_extra(seat),
            }
        )
    )
    sender = asyncio.get_running_loop().create_task(client.sender())
    try:
        await _player_messages(room, seat, client)
    finally:
        room.detach(seat, client)
        client.push(None)
        sender.cancel()
        with contextlib.suppress(BaseException):
            await sender


async def _player_messages(room: Room, seat: int, client: Client) -> None:
    """A seat's messages until its connection ends (contract in the README)."""
    ws, stats, loop = client.ws, room.game.stats[seat], asyncio.get_running_loop()
    clock = room.clocks[seat]
    while True:
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            if message.get("code") == CLOSE_TOO_BIG:
                stats.oversized += 1
            return
        stats.messages += 1
        if message_size(message) > MAX_MESSAGE_BYTES:
            stats.oversized += 1
            await close_ws(ws, CLOSE_TOO_BIG, "message over 1 KiB")
            return
        now = loop.time()
        count = client.rate.hit(now)
        if count > MAX_RATE:
            stats.throttled += 1
            if count > DROP_RATE:
                await close_ws(ws, CLOSE_POLICY, "too many messages")
                return
            continue
        payload, why = decode_message(message)
        if why is None and isinstance(payload, dict) and payload.get("type") == "pong":
            if not clock.pong(payload.get("s"), payload.get("c"), room.server_now()):
                stats.malformed += 1
            continue
        if why is None and isinstance(payload, dict) and payload.get("type") == "consent":
            if room.players.get(seat) is client:
                room.consent(seat)
            continue
        x, clipped = (None, False) if why is not None else parse_position(payload)
        if x is None:  # ignored and counted (the contract: no reply, the seat plays on)
            stats.malformed += 1
            continue
        if clipped:
            stats.clipped += 1
        if room.players.get(seat) is client:
            clock.position(payload.get("t"), room.server_now())
            room.game.set_input(seat, x)


async def _experimenter_ws(ws: WebSocket) -> None:
    room = _room(ws.app, ws.path_params["room"])
    ok = room is not None and room.check_experimenter(
        ws.path_params["room"], ws.query_params.get("token")
    )
    if not await _admit(ws, ok, "unknown room or wrong token"):
        return
    assert room is not None
    client = Client(ws)
    while len(room.experimenters) >= MAX_EXPERIMENTERS:
        oldest = next(iter(room.experimenters))
        room.experimenters.pop(oldest)
        oldest.push(None)
        asyncio.get_running_loop().create_task(close_ws(oldest.ws, CLOSE_REPLACED, "replaced"))
    room.experimenters[client] = None
    client.push(
        json.dumps(
            {
                "type": "welcome",
                "room": room.id,
                "names": room.names,
                "kinds": room.kinds,
                "graph": room.game.graph.astype(int).tolist(),
                "summaries": room.summaries,
                "sync": room.sync_t[-300:],
                "join_urls": room.join_urls(),
                "participants": {str(k): v for k, v in room.participant.items()},
                "recording_error": room.recording_error,
                "sync_window_s": SYNC_WINDOW_S,
                "protocol": room.protocol_state(),
            }
        )
    )
    sender = asyncio.get_running_loop().create_task(client.sender())
    try:
        await _experimenter_messages(room, client)
    finally:
        room.experimenters.pop(client, None)
        client.push(None)
        sender.cancel()
        with contextlib.suppress(BaseException):
            await sender


async def _experimenter_messages(room: Room, client: Client) -> None:
    ws, loop = client.ws, asyncio.get_running_loop()
    while True:
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            return
        if message_size(message) > MAX_MESSAGE_BYTES:
            await close_ws(ws, CLOSE_TOO_BIG, "message over 1 KiB")
            return
        now = loop.time()
        count = client.rate.hit(now)
        if count > EXPERIMENTER_RATE:
            if count > EXPERIMENTER_DROP_RATE:
                await close_ws(ws, CLOSE_POLICY, "too many messages")
                return
            client.error(f"over {EXPERIMENTER_RATE} messages/s: dropped", now)
            continue
        payload, why = decode_message(message)
        kind = payload.get("type") if isinstance(payload, dict) else None
        if kind not in room.commands():
            client.error(why or f'expected {{"type": ...}}, one of {room.commands()}', now)
            continue
        refused = room.command(str(kind))
        reply = {"type": kind, "ok": refused is None, "trial": room.game.trial}
        client.push(json.dumps(reply if refused is None else {**reply, "reason": refused}))


async def _room_page(request: Request, name: str) -> Response:
    refused = _refused(request)
    if refused is not None:
        return refused
    if _room(request.app, request.path_params["room"]) is None:
        return PlainTextResponse("unknown room", status_code=404)
    return HTMLResponse(_page(name), headers=_HEADERS)


async def _play_page(request: Request) -> Response:
    return await _room_page(request, "play.html")


async def _experimenter_page(request: Request) -> Response:
    return await _room_page(request, "experimenter.html")


async def _stats(request: Request) -> Response:
    refused = _refused(request)
    if refused is not None:
        return refused
    room = _room(request.app, request.path_params["room"])
    if room is None or not room.check_experimenter(
        request.path_params["room"], request.query_params.get("token")
    ):
        return PlainTextResponse("forbidden", status_code=403)
    since = request.query_params.get("since", "0")
    return JSONResponse(room.stats(int(since) if since.isdigit() and len(since) < 10 else 0))


def _study_refused(request: Request) -> Response | None:
    """Why a study request is refused (the guard's checks, then the study token), or None."""
    refused = _refused(request)
    if refused is not None:
        return refused
    token = request.query_params.get("token")
    expected: str = request.app.state.study_token
    if token is None or not secrets.compare_digest(expected.encode(), token.encode()):
        return PlainTextResponse("forbidden", status_code=403)
    return None


async def _study_page(request: Request) -> Response:
    if (refused := _study_refused(request)) is not None:
        return refused
    return HTMLResponse(_page("study.html"), headers=_HEADERS)


async def _study_api(request: Request) -> Response:
    """Where every room is: phase, trial, protocol position, connected seats (experimenter)."""
    if (refused := _study_refused(request)) is not None:
        return refused
    rooms = []
    for room in request.app.state.rooms.values():
        rooms.append(
            {
                "room": room.id,
                "phase": room.phase,
                "trial": room.game.trial,
                "t": round(room.game.k * DT, 2),
                "protocol": room.protocol_state(),
                "connected": sorted(int(i) for i in room.players),
                "humans": [int(i) for i in room.game.humans],
                "experimenter_url": room.experimenter_url(),
                "recording_error": room.recording_error,
            }
        )
    return JSONResponse({"rooms": rooms})


async def _index(request: Request) -> Response:
    refused = _refused(request)
    if refused is not None:
        return refused
    return PlainTextResponse("cyberplayer live server: open the join URL printed by `serve`\n")


#: How often an online study's lobby looks at its entrants and rooms (s).
LOBBY_INTERVAL_S = 0.25


async def _lobby(lobby: Any) -> None:
    """Fill rooms, time out and drop entrants, between the participants' own requests."""
    while True:
        await asyncio.sleep(LOBBY_INTERVAL_S)
        try:
            lobby.update()
        except Exception:  # pragma: no cover - keep the study alive, log the cause
            logging.getLogger("cyberplayer.app.live").exception("lobby update failed")


def create_app(
    config: LiveConfig | Sequence[Room],
    *,
    policy: Policy | None = None,
    password: str | None = None,
) -> Starlette:
    """The ASGI app of one room (``config``) or of several (a list of rooms).

    ``app.state.rooms`` maps room names to rooms; ``app.state.room`` is the first. Every
    room's game loop runs from server start-up to shutdown (the app lifespan). Rooms of a
    protocol with a ``[study]`` section make an online study (:mod:`.portal`): its lobby is
    ``app.state.lobby``, and ``password`` (hashed at once) opens the experimenter's login.
    """
    if isinstance(config, LiveConfig):
        config.validate()
        if policy is None:
            policy = load_policy_for(config)
        rooms = [Room(config, policy)]
    else:
        rooms = list(config)
    if not rooms or len({r.id for r in rooms}) != len(rooms):
        raise CyberplayerError("a server needs one or more rooms, each of its own name")

    lobby = None
    protocol = getattr(rooms[0], "protocol", None)
    if protocol is not None and protocol.study is not None:
        from cyberplayer.app.live.portal import study_lobby

        record = rooms[0].config.record
        lobby = study_lobby(rooms, None if record is None else record.parent)

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        for r in rooms:
            r.start()
        ticker = None if lobby is None else asyncio.get_running_loop().create_task(_lobby(lobby))
        try:
            yield
        finally:
            if ticker is not None:
                ticker.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await ticker
            if lobby is not None:
                lobby.save()
            for r in rooms:
                await r.stop()

    from cyberplayer.app.live.portal import Access, routes

    app = Starlette(
        routes=[
            *(routes() if lobby is not None else []),
            Route("/", _index),
            Route("/play/{room}", _play_page),
            Route("/experimenter/{room}", _experimenter_page),
            Route("/api/{room}/stats", _stats),
            Route("/study", _study_page),
            Route("/api/study", _study_api),
            WebSocketRoute("/ws/{room}", _player_ws),
            WebSocketRoute("/ws/{room}/experimenter", _experimenter_ws),
        ],
        lifespan=lifespan,
    )
    app.state.rooms = {r.id: r for r in rooms}
    app.state.room = rooms[0]
    app.state.study_token = secrets.token_urlsafe(16)
    app.state.lobby = lobby
    app.state.access = Access(app.state.study_token, password)
    app.state.guard = ConnectionGuard()
    app.state.ws_precheck = functools.partial(ws_precheck, app)
    return app
