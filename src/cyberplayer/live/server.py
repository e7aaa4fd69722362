"""The live web server: a Starlette app with one room, its pages and WebSocket endpoints.

Routes
------
``GET /play/<room>``            the participant page (``static/play.html``)
``GET /experimenter/<room>``    the experimenter page (``static/experimenter.html``)
``WS  /ws/<room>?seat=<k>&token=<t>``           a human seat (contract in the README)
``WS  /ws/<room>/experimenter?token=<t>``       the experimenter's live view and control
``GET /api/<room>/stats?token=<t>``             tick timing and input counters (experimenter)

The game loop is one asyncio task ticking every :data:`cyberplayer.constants.DT` seconds on
absolute deadlines. Every connection has its own bounded send queue (a slow client loses
its oldest frames, never delays the tick or the others) and its own input checks.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import math
import secrets
from collections import deque
from collections.abc import AsyncIterator, Mapping
from importlib import resources
from typing import Any

import numpy as np
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket

from .. import __version__
from ..constants import DT, X_MAX, X_MIN
from ..errors import CyberplayerError
from ..files import provenance
from ..policy import Policy
from .game import LiveConfig, LiveGame, parse_position, trial_summary
from .guard import MAX_MESSAGE_BYTES as MAX_MESSAGE_BYTES
from .guard import (
    ConnectionGuard,
    MessageRate,
    decode_message,
    host_allowed,
    message_size,
    origin_allowed,
)
from .guard import ServerThread as ServerThread
from .guard import uvicorn_config as uvicorn_config
from .record import Recorder

#: Messages a client may send per second; more are dropped (counted as throttled) ...
MAX_RATE = 200
#: ... and a client sending more than this many in one second is disconnected (1008).
DROP_RATE = 2 * MAX_RATE
#: Frames queued for one client before the oldest are dropped.
SEND_QUEUE = 16
#: Window of the live group-synchronisation estimate on the experimenter page, s.
SYNC_WINDOW_S = 10.0
#: Messages an experimenter connection may send per second (more are answered with an
#: error and dropped), and the rate that closes it (1008).
EXPERIMENTER_RATE = 10
EXPERIMENTER_DROP_RATE = 50
#: Experimenter connections open at once; a new one closes the oldest.
MAX_EXPERIMENTERS = 8
#: Longest seat number in a URL (digits).
MAX_SEAT_DIGITS = 4

CLOSE_POLICY = 1008
CLOSE_TOO_BIG = 1009
CLOSE_REPLACED = 4001


def load_policy_for(config: LiveConfig) -> Policy | None:
    """The CP policy of ``config`` (``--model``, else the shipped closed-loop CP: with people
    the CP is always in the loop), or None without CPs."""
    if config.cp == 0:
        return None
    from .. import load_policy, pretrained_policy_path

    path = config.model if config.model is not None else pretrained_policy_path("closed_loop")
    return load_policy(path)


class Client:
    """One WebSocket connection and its bounded send queue."""

    def __init__(self, ws: WebSocket) -> None:
        self.ws = ws
        self.queue: asyncio.Queue[str | None] = asyncio.Queue(maxsize=SEND_QUEUE)
        self.rate = MessageRate()
        self.dropped_frames = 0
        self.last_error = -math.inf

    def error(self, reason: str, now: float) -> None:
        """Tell the client what was wrong with its message (at most once a second)."""
        if now - self.last_error >= 1.0:
            self.last_error = now
            self.push(json.dumps({"type": "error", "reason": reason}))

    def push(self, text: str | None) -> None:
        """Queue a frame; drop the oldest one if the client is not keeping up."""
        while True:
            try:
                self.queue.put_nowait(text)
                return
            except asyncio.QueueFull:
                with contextlib.suppress(asyncio.QueueEmpty):
                    self.queue.get_nowait()
                    self.dropped_frames += 1

    async def sender(self) -> None:
        while True:
            text = await self.queue.get()
            if text is None:
                return
            await self.ws.send_text(text)


class Room:
    """One game room: the game, the seats' tokens, connections, recording and loop."""

    def __init__(self, config: LiveConfig, policy: Policy | None = None) -> None:
        self.config = config
        self.game = LiveGame(config, policy)
        self.id = config.room or secrets.token_urlsafe(6)
        self.port = config.port  # the port actually bound, for the printed URLs
        self.tokens = {i: secrets.token_urlsafe(16) for i in self.game.humans}
        self.experimenter_token = secrets.token_urlsafe(16)
        self.players: dict[int, Client] = {}
        self.experimenters: dict[Client, None] = {}  # oldest first
        self.phase = "waiting"  # waiting, countdown, running, ended
        self.countdown_end = 0.0
        self.started_trials = 0
        self.summaries: list[dict[str, Any]] = []
        self.history: list[np.ndarray] = []
        self.intervals: deque[float] = deque(maxlen=200_000)
        self.sync_t: list[tuple[float, float | None]] = []
        self._sync_busy = False
        self._summary_task: asyncio.Task[None] | None = None
        self._task: asyncio.Task[None] | None = None
        self.recorder = (None if config.record is None
                         else Recorder(config.record, config.record_format))  # fmt: skip
        self.recording_error: str | None = None  # set when the recording stopped
        self.game.warm_up()
        self.names = [s.name for s in self.game.seats]
        self.kinds = [s.kind for s in self.game.seats]
        if self.recorder is not None:
            self.recorder.write_meta(self.meta())
            if self.recorder.error is not None:
                raise CyberplayerError(f"cannot record to {config.record}: {self.recorder.error}")

    # --------------------------------------------------------------- URLs, auth

    def base_url(self) -> str:
        host = self.config.host
        if ":" in host and not host.startswith("["):
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    def join_urls(self) -> dict[int, str]:
        """One join URL per human seat, each with that seat's token."""
        return {
            i: f"{self.base_url()}/play/{self.id}?seat={i}&token={tok}"
            for i, tok in self.tokens.items()
        }

    def experimenter_url(self) -> str:
        return f"{self.base_url()}/experimenter/{self.id}?token={self.experimenter_token}"

    def check_seat(self, room: str, seat: str | None, token: str | None) -> int | None:
        """The seat index if ``room``, ``seat`` and ``token`` are right, else None."""
        if room != self.id or seat is None or token is None:
            return None
        if not (seat.isascii() and seat.isdigit() and len(seat) <= MAX_SEAT_DIGITS):
            return None  # also '²' (a digit to str.isdigit) and 5,000-digit numbers
        k = int(seat)
        expected = self.tokens.get(k)
        if expected is None or not secrets.compare_digest(expected.encode(), token.encode()):
            return None
        return k

    def check_web(self, headers: Any, scheme: str, websocket: bool) -> str | None:
        """Why a request's ``Host`` (and a WebSocket's ``Origin``) is refused, or None."""
        host = headers.get("host")
        if not host_allowed(host, self.config.allow_origins):
            return "host not allowed"
        if websocket and not origin_allowed(
            headers.get("origin"), host, scheme, self.config.allow_origins
        ):
            return "origin not allowed"
        return None

    def ws_precheck(self, scope: Mapping[str, Any]) -> str | None:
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
        reason = self.check_web(Headers(raw=list(scope.get("headers", []))), "ws", True)
        if reason is not None:
            return reason
        if len(parts) == 4:
            ok = self.check_experimenter(parts[2], token)
            return None if ok else "unknown room or wrong token"
        seat = self.check_seat(parts[2], query.get("seat", [None])[-1], token)
        return None if seat is not None else "unknown room or seat, or wrong token"

    def check_experimenter(self, room: str, token: str | None) -> bool:
        return (
            room == self.id
            and token is not None
            and secrets.compare_digest(self.experimenter_token.encode(), token.encode())
        )

    # ---------------------------------------------------------------- meta data

    def meta(self) -> dict[str, Any]:
        c = self.config
        return {
            "command": "serve",
            "config": {
                "humans": c.humans,
                "cp": c.cp,
                "vt": c.vt,
                "topology": c.topology,
                "duration_s": c.duration_s,
                "countdown_s": c.countdown_s,
                "seed": c.seed,
                "model": None if c.model is None else str(c.model),
                "dt": DT,
                "n_samples": self.game.n_samples,
                "room": self.id,
            },
            "agents": self.game.describe()["seats"],
            "names": self.names,
            "room": self.game.describe(),
            "trials": [{"trial": i, "graph": s.get("graph")} for i, s in enumerate(self.summaries)],
            "input": {str(k): v.as_dict() for k, v in self.game.stats.items()},
            "provenance": provenance(),
            "cyberplayer": __version__,
        }

    # --------------------------------------------------------------- the loop

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run(), name="live-game-loop")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        if self._summary_task is not None:
            with contextlib.suppress(Exception):
                await self._summary_task
        for client in [*self.players.values(), *self.experimenters]:
            client.push(None)
        if self.recorder is not None:
            self.recorder.close()

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        last = t0
        tick = 0
        while True:
            tick += 1
            deadline = t0 + tick * DT
            delay = deadline - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            elif delay < -5 * DT:  # far behind (suspended machine): do not race to catch up
                t0 = loop.time() - tick * DT
            now = loop.time()
            self.intervals.append(now - last)
            last = now
            try:
                self.tick(now)
            except Exception:  # pragma: no cover - keep the room alive, log the cause
                logging.getLogger("cyberplayer.live").exception("tick failed")

    def request_start(self) -> str | None:
        """Begin the countdown of the next trial (from waiting or after a trial).

        Returns None when it began, else why not.
        """
        if self.recording_error is not None:
            return f"recording stopped ({self.recording_error}): no more trials"
        if self.phase not in ("waiting", "ended") or self._summary_task is not None:
            return f"a trial can start only after the last one ended (now: {self.phase})"
        if self.started_trials > 0:
            self.game.new_trial()
        self.started_trials += 1
        self.phase = "countdown"
        self.countdown_end = asyncio.get_running_loop().time() + self.config.countdown_s
        return None

    def tick(self, now: float) -> None:
        g = self.game
        if self.phase == "waiting":
            g.hold()
            if (
                self.config.auto_start
                and self.started_trials == 0
                and all(g.connected[i] for i in g.humans)
            ):
                self.request_start()
        if self.phase == "countdown":
            g.hold()
            if now >= self.countdown_end:
                self.phase = "running"
                self.history = [g.x.copy()]
                self._record()
        elif self.phase == "running":
            g.step()
            self.history.append(g.x.copy())
            self._record()
            if g.k % round(1 / DT) == 0:
                self._live_sync()
            if g.done or self.recording_error is not None:
                self._end_trial()
        elif self.phase == "ended":
            g.hold()
        self._broadcast(now)

    def _record(self) -> None:
        if self.recorder is not None:
            g = self.game
            self.recorder.sample(g.trial, g.k, self.names, g.x, g.v, g.sample_sigma())
            self._check_recorder()

    def _check_recorder(self) -> None:
        """After a failed write: tell the experimenters (once); the trial then ends."""
        if self.recorder is None or self.recorder.error is None or self.recording_error:
            return
        self.recording_error = self.recorder.error
        g = self.game
        where = f"trial {g.trial}, t = {g.k * DT:.2f} s"
        if self.phase != "running":
            where = "between trials"
        logging.getLogger("cyberplayer.live").error(
            "recording stopped at %s: %s", where, self.recording_error
        )
        msg = json.dumps({"type": "error", "recording": False, "reason":
                          f"recording stopped at {where}: {self.recording_error}; the "
                          "samples before are kept in trajectories.csv"})  # fmt: skip
        for c in list(self.experimenters):
            c.push(msg)

    def _live_sync(self) -> None:
        if self._sync_busy or not self.experimenters:
            return
        window = round(SYNC_WINDOW_S / DT)
        x = np.array(self.history[-window:]).T
        if x.shape[1] < 4 / DT:
            return
        t = self.game.k * DT
        self._sync_busy = True

        def compute() -> float | None:
            from ..metrics import group_synchronization_from_positions

            try:
                with np.errstate(all="ignore"):
                    value = float(group_synchronization_from_positions(x)[1])
                return value if math.isfinite(value) else None
            except Exception:
                return None

        async def run() -> None:
            try:
                value = await asyncio.to_thread(compute)
                self.sync_t.append((t, value))
                msg = json.dumps({"type": "sync", "t": round(t, 2), "sync": value})
                for c in list(self.experimenters):
                    c.push(msg)
            finally:
                self._sync_busy = False

        asyncio.get_running_loop().create_task(run())

    def _end_trial(self) -> None:
        self.phase = "ended"
        g = self.game
        x = np.array(self.history).T  # (players, samples)
        graph = g.graph.copy()
        trial = g.trial
        stopped = self.recording_error
        if self.recorder is not None:
            self.recorder.sync()

        async def finish() -> None:
            try:
                summary = await asyncio.to_thread(trial_summary, x, graph, self.names, self.kinds)
            except Exception as exc:  # pragma: no cover - metrics must not kill the room
                summary = {"error": str(exc), "players": []}
            summary["trial"] = trial
            if stopped is not None:
                summary.setdefault("notes", []).append(f"ended early, recording stopped: {stopped}")
            summary["graph"] = graph.astype(int).tolist()
            summary["input"] = {str(k): v.as_dict() for k, v in g.stats.items()}
            self.summaries.append(summary)
            if self.recorder is not None:
                self.recorder.write_summary({"trials": self.summaries, "names": self.names})
                self.recorder.write_meta(self.meta())
                self._check_recorder()
            for seat, client in list(self.players.items()):
                own = next((p for p in summary.get("players", []) if p["seat"] == seat), None)
                client.push(json.dumps({"type": "end", "summary": {
                    "trial": trial,
                    "group_synchronization": summary.get("group_synchronization"),
                    "you": own,
                }}))  # fmt: skip
            full = json.dumps({"type": "end", "summary": summary})
            for c in list(self.experimenters):
                c.push(full)
            self._summary_task = None

        self._summary_task = asyncio.get_running_loop().create_task(finish())

    def _t(self, now: float) -> float:
        if self.phase == "countdown":
            return -max(0.0, self.countdown_end - now)
        return self.game.k * DT

    def _broadcast(self, now: float) -> None:
        g = self.game
        t = round(self._t(now), 3)
        xs = [round(float(v), 5) for v in g.x]
        head = {"t": t, "phase": self.phase, "trial": g.trial}
        for seat, client in list(self.players.items()):
            ids = [seat, *g.neighbours[seat]]
            msg = {**head, "players": [{"seat": i, "kind": self.kinds[i], "x": xs[i]}
                                       for i in ids]}  # fmt: skip
            client.push(json.dumps(msg))
        if self.experimenters:
            msg = {
                **head,
                "type": "state",
                "duration": g.n_samples * DT,
                "players": [
                    {
                        "seat": i,
                        "kind": self.kinds[i],
                        "name": self.names[i],
                        "x": xs[i],
                        "controller": g.controller(i),
                    }
                    for i in range(g.n)
                ],
            }
            text = json.dumps(msg)
            for c in list(self.experimenters):
                c.push(text)

    # ---------------------------------------------------------- connections

    def attach(self, seat: int, client: Client) -> None:
        old = self.players.get(seat)
        if old is not None:
            old.push(None)
            asyncio.get_running_loop().create_task(_close(old.ws, CLOSE_REPLACED, "replaced"))
        self.players[seat] = client
        self.game.set_connected(seat, True)
        self.game.stats[seat].connects += 1

    def detach(self, seat: int, client: Client) -> None:
        if self.players.get(seat) is client:
            del self.players[seat]
            self.game.set_connected(seat, False)
            self.game.stats[seat].disconnects += 1

    def stats(self) -> dict[str, Any]:
        iv = np.array(self.intervals)[1:]
        out: dict[str, Any] = {"ticks": int(iv.size), "phase": self.phase}
        if iv.size:
            out.update(
                tick_p50_ms=float(np.percentile(iv, 50) * 1e3),
                tick_p99_ms=float(np.percentile(iv, 99) * 1e3),
                tick_max_ms=float(iv.max() * 1e3),
            )
        out["input"] = {str(k): v.as_dict() for k, v in self.game.stats.items()}
        out["connected"] = [int(i) for i in self.players]
        return out


