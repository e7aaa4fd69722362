"""One room of the live server: its game, seats, tokens, connections, clocks and recording.

A :class:`Room` ticks its :class:`~cyberplayer.app.live.game.LiveGame` every
:data:`cyberplayer.core.constants.DT` seconds on absolute deadlines (:meth:`Room.start`) and
sends every connection its frame through a bounded queue (:class:`Client`: a slow client
loses its oldest frames, never delays the tick or the others).

Blinding: unless ``LiveConfig.labels`` is set, a participant's frames carry only their own
seat and, for the others, an alias (``id``, drawn per room) and the position: no kind, no
name, no seat number, so neither the page nor its network traffic tells a person from a
cyber player or a virtual trainer. With labels, every player has its ``name``, the same
name as on the experimenter's page.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import secrets
import time
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np
from starlette.websockets import WebSocket

from cyberplayer.app.live.game import InputStats, LiveConfig, LiveGame
from cyberplayer.app.live.guard import MessageRate, host_allowed, origin_allowed
from cyberplayer.app.live.record import Recorder
from cyberplayer.app.live.summary import feedback, trial_summary
from cyberplayer.app.live.timing import ClientClock
from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.core.version import __version__
from cyberplayer.io.files import provenance
from cyberplayer.policy import Policy

#: Frames queued for one client before the oldest are dropped.
SEND_QUEUE = 16
#: Window of the live group-synchronisation estimate on the experimenter page, s.
SYNC_WINDOW_S = 10.0
#: Longest seat number in a URL (digits).
MAX_SEAT_DIGITS = 4
#: How early a tick's timer aims (the event loop wakes up to about 1 ms late).
_TIMER_SLACK_S = 0.001
#: Queue marker of a ping: the sender stamps it with the server's clock as it goes out.
PING = "\0ping"
CLOSE_REPLACED = 4001
#: Connection events (connect, disconnect, consent) ``meta.json`` lists: the first and the
#: last ones; those between are counted (``connections_omitted``), so a participant who
#: reconnects thousands of times cannot grow the file without bound (the counts of every
#: seat's connects and disconnects are in its ``input``).
EVENTS_FIRST, EVENTS_LAST = 100, 400


async def close_ws(ws: WebSocket, code: int, reason: str) -> None:
    """Close ``ws`` with ``code``; a socket already gone is not an error."""
    with contextlib.suppress(Exception):
        await ws.close(code=code, reason=reason)


class Client:
    """One WebSocket connection and its bounded send queue.

    ``stats`` (a human seat's input counters) counts the frames dropped for it.
    """

    def __init__(self, ws: WebSocket, stats: InputStats | None = None, clock: Any = None) -> None:
        self.ws = ws
        #: Frames not sent yet, oldest first (at most :data:`SEND_QUEUE`; None: stop). A
        #: plain deque and one waiter: a room pushes to each client every tick, and an
        #: ``asyncio.Queue``'s bookkeeping cost more than the frame's encoding.
        self.queue: deque[str | None] = deque()
        self._waiter: asyncio.Future[None] | None = None
        self.rate = MessageRate()
        self.dropped_frames = 0
        self.last_error = -math.inf
        self.stats = stats
        self.clock = clock  # the server clock (a callable) that stamps pings

    def error(self, reason: str, now: float) -> None:
        """Tell the client what was wrong with its message (at most once a second)."""
        if now - self.last_error >= 1.0:
            self.last_error = now
            self.push(json.dumps({"type": "error", "reason": reason}))

    def push(self, text: str | None) -> None:
        """Queue a frame; drop the oldest one if the client is not keeping up."""
        queue = self.queue
        while len(queue) >= SEND_QUEUE:
            queue.popleft()
            self.dropped_frames += 1
            if self.stats is not None:
                self.stats.dropped_frames += 1
        queue.append(text)
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    async def next_frame(self) -> str | None:
        """The oldest queued frame, waiting for one."""
        while not self.queue:
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        return self.queue.popleft()

    async def sender(self) -> None:
        while True:
            text = await self.next_frame()
            if text is None:
                return
            if text == PING and self.clock is not None:
                text = json.dumps({"type": "ping", "s": round(self.clock(), 6)})
            await self.ws.send_text(text)


def _aliases(n: int) -> list[int]:
    """Distinct random 3-digit aliases of ``n`` seats (what blinded frames call them)."""
    rng = np.random.default_rng(secrets.randbits(64))
    return [int(a) for a in rng.choice(np.arange(100, 1000), size=n, replace=False)]


class Room:
    """One game room: the game, the seats' tokens, connections, clocks, recording and loop."""

    def __init__(self, config: LiveConfig, policy: Policy | None = None) -> None:
        self.config = config
        self.game = LiveGame(config, policy)
        self.id = config.room or secrets.token_urlsafe(6)
        self.port = config.port  # the port actually bound, for the printed URLs
        self.tokens = {i: secrets.token_urlsafe(16) for i in self.game.humans}
        given = list(config.participants)
        self.pids = {
            i: given[k] if k < len(given) else f"P-{secrets.token_hex(3)}"
            for k, i in enumerate(self.game.humans)
        }
        self.participant = dict(self.pids)  # the id of who plays each seat now
        self.experimenter_token = secrets.token_urlsafe(16)
        self.players: dict[int, Client] = {}
        self.experimenters: dict[Client, None] = {}  # oldest first
        self.clocks = {i: ClientClock() for i in self.game.humans}
        self.aliases = _aliases(self.game.n)
        self.events: list[dict[str, Any]] = []  # connects and disconnects, for meta.json
        self.events_omitted = 0  # events dropped from the middle of the list (EVENTS_FIRST)
        self.phase = "waiting"  # waiting, countdown, running, ended
        self.countdown_end = 0.0
        self.started_trials = 0
        self.summaries: list[dict[str, Any]] = []
        self.history: list[np.ndarray] = []
        self.stand_in: list[np.ndarray] = []
        self.intervals: deque[float] = deque(maxlen=200_000)
        self.sync_t: list[tuple[float, float | None]] = []
        self._sync_busy = False
        self._summary_task: asyncio.Task[None] | None = None
        self._task: asyncio.Task[None] | None = None
        self._epoch = (time.time(), time.monotonic())
        self.recorder = (
            None if config.record is None else Recorder(config.record, config.record_format)
        )
        self.recording_error: str | None = None  # set when the recording stopped
        self.game.warm_up()
        self.names = [s.name for s in self.game.seats]
        self.kinds = [s.kind for s in self.game.seats]
        if self.recorder is not None:
            self.recorder.write_meta(self.meta())
            if self.recorder.error is not None:
                raise CyberplayerError(f"cannot record to {config.record}: {self.recorder.error}")

    def server_now(self) -> float:
        """The server's clock: Unix seconds, advancing monotonically from the room's start."""
        return self._epoch[0] + (time.monotonic() - self._epoch[1])

    # --------------------------------------------------------------- URLs, auth

    def base_url(self) -> str:
        host = self.config.host
        if ":" in host and not host.startswith("["):
            host = f"[{host}]"
        return f"{'https' if self.config.tls else 'http'}://{host}:{self.port}"

    def join_urls(self) -> dict[int, str]:
        """One join URL per human seat, each with that seat's token and participant id."""
        return {
            i: f"{self.base_url()}/play/{self.id}?seat={i}&token={tok}&pid={self.pids[i]}"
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
                "labels": c.labels,
            },
            "session": None if self.recorder is None else self.recorder.session,
            "agents": self.game.describe()["seats"],
            "names": self.names,
            "participants": {str(k): v for k, v in self.pids.items()},
            "clock": {
                "server_time": "Unix seconds, monotonic from the room's start",
                "started_unix": self._epoch[0],
            },
            "room": self.game.describe(),
            "trials": [
                {
                    "trial": s.get("trial"),
                    "graph": s.get("graph"),
                    "participants": s.get("participants"),
                }
                for s in self.summaries
            ],
            "connections": list(self.events),
            "connections_omitted": self.events_omitted,
            "input": {str(k): v.as_dict() for k, v in self.game.stats.items()},
            "provenance": provenance(),
            "cyberplayer": __version__,
        }

    def participant_report(self) -> list[dict[str, Any]]:
        """Per human seat: participant id, latency percentiles, dropped messages and frames."""
        out = []
        for i in self.game.humans:
            st = self.game.stats[i]
            out.append(
                {
                    "seat": i,
                    "name": self.names[i],
                    "participant": self.participant[i],
                    **self.clocks[i].describe(),
                    "dropped_messages": st.throttled + st.malformed + st.oversized,
                    "dropped_frames": st.dropped_frames,
                    "connects": st.connects,
                    "disconnects": st.disconnects,
                }
            )
        return out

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
            if delay > _TIMER_SLACK_S:
                # The event loop's timers wake up to a millisecond late (epoll's resolution):
                # aim that much early, so ticks land around the deadline, not after it.
                await asyncio.sleep(delay - _TIMER_SLACK_S)
            elif delay < -5 * DT:  # far behind (suspended machine): do not race to catch up
                t0 = loop.time() - tick * DT
            now = loop.time()
            self.intervals.append(now - last)
            last = now
            try:
                self.tick(now)
            except Exception:  # pragma: no cover - keep the room alive, log the cause
                logging.getLogger("cyberplayer.app.live").exception("tick failed")

    def can_start(self) -> str | None:
        """None when the next trial may start now, else why not."""
        if self.recording_error is not None:
            return f"recording stopped ({self.recording_error}): no more trials"
        if self.phase not in ("waiting", "ended") or self._summary_task is not None:
            return f"a trial can start only after the last one ended (now: {self.phase})"
        return None

    def commands(self) -> tuple[str, ...]:
        """The experimenter's commands (message types) this room takes."""
        return ("start",)

    def command(self, kind: str) -> str | None:
        """Run the experimenter's command ``kind``; None when done, else why not."""
        return self.request_start() if kind == "start" else f"unknown command {kind!r}"

    def protocol_state(self) -> dict[str, Any] | None:
        """Where the room is in its protocol (None: a room without one)."""
        return None

    def command_states(self) -> dict[str, bool]:
        """Which of the experimenter's commands apply now (the page enables those)."""
        return {"start": self.can_start() is None}

    def visible(self, seat: int) -> list[int]:
        """The seats whose dots ``seat``'s participant sees: its neighbours in the graph."""
        return list(self.game.neighbours[seat])

    def welcome_extra(self, seat: int) -> dict[str, Any]:
        """More of a participant's welcome message (a protocol's texts)."""
        return {}

    def consent(self, seat: int) -> None:
        """The participant of ``seat`` agreed to the consent text."""
        self._event("consent", seat)

    def request_start(self) -> str | None:
        """Begin the countdown of the next trial (from waiting or after a trial).

        Returns None when it began, else why not.
        """
        refused = self.can_start()
        if refused is not None:
            return refused
        if self.started_trials > 0:
            self.game.new_trial()
        self._countdown()
        return None

    def _countdown(self) -> None:
        self.started_trials += 1
        self.phase = "countdown"
        self.countdown_end = asyncio.get_running_loop().time() + self.config.countdown_s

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
                self.history, self.stand_in = [g.x.copy()], [g.stand_in()]
                self._record()
        elif self.phase == "running":
            g.step()
            self.history.append(g.x.copy())
            self.stand_in.append(g.stand_in())
            self._record()
            if g.k % round(1 / DT) == 0:
                self._live_sync()
            if g.done or self.recording_error is not None:
                self._end_trial()
        elif self.phase == "ended":
            g.hold()
        server_now = self.server_now()
        for seat, client in list(self.players.items()):
            clock = self.clocks[seat]
            if clock.ping_due(server_now):
                client.push(PING)
        self._broadcast(now)

    def _record(self) -> None:
        if self.recorder is not None:
            g = self.game
            sent, latency = [math.nan] * g.n, [math.nan] * g.n
            connected = g.connected.tolist()
            for i in g.humans:
                if connected[i]:
                    sent[i], latency[i] = self.clocks[i].last_sent, self.clocks[i].last_latency
            self.recorder.sample(
                g.trial,
                g.k,
                self.names,
                g.x,
                g.v,
                g.sample_sigma(),
                controller=g.controllers(),
                server_time=self.server_now(),
                client_time=sent,
                latency=latency,
                participant=[self.participant.get(i, "") for i in range(g.n)],
                **self.trial_labels(),
            )
            self._check_recorder()

    def trial_labels(self) -> dict[str, str]:
        """The ``block`` and ``condition`` of the running trial in the recording (a free
        room has neither; a study room names them)."""
        return {"block": "", "condition": ""}

    def _check_recorder(self) -> None:
        """After a failed write: tell the experimenters (once); the trial then ends."""
        if self.recorder is None or self.recorder.error is None or self.recording_error:
            return
        self.recording_error = self.recorder.error
        g = self.game
        where = f"trial {g.trial}, t = {g.k * DT:.2f} s"
        if self.phase != "running":
            where = "between trials"
        logging.getLogger("cyberplayer.app.live").error(
            "recording stopped at %s: %s", where, self.recording_error
        )
        msg = json.dumps(
            {
                "type": "error",
                "recording": False,
                "reason": f"recording stopped at {where}: {self.recording_error}; the "
                "samples before are kept in trajectories.csv",
            }
        )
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
            from cyberplayer.analysis.metrics import group_synchronization_from_positions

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
        stand_in = np.array(self.stand_in).T
        graph = g.graph.copy()
        trial = g.trial
        stopped = self.recording_error
        if self.recorder is not None:
            self.recorder.sync()

        async def finish() -> None:
            try:
                summary = await asyncio.to_thread(
                    trial_summary, x, graph, self.names, self.kinds, stand_in
                )
            except Exception as exc:  # pragma: no cover - metrics must not kill the room
                summary = {"error": str(exc), "players": []}
            self._finish_trial(summary, trial, stopped, graph, x)
            await self._after_trial()
            self._summary_task = None

        self._summary_task = asyncio.get_running_loop().create_task(finish())

    async def _after_trial(self) -> None:
        """More work on the closed trial's files before the next trial may start (none
        here; a study room deletes withdrawn participants' samples)."""

    def _finish_trial(
        self,
        summary: dict[str, Any],
        trial: int,
        stopped: str | None,
        graph: np.ndarray,
        x: np.ndarray,
    ) -> None:
        g = self.game
        summary["trial"] = trial
        if stopped is not None:
            summary.setdefault("notes", []).append(f"ended early, recording stopped: {stopped}")
        summary["graph"] = graph.astype(int).tolist()
        summary["input"] = {str(k): v.as_dict() for k, v in g.stats.items()}
        summary["participants"] = {str(k): self.participant[k] for k in g.humans}
        for p in summary.get("players", []):
            if p["kind"] == "human":
                p["participant"] = self.participant[p["seat"]]
        self.summaries.append(summary)
        if self.recorder is not None:
            self.recorder.write_summary(
                {
                    "trials": self.summaries,
                    "names": self.names,
                    "participants": self.participant_report(),
                }
            )
            self.recorder.write_meta(self.meta())
            self._check_recorder()
        for seat, client in list(self.players.items()):
            if x.size:
                mine = feedback(summary, x, seat, graph)
            else:
                mine = {"trial": trial, "group_synchronization": None, "you": None, "lines": []}
            client.push(json.dumps({"type": "end", "summary": mine}))
        full = json.dumps({"type": "end", "summary": summary})
        for c in list(self.experimenters):
            c.push(full)

    def _t(self, now: float) -> float:
        if self.phase == "countdown":
            return -max(0.0, self.countdown_end - now)
        return self.game.k * DT

    def _broadcast(self, now: float) -> None:
        g = self.game
        t = round(self._t(now), 3)
        xs = [round(v, 5) for v in g.x.tolist()]
        head = {"t": t, "ts": round(self.server_now(), 4), "phase": self.phase, "trial": g.trial}
        if self.players:
            # One encoding per tick: the head and each player's entries, joined per client
            # into the text json.dumps gives the whole frame (the same bytes).
            start = json.dumps(head)[:-1] + ', "players": ['
            own, other = self._frame_entries(xs)
            for seat, client in list(self.players.items()):
                entries = [own[seat], *(other[i] for i in self.visible(seat))]
                client.push(start + ", ".join(entries) + "]}")
        if self.experimenters:
            refused = self.can_start()
            msg = {
                **head,
                "type": "state",
                "duration": g.n_samples * DT,
                "can_start": refused is None,
                "commands": self.command_states(),
                "protocol": self.protocol_state(),
                "players": [
                    {
                        "seat": i,
                        "kind": self.kinds[i],
                        "name": self.names[i],
                        "x": xs[i],
                        "controller": g.controller(i),
                        "participant": self.participant.get(i),
                        "latency_ms": self._latency_ms(i),
                    }
                    for i in range(g.n)
                ],
            }
            text = json.dumps(msg)
            for c in list(self.experimenters):
                c.push(text)

    def _frame_entries(self, xs: list[float]) -> tuple[list[str], list[str]]:
        """Every seat's entry in a participant's frame as JSON text: as the participant's
        own dot, and as another's (blinded: alias and position; with labels: name, kind,
        seat and position)."""
        js = [repr(x) if math.isfinite(x) else json.dumps(x) for x in xs]  # json's floats
        if self.config.labels:
            names = [json.dumps(n) for n in self.names]
            kinds = [json.dumps(k) for k in self.kinds]
            own = [
                f'{{"seat": {i}, "x": {x}, "name": {names[i]}, "kind": {kinds[i]}}}'
                for i, x in enumerate(js)
            ]
            other = [
                f'{{"name": {names[i]}, "kind": {kinds[i]}, "seat": {i}, "x": {x}}}'
                for i, x in enumerate(js)
            ]
            return own, other
        aliases = self.aliases
        own = [f'{{"seat": {i}, "x": {x}}}' for i, x in enumerate(js)]
        other = [f'{{"id": {aliases[i]}, "x": {x}}}' for i, x in enumerate(js)]
        return own, other

    def _latency_ms(self, seat: int) -> float | None:
        clock = self.clocks.get(seat)
        if clock is None or not math.isfinite(clock.last_latency) or seat not in self.players:
            return None
        return round(clock.last_latency * 1e3, 1)

    # ---------------------------------------------------------- connections

    def attach(self, seat: int, client: Client, pid: str | None = None) -> None:
        """``client`` plays ``seat`` from now on (``pid``: its participant id, if given)."""
        old = self.players.get(seat)
        if old is not None:
            old.push(None)
            asyncio.get_running_loop().create_task(close_ws(old.ws, CLOSE_REPLACED, "replaced"))
        self.players[seat] = client
        if pid is not None:
            self.participant[seat] = pid
        self.clocks[seat].new_connection()
        self.game.set_connected(seat, True)
        self.game.stats[seat].connects += 1
        self._event("connect", seat)

    def _event(self, event: str, seat: int) -> None:
        self.events.append(
            {
                "event": event,
                "seat": seat,
                "participant": self.participant[seat],
                "server_time": round(self.server_now(), 4),
            }
        )
        if len(self.events) > EVENTS_FIRST + EVENTS_LAST:
            del self.events[EVENTS_FIRST]
            self.events_omitted += 1

    def detach(self, seat: int, client: Client) -> None:
        if self.players.get(seat) is client:
            del self.players[seat]
            self.game.set_connected(seat, False)
            self.game.stats[seat].disconnects += 1
            self._event("disconnect", seat)

    def stats(self, since: int = 0) -> dict[str, Any]:
        """Tick timing (of the ticks after the first ``since``: ``ticks`` counts them all),
        CP decisions of the trial, input counters, connections and participants."""
        iv = np.array(self.intervals)[1:]
        out: dict[str, Any] = {"ticks": int(iv.size), "phase": self.phase, "room": self.id}
        iv = iv[max(0, since) :]
        if iv.size:
            out.update(
                tick_p50_ms=float(np.percentile(iv, 50) * 1e3),
                tick_p99_ms=float(np.percentile(iv, 99) * 1e3),
                tick_max_ms=float(iv.max() * 1e3),
            )
        dec = np.array(self.game.decision_s)
        if dec.size:
            out["cp_decision_p50_ms"] = float(np.percentile(dec, 50) * 1e3)
            out["cp_decision_p99_ms"] = float(np.percentile(dec, 99) * 1e3)
        out["input"] = {str(k): v.as_dict() for k, v in self.game.stats.items()}
        out["connected"] = [int(i) for i in self.players]
        out["participants"] = self.participant_report()
        return out


def check_query(query: Mapping[str, str]) -> str | None:
    """The participant id of a join link's query (``pid``), None without one.

    Raises
    ------
    CyberplayerError
        For an id that is not 1-64 letters, digits, ``-``, ``_``, ``.``.
    """
    from cyberplayer.app.live.game import check_participant_id

    pid = query.get("pid")
    return None if pid is None else check_participant_id(pid)
