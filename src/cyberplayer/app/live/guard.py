"""Defences of the live server against idle, slow, flooding and foreign connections.

* :class:`ConnectionGuard`: a TCP connection is *pending* from its accept until its
  WebSocket is authenticated (right room, seat or experimenter token). A pending connection
  is closed :data:`HANDSHAKE_TIMEOUT_S` after its accept (idle sockets, slowly sent
  headers, page requests kept alive); at most :data:`PER_IP_PENDING` are kept per client
  address and :func:`max_pending` in all (from the open-files limit): to admit a new one
  the oldest is closed, so a new participant always gets in and the server never runs out
  of file descriptors.
* :class:`GuardedH11Protocol`, :class:`GuardedWSProtocol`: uvicorn's protocols, reporting
  every connection to the app's guard.
* :class:`LiveServer`: uvicorn's server accepting at most :data:`ACCEPT_BATCH` connections
  per event-loop turn from a kernel queue of :data:`LISTEN_BACKLOG`, so that an accept
  storm is spread over many turns and the game's tick keeps its time.
* :class:`MessageRate`: messages of one connection per second.
* :class:`RateLimitFilter`: at most :data:`LOG_BURST` identical log records per
  :data:`LOG_WINDOW_S` (no flood of identical tracebacks), then one count of the rest.
* :func:`host_allowed`, :func:`origin_allowed`: the ``Host`` and ``Origin`` checks.
* :func:`uvicorn_config`, :class:`ServerThread`: uvicorn set up with all of the above (the
  ``serve`` command, tests, benchmarks).
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import hashlib
import ipaddress
import json
import logging
import resource
import socket
import struct
import time
from collections import OrderedDict
from collections.abc import Iterator, Mapping
from typing import Any
from urllib.parse import urlsplit

import uvicorn
from starlette.applications import Starlette
from uvicorn.protocols.http.h11_impl import H11Protocol
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

from cyberplayer.core.errors import CyberplayerError

#: Seconds a connection has, from its accept, to become an authenticated WebSocket.
HANDSHAKE_TIMEOUT_S = 5.0
#: Pending (not yet authenticated) connections kept per client address.
PER_IP_PENDING = 32
#: Pending connections kept in all, at most (fewer with a low open-files limit).
MAX_PENDING = 512
#: File descriptors kept free for the room (recording, pages, authenticated sockets).
FD_RESERVE = 160
#: Connections accepted per event-loop turn, and the kernel's queue of waiting ones.
ACCEPT_BATCH = 4
LISTEN_BACKLOG = 2048
#: WebSocket keep-alive: a ping every this many seconds, closed without a pong in as long.
PING_INTERVAL_S = 5.0
#: Identical log records let through per window, and the window, s.
LOG_BURST = 5
LOG_WINDOW_S = 10.0

#: Largest client message, bytes; a bigger one closes that connection with code 1009.
MAX_MESSAGE_BYTES = 1024

_LOGGERS = ("asyncio", "uvicorn.error", "cyberplayer.app.live")

Peer = tuple[str, int]


def max_pending() -> int:
    """Pending connections allowed in all: :data:`MAX_PENDING`, or fewer so that they and
    :data:`FD_RESERVE` fit in the soft open-files limit (``ulimit -n``)."""
    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY:
        return MAX_PENDING
    return max(8, min(MAX_PENDING, int(soft) - FD_RESERVE))


class ConnectionGuard:
    """Pending connections of one server: their deadline and the per-address and total caps.

    ``admit`` is called on every accepted connection, ``trust`` when its WebSocket is
    authenticated, ``forget`` when it is closed. ``closed`` counts the connections the
    guard closed, by reason (``timeout``, ``per_ip``, ``total``).
    """

    def __init__(
        self,
        *,
        timeout_s: float = HANDSHAKE_TIMEOUT_S,
        per_ip: int = PER_IP_PENDING,
        total: int | None = None,
    ) -> None:
        self.timeout_s = timeout_s
        self.per_ip = per_ip
        self.total = max_pending() if total is None else total
        self._pending: OrderedDict[Peer, tuple[asyncio.BaseTransport, asyncio.TimerHandle]]
        self._pending = OrderedDict()
        self._by_ip: dict[str, OrderedDict[Peer, None]] = {}
        self.closed = {"timeout": 0, "per_ip": 0, "total": 0}

    @property
    def pending(self) -> int:
        return len(self._pending)

    def admit(self, peer: Peer | None, transport: asyncio.BaseTransport) -> None:
        """Start the deadline of a new connection; close the oldest ones over a cap."""
        if peer is None:  # not a TCP peer (a Unix socket): nothing to count
            return
        self.forget(peer)  # a port used again before the old connection's end was seen
        same = self._by_ip.setdefault(peer[0], OrderedDict())
        while len(same) >= self.per_ip:
            self._close(next(iter(same)), "per_ip")
        while len(self._pending) >= self.total:
            self._close(next(iter(self._pending)), "total")
        loop = asyncio.get_running_loop()
        timer = loop.call_later(self.timeout_s, self._close, peer, "timeout")
        self._pending[peer] = (transport, timer)
        self._by_ip.setdefault(peer[0], OrderedDict())[peer] = None

    def trust(self, peer: Any) -> None:
        """The connection of ``peer`` authenticated: no deadline, not counted any more."""
        if peer is not None:
            self.forget((str(peer[0]), int(peer[1])))

    def forget(self, peer: Peer | None) -> None:
        """The connection of ``peer`` was closed (or trusted): stop counting it."""
        if peer is None:
            return
        entry = self._pending.pop(peer, None)
        if entry is not None:
            entry[1].cancel()
        same = self._by_ip.get(peer[0])
        if same is not None:
            same.pop(peer, None)
            if not same:
                del self._by_ip[peer[0]]

    def _close(self, peer: Peer, reason: str) -> None:
        entry = self._pending.get(peer)
        self.forget(peer)
        if entry is not None:
            self.closed[reason] += 1
            transport = entry[0]
            abort = getattr(transport, "abort", None)
            if abort is not None:
                abort()  # frees the socket now, no lingering close handshake
            else:  # pragma: no cover - every TCP transport has abort()
                transport.close()


def _guard_of(config: Any) -> ConnectionGuard | None:
    state = getattr(config.app, "state", None)
    return getattr(state, "guard", None)


class GuardedH11Protocol(H11Protocol):
    """uvicorn's HTTP/1.1 protocol, reporting connections to ``app.state.guard``."""

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        guard = _guard_of(self.config)
        if guard is not None:
            guard.admit(self.client, transport)

    def connection_lost(self, exc: Exception | None) -> None:
        guard = _guard_of(self.config)
        if guard is not None:
            guard.forget(self.client)
        super().connection_lost(exc)

    def handle_websocket_upgrade(self, event: Any) -> None:
        """Refuse a WebSocket that ``app.state.ws_precheck`` refuses here, cheaply.

        The handshake is answered and closed with 1008 and the reason, as the app would,
        without a WebSocket protocol, an ASGI task or routing: a storm of wrong tokens
        costs little of the event loop's time.
        """
        precheck = getattr(getattr(self.config.app, "state", None), "ws_precheck", None)
        reason = precheck(self.scope) if precheck is not None else None
        if reason is None or not self._refuse_websocket(reason):
            super().handle_websocket_upgrade(event)

    def _refuse_websocket(self, reason: str) -> bool:
        headers = dict(self.headers)
        key = headers.get(b"sec-websocket-key", b"")
        try:
            valid = len(base64.b64decode(key, validate=True)) == 16
        except ValueError:
            valid = False
        if not valid or headers.get(b"sec-websocket-version") != b"13":
            return False  # let the WebSocket library answer a malformed handshake
        accept = base64.b64encode(hashlib.sha1(key + _WS_GUID).digest())
        payload = struct.pack("!H", 1008) + reason.encode()[:123]
        self.transport.write(
            b"HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\n"
            b"Connection: Upgrade\r\nSec-WebSocket-Accept: "
            + accept
            + b"\r\n\r\n"
            + bytes([0x88, len(payload)])
            + payload
        )
        self.transport.close()
        return True