async def _close(ws: WebSocket, code: int, reason: str) -> None:
    with contextlib.suppress(Exception):
        await ws.close(code=code, reason=reason)


# ------------------------------------------------------------------ handlers


async def _admit(ws: WebSocket, authorised: bool, refusal: str) -> bool:
    """Accept ``ws``; close it (1008, with the reason) unless its Host, Origin and token
    are right. An accepted one is trusted by the connection guard (no deadline)."""
    room: Room = ws.app.state.room
    await ws.accept()
    reason = room.check_web(ws.headers, ws.url.scheme, websocket=True)
    if reason is None and not authorised:
        reason = refusal
    if reason is not None:
        await _close(ws, CLOSE_POLICY, reason)
        return False
    ws.app.state.guard.trust(ws.client)
    return True


async def _player_ws(ws: WebSocket) -> None:
    room: Room = ws.app.state.room
    seat = room.check_seat(ws.path_params["room"], ws.query_params.get("seat"),
                           ws.query_params.get("token"))  # fmt: skip
    if not await _admit(ws, seat is not None, "unknown room or seat, or wrong token"):
        return
    assert seat is not None
    client = Client(ws)
    g = room.game
    room.attach(seat, client)
    client.push(json.dumps({
        "type": "welcome", "seat": seat, "kind": "human", "name": room.names[seat],
        "neighbours": [int(j) for j in g.neighbours[seat]], "dt": DT,
        "duration": g.n_samples * DT, "track": [X_MIN, X_MAX], "x": float(g.x[seat]),
    }))  # fmt: skip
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
    while True:
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            if message.get("code") == CLOSE_TOO_BIG:
                stats.oversized += 1
            return
        stats.messages += 1
        if message_size(message) > MAX_MESSAGE_BYTES:
            stats.oversized += 1
            await _close(ws, CLOSE_TOO_BIG, "message over 1 KiB")
            return
        now = loop.time()
        count = client.rate.hit(now)
        if count > MAX_RATE:
            stats.throttled += 1
            if count > DROP_RATE:
                await _close(ws, CLOSE_POLICY, "too many messages")
                return
            continue
        payload, why = decode_message(message)
        x, clipped = (None, False) if why is not None else parse_position(payload)
        if x is None:  # ignored and counted (the contract: no reply, the seat plays on)
            stats.malformed += 1
            continue
        if clipped:
            stats.clipped += 1
        if room.players.get(seat) is client:
            room.game.set_input(seat, x)


