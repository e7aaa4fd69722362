"""Rooms over worker processes: ``cyberplayer serve --protocol P --workers N``.

The parent process owns the one public port, the links and the study overview; N
worker processes each run the existing app (:func:`.server.create_app`) over their share
of the protocol's rooms (room ``i`` in worker ``i mod N``, so a room's recording folder
has one writer), each on its own 127.0.0.1 port. The parent's :class:`.proxy.Front`
routes a room's pages, API and WebSockets to its worker and everything else to the
parent's own small app (``/``, ``/study``, ``/api/study``, which gathers the workers'
answers).

The secrets (seat tokens, experimenter tokens, participant ids, the blinded aliases)
are drawn once, in the parent, and handed to each worker on its standard input (never on
its command line), so the links printed at start stay valid across a worker's restart.

**Crash and restart.** A worker that ends while the server runs (``SIGKILL``, a crash) is
replaced on the same rooms by a *spare*: a process that has already imported the package,
loaded the protocol's policies and built a room once (compiled kernels loaded), and waits
for its rooms; a new spare is started behind it. Each room continues its recording in the
next session's files and its protocol after the last completed trial
(:meth:`.study.StudyRoom._resume`); a participant who agreed to the consent text in an
earlier session of the room counts as agreed (:meth:`.study.StudyRoom.restore_consents`).
The trial under way when the worker died is played again from its start; its samples up
to the worker's last flush (:data:`.record.FLUSH_EVERY_S`) are in the earlier session's
file, flagged by no summary. Participants' pages reconnect by themselves.

Workers die with the parent, even when it is killed (``PR_SET_PDEATHSIG``,
:func:`cyberplayer.core.interrupts.worker_signals`), run in their own session (a Ctrl-C
in the terminal reaches the parent only) and are stopped by their pid on exit
(``SIGTERM``: their rooms stop and close their recordings; ``SIGKILL`` after
:data:`STOP_TIMEOUT_S`).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from cyberplayer.core.errors import CyberplayerError

#: Seconds a new worker has to import, load and report its port.
START_TIMEOUT_S = 180.0
#: Seconds a worker has to stop after ``SIGTERM`` before it is killed.
STOP_TIMEOUT_S = 15.0
#: Failed restarts in a row after which a worker's rooms stay down (the server goes on).
MAX_FAILED_RESTARTS = 3


def shares(rooms: int, workers: int) -> list[list[int]]:
    """The rooms (their places in the protocol) of each worker: room ``i`` in ``i mod N``.

    >>> shares(5, 2)
    [[0, 2, 4], [1, 3]]
    """
    return [list(range(k, rooms, workers)) for k in range(workers)]


def room_secrets(room: Any) -> dict[str, Any]:
    """What a room's links and blinding depend on, drawn at random when it was made."""
    return {
        "tokens": {str(k): v for k, v in room.tokens.items()},
        "experimenter": room.experimenter_token,
        "pids": {str(k): v for k, v in room.pids.items()},
        "aliases": list(room.aliases),
    }


def apply_secrets(room: Any, secrets: dict[str, Any]) -> None:
    """Give ``room`` the secrets of :func:`room_secrets` (its recording's ``meta.json`` is
    rewritten with its participant ids)."""
    room.tokens = {int(k): str(v) for k, v in secrets["tokens"].items()}
    room.experimenter_token = str(secrets["experimenter"])
    room.pids = {int(k): str(v) for k, v in secrets["pids"].items()}
    room.participant = dict(room.pids)
    room.aliases = [int(a) for a in secrets["aliases"]]
    if room.recorder is not None:
        room.recorder.write_meta(room.meta())


# ------------------------------------------------------------------ a worker process


def worker_main(argv: Sequence[str]) -> int:
    """A worker: ``--parent PID``; its settings, then its rooms, as JSON lines on stdin.

    Reports ``{"ready": ...}`` once loaded and ``{"port": ..., "resumed": {...}}`` once
    listening, as JSON lines on its standard output (anything else it prints goes to its
    standard error).
    """
    from cyberplayer.core.interrupts import worker_signals

    parent = int(argv[list(argv).index("--parent") + 1]) if "--parent" in argv else None
    worker_signals(parent)  # SIGINT ignored, SIGKILL when the parent dies
    report = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)  # stray prints of libraries must not fill the parent's pipe

    def say(obj: dict[str, Any]) -> None:
        report.write(json.dumps(obj) + "\n")
        report.flush()

    try:
        return _work(json.loads(sys.stdin.readline()), say)
    except CyberplayerError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2