_WS_GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"


class GuardedWSProtocol(WebSocketsSansIOProtocol):
    """uvicorn's WebSocket protocol, reporting the end of connections to the guard.

    A text message that is not UTF-8 closes its connection with 1007 as uvicorn does, with
    one warning line in the log instead of uvicorn's traceback: a client's bad input is
    not a fault of the server.
    """

    def send_receive_event_to_app(self) -> None:
        if self.curr_msg_data_type == "text" and not self.close_sent:
            try:
                b"".join(self.frames).decode()
            except UnicodeDecodeError:
                self.frames = []
                self.logger.warning(
                    "closed the WebSocket of %s (1007): a text message that is not UTF-8",
                    f"{self.client[0]}:{self.client[1]}" if self.client else "a client",
                )
                self.conn.send_close(1007)
                self.handle_parser_exception()
                return
        super().send_receive_event_to_app()

    def connection_lost(self, exc: Exception | None) -> None:
        guard = _guard_of(self.config)
        if guard is not None:
            guard.forget(self.client)
        super().connection_lost(exc)


class LiveServer(uvicorn.Server):
    """uvicorn's server, its sockets listening again with a long queue after start-up.

    uvicorn passes its ``backlog`` both to ``listen()`` and to asyncio's accept loop (as
    the connections accepted per event-loop turn): the config has :data:`ACCEPT_BATCH`,
    and once the server is up its sockets listen again with :data:`LISTEN_BACKLOG`.
    """

    #: Whether a signal (Ctrl-C, SIGTERM) stopped the server (``serve`` then exits 130).
    interrupted = False

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        await super().startup(sockets=sockets)
        for sock in sockets or ():
            sock.listen(LISTEN_BACKLOG)

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        """uvicorn's shutdown; a second Ctrl-C (uvicorn's force exit) skips the wait for
        connections to close, but not the rooms' stop, which closes their recordings."""
        lifespan = self.lifespan
        stop = lifespan.shutdown
        stopped = False

        async def stop_once() -> None:
            nonlocal stopped
            if not stopped:
                stopped = True
                await stop()

        lifespan.shutdown = stop_once
        await super().shutdown(sockets=sockets)
        await stop_once()

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        """uvicorn's signal handlers for the run; the signals it caught are not raised
        again afterwards (inside the event loop's last steps, where a Ctrl-C pressed twice
        gave tracebacks) but recorded in :attr:`interrupted`."""
        with super().capture_signals():
            try:
                yield
            finally:
                captured = getattr(self, "_captured_signals", None)
                if captured:
                    self.interrupted = True
                    captured.clear()