async def _experimenter_ws(ws: WebSocket) -> None:
    room: Room = ws.app.state.room
    ok = room.check_experimenter(ws.path_params["room"], ws.query_params.get("token"))
    if not await _admit(ws, ok, "unknown room or wrong token"):
        return
    client = Client(ws)
    while len(room.experimenters) >= MAX_EXPERIMENTERS:
        oldest = next(iter(room.experimenters))
        room.experimenters.pop(oldest)
        oldest.push(None)
        asyncio.get_running_loop().create_task(_close(oldest.ws, CLOSE_REPLACED, "replaced"))
    room.experimenters[client] = None
    client.push(json.dumps({
        "type": "welcome", "names": room.names, "kinds": room.kinds,
        "graph": room.game.graph.astype(int).tolist(), "summaries": room.summaries,
        "sync": room.sync_t[-300:], "join_urls": room.join_urls(),
        "recording_error": room.recording_error,
    }))  # fmt: skip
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
            await _close(ws, CLOSE_TOO_BIG, "message over 1 KiB")
            return
        now = loop.time()
        count = client.rate.hit(now)
        if count > EXPERIMENTER_RATE:
            if count > EXPERIMENTER_DROP_RATE:
                await _close(ws, CLOSE_POLICY, "too many messages")
                return
            client.error(f"over {EXPERIMENTER_RATE} messages/s: dropped", now)
            continue
        payload, why = decode_message(message)
        if not (isinstance(payload, dict) and payload.get("type") == "start"):
            client.error(why or 'expected {"type": "start"}', now)
            continue
        refused = room.request_start()
        reply = {"type": "start", "ok": refused is None, "trial": room.game.trial}
        client.push(json.dumps(reply if refused is None else {**reply, "reason": refused}))


