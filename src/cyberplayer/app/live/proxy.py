"""The public port of ``serve --workers N``: a byte-level reverse proxy routing by path.

A connection's first request head is read (at most :data:`MAX_HEAD` bytes, within the
guard's :data:`~cyberplayer.app.live.guard.HANDSHAKE_TIMEOUT_S`), its path names the
target (:func:`route`): a room's pages, API and WebSockets go to the worker process that
runs the room, everything else to the parent's own app. From then on the bytes are
copied both ways unchanged (a WebSocket's frames are never parsed here), with flow
control: a client that does not read pauses its worker connection, so the worker's own
bounded send queue drops that client's oldest frames as it would without the proxy.

A request that is not a WebSocket upgrade is forwarded with ``Connection: close``: the
next request of the client comes on a new connection and is routed again (a browser
keeping one connection alive from the study page to a room's page would otherwise reach
the wrong process). The proxy's own :class:`~cyberplayer.app.live.guard.ConnectionGuard`
closes connections that send no request head in time and keeps at most
:data:`~cyberplayer.app.live.guard.PER_IP_PENDING` of them per client address; once a head
is forwarded, the worker's deadline applies (its connections all come from 127.0.0.1,
so its own per-address cap is lifted).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
from collections.abc import Callable

from cyberplayer.app.live.guard import ACCEPT_BATCH, LISTEN_BACKLOG, ConnectionGuard

#: Longest request head accepted (bytes); a longer one is answered 431 and closed.
MAX_HEAD = 16 * 1024
#: Write-buffer limits of each side (bytes): above the high mark the other side pauses.
HIGH_WATER = 64 * 1024
LOW_WATER = 16 * 1024


def route(path: str) -> str | None:
    """The room a request path belongs to (its worker serves it), or None (the parent's).

    >>> route("/play/a?seat=0"), route("/ws/a/experimenter"), route("/api/a/stats")
    ('a', 'a', 'a')
    >>> route("/api/study"), route("/study"), route("/join?x=1"), route("/api/p/tok")
    (None, None, None, None)
    """
    parts = path.split("?", 1)[0].split("/")
    if len(parts) < 3 or parts[0] != "" or not parts[2]:
        return None
    if parts[1] in ("play", "experimenter") and len(parts) == 3:
        return parts[2]
    if parts[1] == "ws" and (len(parts) == 3 or parts[3:] == ["experimenter"]):
        return parts[2]
    if parts[1] == "api" and parts[3:] == ["stats"] and parts[2] != "p":
        return parts[2]
    return None


def forwarded_head(head: bytes) -> tuple[str, bytes] | None:
    """The path of a request head and the head to forward (``Connection: close`` unless it
    is a WebSocket upgrade), or None for a head that is not an HTTP/1 request."""
    lines = head.split(b"\r\n")
    request = lines[0].split(b" ")
    if len(request) != 3 or not request[2].startswith(b"HTTP/1."):
        return None
    try:
        path = request[1].decode("ascii")
    except UnicodeDecodeError:
        return None
    headers = [h for h in lines[1:] if h]
    upgrade = any(
        h.split(b":", 1)[0].strip().lower() == b"upgrade"
        and b"websocket" in h.split(b":", 1)[-1].lower()
        for h in headers
    )
    if not upgrade:
        keep = (b"connection", b"keep-alive")
        headers = [h for h in headers if h.split(b":", 1)[0].strip().lower() not in keep]
        headers.append(b"Connection: close")
    return path, b"\r\n".join([lines[0], *headers]) + b"\r\n\r\n"


def _answer(status: str, text: str) -> bytes:
    body = text.encode()
    return (
        f"HTTP/1.1 {status}\r\nContent-Type: text/plain; charset=utf-8\r\n"
        f"Content-Length: {len(body)}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n"
    ).encode() + body


#: Where a connection goes: a port on 127.0.0.1, or (host, port).
Address = int | tuple[str, int]


class Front:
    """The proxy: ``target(room)`` gives the address of a room's server (None: not up now,
    answered 503; the pages retry), ``home`` the address of everything else (None: the
    proxy answers 404 itself, as the router of :func:`router_main` does)."""

    def __init__(self, target: Callable[[str], Address | None], home: Address | None) -> None:
        self.target, self.home = target, home
        self.guard = ConnectionGuard()
        self.server: asyncio.AbstractServer | None = None
        self.forwarded = 0  # connections handed to a worker or the parent's app
        self.refused = 0  # answered by the proxy itself (503, 400, 431)

    def address_for(self, path: str) -> Address | None:
        room = route(path)
        return self.home if room is None else self.target(room)

    async def start(self, sock: socket.socket) -> None:
        """Serve on the bound socket ``sock``: a few accepts per event-loop turn, then the
        long kernel queue (as :class:`~cyberplayer.app.live.guard.LiveServer`)."""
        loop = asyncio.get_running_loop()
        self.server = await loop.create_server(
            lambda: _Client(self), sock=sock, backlog=ACCEPT_BATCH
        )
        sock.listen(LISTEN_BACKLOG)

    def close(self) -> None:
        if self.server is not None:
            self.server.close()


class _Client(asyncio.Protocol):
    """A public connection: its head read, then copied to and from its upstream."""

    def __init__(self, front: Front) -> None:
        self.front = front
        self.transport: asyncio.Transport | None = None
        self.peer: tuple[str, int] | None = None
        self.buf = bytearray()
        self.up: asyncio.Transport | None = None
        self.connecting = False
        self.closed = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        transport.set_write_buffer_limits(HIGH_WATER, LOW_WATER)
        peer = transport.get_extra_info("peername")
        self.peer = (str(peer[0]), int(peer[1])) if isinstance(peer, tuple) else None
        self.front.guard.admit(self.peer, transport)

    def data_received(self, data: bytes) -> None:
        if self.up is not None:
            self.up.write(data)
            return
        self.buf += data
        if self.connecting:
            return
        end = self.buf.find(b"\r\n\r\n", 0, MAX_HEAD + 4)
        if end < 0:
            if len(self.buf) > MAX_HEAD:
                self._answer("431 Request Header Fields Too Large", "request head too large\n")
            return
        parsed = forwarded_head(bytes(self.buf[:end]))
        if parsed is None:
            self._answer("400 Bad Request", "bad request\n")
            return
        path, head = parsed
        address = self.front.address_for(path)
        if address is None:
            if route(path) is None:
                self._answer("404 Not Found", "not found\n")
            else:
                self._answer("503 Service Unavailable", "the room is restarting: retry shortly\n")
            return
        first = head + bytes(self.buf[end + 4 :])
        self.buf.clear()
        self.connecting = True
        assert self.transport is not None
        self.transport.pause_reading()
        asyncio.get_running_loop().create_task(self._connect(address, first))

    async def _connect(self, address: Address, first: bytes) -> None:
        loop = asyncio.get_running_loop()
        host, port = ("127.0.0.1", address) if isinstance(address, int) else address
        try:
            up, _ = await loop.create_connection(lambda: _Upstream(self), host, port)
        except OSError:
            self._answer("503 Service Unavailable", "the room is restarting: retry shortly\n")
            return
        assert isinstance(up, asyncio.Transport)
        if self.closed or self.transport is None:
            up.close()
            return
        up.set_write_buffer_limits(HIGH_WATER, LOW_WATER)
        up.write(first + bytes(self.buf))
        self.buf.clear()
        self.up = up
        self.front.forwarded += 1
        self.front.guard.trust(self.peer)  # the worker's own deadline applies from now on
        self.transport.resume_reading()

    def _answer(self, status: str, text: str) -> None:
        self.front.refused += 1
        if self.transport is not None and not self.closed:
            self.transport.write(_answer(status, text))
            self.transport.close()

    def eof_received(self) -> bool | None:
        if self.up is not None and self.up.can_write_eof():
            self.up.write_eof()  # a half-close goes on; the upstream's close ends both
            return True
        return None

    def connection_lost(self, exc: Exception | None) -> None:
        self.closed = True
        self.front.guard.forget(self.peer)
        if self.up is not None:
            self.up.close()

    def pause_writing(self) -> None:  # the client does not read: stop reading its upstream
        if self.up is not None:
            with contextlib.suppress(RuntimeError):
                self.up.pause_reading()

    def resume_writing(self) -> None:
        if self.up is not None:
            with contextlib.suppress(RuntimeError):
                self.up.resume_reading()


class _Upstream(asyncio.Protocol):
    """The connection to a worker (or the parent's app) of one public connection."""

    def __init__(self, client: _Client) -> None:
        self.client = client
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport

    def data_received(self, data: bytes) -> None:
        t = self.client.transport
        if t is not None and not self.client.closed:
            t.write(data)

    def eof_received(self) -> bool | None:
        return None  # the upstream's end ends the public connection (connection_lost)

    def connection_lost(self, exc: Exception | None) -> None:
        t = self.client.transport
        if t is not None and not self.client.closed:
            t.close()  # what was written is still sent, then the connection closes

    def pause_writing(self) -> None:  # the upstream does not read: stop reading the client
        t = self.client.transport
        if t is not None:
            with contextlib.suppress(RuntimeError):
                t.pause_reading()

    def resume_writing(self) -> None:
        t = self.client.transport
        if t is not None:
            with contextlib.suppress(RuntimeError):
                t.resume_reading()


# ------------------------------------------------------------------ beyond one machine


def shard_table(rooms: list[str], shards: list[tuple[str, int]]) -> dict[str, tuple[str, int]]:
    """Room ``i`` of a protocol on shard ``i mod N`` (the rule of ``serve --shard K/N``).

    >>> shard_table(["a", "b", "c"], [("10.0.0.1", 8000), ("10.0.0.2", 8000)])["c"]
    ('10.0.0.1', 8000)
    """
    return {name: shards[i % len(shards)] for i, name in enumerate(rooms)}


def _address(text: str, lowest: int = 1) -> tuple[str, int]:
    host, colon, port = text.rpartition(":")
    if not colon or not host or not port.isdigit() or not lowest <= int(port) < 65536:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


def router_main(argv: list[str] | None = None) -> int:
    """``python -m cyberplayer.app.live.proxy --listen HOST:PORT --protocol P --shard
    HOST:PORT ...``: one public port for a study whose rooms are served by N ``serve
    --protocol P --shard K/N`` servers (the K-th ``--shard`` given runs ``--shard K/N``)."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m cyberplayer.app.live.proxy")
    ap.add_argument("--listen", required=True, metavar="HOST:PORT")
    ap.add_argument("--protocol", required=True, metavar="FILE.toml")
    ap.add_argument("--shard", action="append", required=True, metavar="HOST:PORT")
    args = ap.parse_args(argv)
    from pathlib import Path

    from cyberplayer.app.live.protocol import load_protocol
    from cyberplayer.core.errors import CyberplayerError

    try:
        listen = _address(args.listen, lowest=0)  # 0: any free port
        shards = [_address(s) for s in args.shard]
        rooms = [name for name, _ in load_protocol(Path(args.protocol)).rooms]
        sock = socket.socket(socket.AF_INET6 if ":" in listen[0] else socket.AF_INET)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(listen)
    except (ValueError, OSError, CyberplayerError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    table = shard_table(rooms, shards)
    for name, (host, port) in table.items():
        print(f"room {name}: {host}:{port}")
    front = Front(lambda room: table.get(room, shards[0]), None)  # unknown: its 404

    async def main() -> None:
        import signal
        import threading

        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await front.start(sock)
        print(f"routing on {listen[0]}:{sock.getsockname()[1]}", flush=True)
        await stop.wait()
        # whatever the loop's shutdown then waits for, the router is gone within 10 s
        watchdog = threading.Timer(10.0, os._exit, (130,))
        watchdog.daemon = True  # a normal exit does not wait for it
        watchdog.start()
        front.close()

    asyncio.run(main())
    return 130


if __name__ == "__main__":
    raise SystemExit(router_main())