def _work(spec: dict[str, Any], say: Callable[[dict[str, Any]], None]) -> int:
    from cyberplayer.app.live.guard import ACCEPT_BATCH, ConnectionGuard, LiveServer, max_pending
    from cyberplayer.app.live.portal import Access
    from cyberplayer.app.live.protocol import load_protocol
    from cyberplayer.app.live.server import create_app, uvicorn_config
    from cyberplayer.app.live.study import PolicyCache, study_rooms

    protocol = load_protocol(Path(spec["protocol"]))
    kw = {
        "host": spec["host"],
        "port": int(spec["port"]),
        "allow_origins": tuple(spec["allow_origins"]),
        "record_format": spec["record_format"],
    }
    policies = PolicyCache()
    study_rooms(protocol, None, indices=[0], policies=policies, **kw)  # a spare: warm
    say({"ready": True, "pid": os.getpid()})
    line = sys.stdin.readline()
    if not line:  # the parent stopped before it needed this spare
        return 0
    task = json.loads(line)
    record = None if spec["record"] is None else Path(spec["record"])
    rooms = study_rooms(protocol, record, indices=task["rooms"], policies=policies, **kw)
    for room in rooms:
        apply_secrets(room, task["secrets"][room.id])
        room.restore_consents()
    app = create_app(rooms)
    app.state.study_token = spec["study_token"]
    app.state.access = Access(spec["study_token"])
    app.state.guard = ConnectionGuard(per_ip=max_pending())  # all come from the parent
    sock = socket.socket(socket.AF_INET)
    sock.bind(("127.0.0.1", 0))
    port = int(sock.getsockname()[1])
    sock.listen(ACCEPT_BATCH)
    say({"port": port, "resumed": {r.id: r.resumed for r in rooms}})
    server = LiveServer(uvicorn_config(app, "127.0.0.1", port))
    server.run(sockets=[sock])
    return 0


# ------------------------------------------------------------------ the parent


class Worker:
    """One worker slot: its rooms and the process serving them now."""

    def __init__(self, index: int, rooms: list[int], names: list[str]) -> None:
        self.index, self.rooms, self.names = index, rooms, names
        self.proc: asyncio.subprocess.Process | None = None
        self.port: int | None = None
        self.resumed: dict[str, int] = {}
        self.restarts = 0
        self.recovery_s: list[float] = []  # from its end to its successor's port, s

    def describe(self) -> dict[str, Any]:
        return {
            "worker": self.index,
            "pid": None if self.proc is None else self.proc.pid,
            "rooms": self.names,
            "up": self.port is not None,
            "restarts": self.restarts,
            "recovery_s": [round(s, 3) for s in self.recovery_s],
        }


class _Failed(Exception):
    """A worker process ended or fell silent before it reported its port."""