class MessageRate:
    """Count one connection's messages per second (windows of 1 s from the first)."""

    def __init__(self) -> None:
        self.start = -1.0
        self.count = 0

    def hit(self, now: float) -> int:
        """Count a message at ``now`` (s); the number in the current 1 s window."""
        if now - self.start >= 1.0:
            self.start, self.count = now, 0
        self.count += 1
        return self.count


class RateLimitFilter(logging.Filter):
    """Let through at most ``burst`` records of one kind per ``window_s``.

    Records are of one kind when they share logger, level, message template and exception
    type. The first record of a kind after a window in which some were held back carries
    the count of those (``(N similar messages suppressed)``).
    """

    def __init__(self, burst: int = LOG_BURST, window_s: float = LOG_WINDOW_S) -> None:
        super().__init__()
        self.burst, self.window_s = burst, window_s
        self._seen: dict[tuple[Any, ...], list[float]] = {}  # kind -> [start, passed, held]

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[0] if record.exc_info else None
        kind = (record.name, record.levelno, str(record.msg), exc)
        now = time.monotonic()
        seen = self._seen.get(kind)
        if seen is None or now - seen[0] >= self.window_s:
            held = 0 if seen is None else int(seen[2])
            if len(self._seen) > 1000:
                self._seen.clear()
            self._seen[kind] = [now, 1, 0]
            if held:
                record.msg = f"{record.msg} ({held} similar messages suppressed)"
            return True
        if seen[1] < self.burst:
            seen[1] += 1
            return True
        seen[2] += 1
        return False


_FILTER = RateLimitFilter()


def install_log_limits() -> None:
    """Rate-limit the records of the loggers a server under attack writes to (idempotent)."""
    for name in _LOGGERS:
        logger = logging.getLogger(name)
        if _FILTER not in logger.filters:
            logger.addFilter(_FILTER)


# ---------------------------------------------------------------- Host and Origin


def check_origin_url(text: str) -> str:
    """``text`` as an origin (``scheme://host[:port]``, lower case), or CyberplayerError."""
    try:
        parts = urlsplit(text.strip())  # 'http://[::1' is a ValueError here
        port = parts.port
    except ValueError:
        parts, port = urlsplit(""), -1
    host = parts.hostname or ""
    if (
        not host.isascii()
        or not all(c.isalnum() or c in ".-:" for c in host)  # 'http://a b': no host
        or parts.scheme not in ("http", "https")
        or not parts.hostname
        or port == -1
        or parts.path not in ("", "/")
        or parts.query
        or parts.fragment
        or parts.username
        or parts.password
    ):
        raise CyberplayerError(
            f"--allow-origin must look like http://host:port (no path), got {text!r}"
        )
    return f"{parts.scheme}://{parts.netloc.lower()}"