@functools.cache
def _page(name: str) -> str:
    return resources.files("cyberplayer.live").joinpath("static", name).read_text("utf-8")


_HEADERS = {
    "Cache-Control": "no-store",
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
}


def _refused(request: Request) -> Response | None:
    """A 400 response for a request to a ``Host`` not of this server, else None."""
    reason = request.app.state.room.check_web(request.headers, request.url.scheme, False)
    return None if reason is None else PlainTextResponse(reason, status_code=400)


async def _room_page(request: Request, name: str) -> Response:
    room: Room = request.app.state.room
    refused = _refused(request)
    if refused is not None:
        return refused
    if request.path_params["room"] != room.id:
        return PlainTextResponse("unknown room", status_code=404)
    return HTMLResponse(_page(name), headers=_HEADERS)


async def _play_page(request: Request) -> Response:
    return await _room_page(request, "play.html")


async def _experimenter_page(request: Request) -> Response:
    return await _room_page(request, "experimenter.html")


async def _stats(request: Request) -> Response:
    room: Room = request.app.state.room
    refused = _refused(request)
    if refused is not None:
        return refused
    if not room.check_experimenter(request.path_params["room"], request.query_params.get("token")):
        return PlainTextResponse("forbidden", status_code=403)
    return JSONResponse(room.stats())


async def _index(request: Request) -> Response:
    refused = _refused(request)
    if refused is not None:
        return refused
    return PlainTextResponse("cyberplayer live server: open the join URL printed by `serve`\n")


def create_app(config: LiveConfig, *, policy: Policy | None = None) -> Starlette:
    """The ASGI app of one room; ``app.state.room`` holds its tokens and URLs.

    The room's game loop runs from server start-up to shutdown (the app lifespan).
    """
    config.validate()
    if policy is None:
        policy = load_policy_for(config)
    room = Room(config, policy)

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        room.start()
        try:
            yield
        finally:
            await room.stop()

    app = Starlette(
        routes=[
            Route("/", _index),
            Route("/play/{room}", _play_page),
            Route("/experimenter/{room}", _experimenter_page),
            Route("/api/{room}/stats", _stats),
            WebSocketRoute("/ws/{room}", _player_ws),
            WebSocketRoute("/ws/{room}/experimenter", _experimenter_ws),
        ],
        lifespan=lifespan,
    )
    app.state.room = room
    app.state.guard = ConnectionGuard()
    app.state.ws_precheck = room.ws_precheck
    return app