class Supervisor:
    """The workers of one server: started, watched, restarted, stopped (by their pids)."""

    def __init__(
        self,
        spec: dict[str, Any],
        names: list[str],
        indices: list[int],
        workers: int,
        secrets: dict[str, dict[str, Any]],
        say: Callable[[str], None] = print,
    ) -> None:
        """``names`` and ``indices``: the rooms served and their places in the protocol."""
        self.spec, self.secrets, self.say = spec, secrets, say
        self.workers = [
            Worker(k, [indices[i] for i in share], [names[i] for i in share])
            for k, share in enumerate(shares(len(names), workers))
        ]
        self.by_room = {name: w for w in self.workers for name in w.names}
        self.stopping = False
        self._spare: asyncio.Task[asyncio.subprocess.Process] | None = None
        self._watchers: list[asyncio.Task[None]] = []
        self._procs: list[asyncio.subprocess.Process] = []  # every process started

    def port(self, room: str) -> int | None:
        """The port of the worker serving ``room`` now (None: restarting, or no such room:
        then the first worker's, whose app answers an unknown room as one server would)."""
        w = self.by_room.get(room, self.workers[0])
        return w.port

    async def _spawn(self) -> asyncio.subprocess.Process:
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "cyberplayer.app.live.workers",
            "--parent",
            str(os.getpid()),
            stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE,
            start_new_session=True,
        )
        self._procs.append(proc)
        assert proc.stdin is not None
        proc.stdin.write(json.dumps(self.spec).encode() + b"\n")
        with contextlib.suppress(ConnectionError):
            await proc.stdin.drain()
        return proc

    async def _assign(self, w: Worker, proc: asyncio.subprocess.Process) -> None:
        assert proc.stdin is not None and proc.stdout is not None
        task = {"rooms": w.rooms, "secrets": {n: self.secrets[n] for n in w.names}}
        try:
            proc.stdin.write(json.dumps(task).encode() + b"\n")
            await proc.stdin.drain()
        except ConnectionError:
            raise _Failed from None
        try:
            async with asyncio.timeout(START_TIMEOUT_S):
                while True:
                    line = await proc.stdout.readline()
                    if not line:
                        raise _Failed
                    with contextlib.suppress(ValueError):
                        reply = json.loads(line)
                        if isinstance(reply, dict) and "port" in reply:
                            break
        except TimeoutError:
            self._end(proc, signal.SIGKILL)
            raise _Failed from None
        w.proc, w.port, w.resumed = proc, int(reply["port"]), dict(reply.get("resumed", {}))
        self._watchers.append(asyncio.get_running_loop().create_task(self._watch(w, proc)))

    async def start(self) -> None:
        """Start every worker and a spare; :class:`CyberplayerError` if one does not start
        (every process started is stopped first)."""
        procs = [await self._spawn() for _ in self.workers]
        self._spare = asyncio.get_running_loop().create_task(self._spawn())
        results = await asyncio.gather(
            *(self._assign(w, p) for w, p in zip(self.workers, procs, strict=True)),
            return_exceptions=True,
        )
        failed = [w.index for w, r in zip(self.workers, results, strict=True) if r is not None]
        if failed:
            await self.stop()
            raise CyberplayerError(
                f"worker process(es) {failed} did not start (their error is above)"
            )

    async def _watch(self, w: Worker, proc: asyncio.subprocess.Process) -> None:
        code = await proc.wait()
        if self.stopping or w.proc is not proc:
            return
        ended = time.monotonic()
        w.port = None
        how = f"signal {-code}" if code < 0 else f"exit status {code}"
        self.say(
            f"worker {w.index} (pid {proc.pid}, rooms {', '.join(w.names)}) ended ({how}): "
            "restarting its rooms"
        )
        for _ in range(MAX_FAILED_RESTARTS):
            if self.stopping or self._spare is None:
                return
            spare = await self._spare
            self._spare = asyncio.get_running_loop().create_task(self._spawn())
            if spare.returncode is not None:
                continue
            try:
                await self._assign(w, spare)
            except _Failed:
                continue
            w.restarts += 1
            w.recovery_s.append(time.monotonic() - ended)
            self.say(
                f"worker {w.index} restarted: pid {spare.pid}, rooms {', '.join(w.names)}, "
                f"serving {w.recovery_s[-1]:.2f} s after the end of pid {proc.pid}"
            )
            return
        self.say(f"worker {w.index}: {MAX_FAILED_RESTARTS} restarts failed; its rooms are down")

    def _end(self, proc: asyncio.subprocess.Process, sig: int) -> None:
        if proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, sig)

    async def stop(self) -> None:
        """Stop every worker and spare by its pid (``SIGTERM``, then ``SIGKILL``)."""
        self.stopping = True
        if self._spare is not None:
            with contextlib.suppress(Exception):
                await self._spare  # a process being started is stopped with the others
        for task in self._watchers:
            task.cancel()
        for proc in self._procs:
            self._end(proc, signal.SIGTERM)
        for proc in self._procs:
            try:
                await asyncio.wait_for(proc.wait(), STOP_TIMEOUT_S)
            except TimeoutError:
                self._end(proc, signal.SIGKILL)
                await proc.wait()