def _hostname(host: str) -> str:
    if host.startswith("["):
        return host[1 : host.find("]")] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def host_allowed(host: str | None, allow_origins: tuple[str, ...]) -> bool:
    """Whether a request's ``Host`` header names this server.

    An IP address or ``localhost`` (any port) is; a name only when an ``--allow-origin``
    URL has it (a page of another name resolving to this machine, DNS rebinding, is not).
    No ``Host`` header (HTTP/1.0 clients) is allowed.
    """
    if host is None:
        return True
    name = _hostname(host.strip().lower())
    if name == "localhost":
        return True
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        pass
    return any(urlsplit(o).hostname == name for o in allow_origins)


def origin_allowed(
    origin: str | None, host: str | None, scheme: str, allow_origins: tuple[str, ...]
) -> bool:
    """Whether a WebSocket's ``Origin`` is the server's own or one of ``allow_origins``.

    The server's own origin is the page's: ``http(s)://<Host header>``. Clients that send
    no ``Origin`` (not browsers: scripts, VR front ends) are allowed; ``null`` is not.
    """
    if origin is None:
        return True
    origin = origin.strip().lower()
    if host is not None:
        page = "https" if scheme in ("https", "wss") else "http"
        if origin == f"{page}://{host.strip().lower()}":
            return True
    return origin in allow_origins


# ------------------------------------------------------------------ messages


def decode_message(message: Mapping[str, Any]) -> tuple[Any, str | None]:
    """The JSON value of a text or bytes message, or (None, why it is not one)."""
    data = message.get("text")
    try:
        payload = json.loads(
            data if data is not None else (message.get("bytes") or b""), parse_constant=_no_constant
        )
    except RecursionError:
        return None, "message nested too deeply"
    except (ValueError, UnicodeDecodeError):  # also ints of over 4,300 digits
        return None, "not a JSON message"
    return payload, None


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number")


def message_size(message: Mapping[str, Any]) -> int:
    data = message.get("text")
    if data is None:
        return len(message.get("bytes") or b"")
    return len(data.encode()) if len(data) * 4 > MAX_MESSAGE_BYTES else len(data)


# ------------------------------------------------------------------ serving


def uvicorn_config(app: Starlette, host: str, port: int, **kwargs: Any) -> Any:
    """The uvicorn settings the live server needs.

    Small frames, no compression; the guarded protocols (deadlines and caps of
    :mod:`cyberplayer.app.live.guard`), a few accepts per event-loop turn, pings every
    :data:`~cyberplayer.app.live.guard.PING_INTERVAL_S`; client addresses from the TCP peer,
    never from ``X-Forwarded-For`` (which anyone may send).
    """
    import uvicorn

    install_log_limits()
    return uvicorn.Config(
        app,
        host=host,
        port=port,
        ws_max_size=4 * MAX_MESSAGE_BYTES,
        ws_per_message_deflate=False,
        log_level=kwargs.pop("log_level", "warning"),
        lifespan="on",
        http=GuardedH11Protocol,
        ws=GuardedWSProtocol,
        backlog=ACCEPT_BATCH,
        ws_ping_interval=PING_INTERVAL_S,
        ws_ping_timeout=PING_INTERVAL_S,
        timeout_keep_alive=int(HANDSHAKE_TIMEOUT_S),
        proxy_headers=False,
        **kwargs,
    )


class ServerThread:
    """Run a live app on uvicorn in a background thread (tests, benchmarks).

    Binds ``host`` on a free port; use as a context manager. ``url`` is the base URL.

    >>> # with ServerThread(create_app(config)) as srv: print(srv.url)
    """

    def __init__(self, app: Starlette, host: str = "127.0.0.1", port: int = 0) -> None:
        import socket
        import threading

        self.app = app
        self.sock = socket.socket(socket.AF_INET)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.port = int(self.sock.getsockname()[1])
        self.host = host
        self.url = f"http://{host}:{self.port}"
        for room in getattr(app.state, "rooms", {"": app.state.room}).values():
            room.port = self.port
        self.server = LiveServer(uvicorn_config(app, host, self.port))
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True
        )

    def __enter__(self) -> ServerThread:
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the live server did not start")
            time.sleep(0.01)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)
        self.sock.close()