async def get_json(port: int, path: str) -> Any:
    """GET ``path`` of the app on 127.0.0.1:``port``; its JSON (None when it fails)."""
    try:
        reader, writer = await asyncio.wait_for(asyncio.open_connection("127.0.0.1", port), 2.0)
    except (OSError, TimeoutError):
        return None
    try:
        writer.write(
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode()
        )
        raw = await asyncio.wait_for(reader.read(), 5.0)
        head, _, body = raw.partition(b"\r\n\r\n")
        if not head.startswith(b"HTTP/1.1 200"):
            return None
        return json.loads(body)
    except (OSError, TimeoutError, ValueError):
        return None
    finally:
        writer.close()


def home_app(rooms: list[Any], study_token: str, supervisor: Supervisor) -> Any:
    """The parent's own app: the index, the study overview and its JSON gathered from the
    workers (``rooms``: the rooms as the parent made them, never started: their names,
    order and ``Host`` checks)."""
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import JSONResponse, Response
    from starlette.routing import Route

    from cyberplayer.app.live.guard import ConnectionGuard, max_pending
    from cyberplayer.app.live.server import _index, _study_page, _study_refused

    async def study_api(request: Request) -> Response:
        if (refused := _study_refused(request)) is not None:
            return refused
        found: dict[str, Any] = {}
        for w in supervisor.workers:
            data = None
            if w.port is not None:
                data = await get_json(w.port, f"/api/study?token={study_token}")
            for r in (data or {}).get("rooms", []):
                found[r["room"]] = {**r, "worker": w.index}
            for name in w.names:
                found.setdefault(name, {"room": name, "phase": "restarting", "worker": w.index})
        return JSONResponse(
            {
                "rooms": [found[r.id] for r in rooms],
                "workers": [w.describe() for w in supervisor.workers],
            }
        )

    app = Starlette(
        routes=[
            Route("/", _index),
            Route("/study", _study_page),
            Route("/api/study", study_api),
        ]
    )
    app.state.rooms = {r.id: r for r in rooms}
    app.state.study_token = study_token
    app.state.guard = ConnectionGuard(per_ip=max_pending())  # all come from the proxy
    return app


def serve_workers(
    protocol_path: Path,
    rooms: list[Any],
    indices: list[int],
    config: Any,
    workers: int,
    sock: socket.socket,
    announce: Callable[[dict[str, int]], None],
) -> bool:
    """Serve ``rooms`` (made by the parent, never started; ``indices``: their places in
    the protocol) over ``workers`` processes on
    the bound public socket ``sock``; ``announce(resumed)`` prints the links once every
    worker serves. Returns whether a signal stopped the server."""
    import secrets as _secrets

    from cyberplayer.app.live.guard import LiveServer, uvicorn_config
    from cyberplayer.app.live.proxy import Front

    study_token = _secrets.token_urlsafe(16)
    spec = {
        "protocol": str(protocol_path.resolve()),
        "record": None if config.record is None else str(Path(config.record).resolve()),
        "record_format": config.record_format,
        "host": config.host,
        "port": config.port,
        "allow_origins": list(config.allow_origins),
        "study_token": study_token,
    }
    secrets = {r.id: room_secrets(r) for r in rooms}
    supervisor = Supervisor(
        spec, [r.id for r in rooms], indices, workers, secrets, lambda s: print(s, flush=True)
    )
    home_sock = socket.socket(socket.AF_INET)
    home_sock.bind(("127.0.0.1", 0))
    home = home_app(rooms, study_token, supervisor)
    server = LiveServer(uvicorn_config(home, "127.0.0.1", int(home_sock.getsockname()[1])))
    front = Front(supervisor.port, int(home_sock.getsockname()[1]))

    async def main() -> None:
        try:
            await supervisor.start()
            await front.start(sock)  # listening before the links are out
            resumed = {k: v for w in supervisor.workers for k, v in w.resumed.items()}
            announce(resumed)
            for w in supervisor.workers:
                assert w.proc is not None
                print(
                    f"worker {w.index}: pid {w.proc.pid}, rooms {', '.join(w.names)} "
                    f"(127.0.0.1:{w.port})"
                )
            print(f"study overview: {rooms[0].base_url()}/study?token={study_token}")
            print("press Ctrl-C to stop", flush=True)
            await server.serve(sockets=[home_sock])
        finally:
            front.close()
            await supervisor.stop()

    asyncio.run(main())
    return server.interrupted


if __name__ == "__main__":
    sys.exit(worker_main(sys.argv[1:]))
