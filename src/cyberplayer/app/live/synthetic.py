"""Synthetic participants: hidden virtual trainers that play human seats over the WebSocket.

A :class:`SyntheticParticipant` is a client of ``cyberplayer serve`` that behaves like the
participant page (:file:`static/play.html`): it opens the seat's join link as a
WebSocket, answers the clock's pings, agrees to the consent text after a reading time,
and during a trial sends its position at its own rate. What it sends comes from a
*hidden* virtual trainer (its parameters and signature are the client's; the server is
never told them): at every game step the VT solves its optimal-control problem (paper
Eq. 4) against the mean of the dots the page shows it, as they were ``delay_s`` ago (a
perceptual delay), and moves. Where a condition shows no other dot (visibility
``"none"``) the VT follows its own signature only (its position weight set to zero).

:func:`run_experimenter` plays the experimenter's side of a protocol room: ``next``
whenever the room allows it, ``end`` once every planned trial is played.

Both are coroutines; :mod:`cyberplayer.app.live.pilot` runs a whole study with them.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cyberplayer.core.constants import DT, X_MAX, X_MIN
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.presets import VirtualTrainerSpec

#: What a hidden VT's neighbour buffer keeps (s): longer than any delay it may have.
_BUFFER_S = 5.0
#: Longest perceptual delay, send interval and jitter a synthetic participant may have (s).
MAX_DELAY_S = 2.0


@dataclass(frozen=True)
class SyntheticParticipant:
    """One synthetic participant: a hidden VT and how its client behaves.

    Attributes
    ----------
    vt : VirtualTrainerSpec
        The hidden virtual trainer (parameters and motor signature).
    delay_s : float
        Perceptual delay: the VT reacts to the others' dots as they were this long ago.
    send_hz : float
        Positions sent per second (the participant page sends at the display's rate).
    jitter_s : float
        Standard deviation of the send interval's random part, s.
    consent_s : float
        Time taken to read and agree to the consent text, s.
    seed : int
        Seed of the client's generator (signature draws and send jitter).
    """

    vt: VirtualTrainerSpec
    delay_s: float = 0.15
    send_hz: float = 60.0
    jitter_s: float = 0.002
    consent_s: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        checks = {
            "delay_s": 0 <= self.delay_s <= MAX_DELAY_S,
            "send_hz": 1 <= self.send_hz <= 240,
            "jitter_s": 0 <= self.jitter_s <= MAX_DELAY_S,
            "consent_s": 0 <= self.consent_s <= 600,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and ok):
                raise CyberplayerError(f"synthetic participant: {name} out of range: {value!r}")

    def describe(self) -> dict[str, Any]:
        """JSON-ready: the hidden VT and the client's timing."""
        return {
            "vt": self.vt.describe(),
            "delay_s": self.delay_s,
            "send_hz": self.send_hz,
            "jitter_s": self.jitter_s,
            "consent_s": self.consent_s,
            "seed": self.seed,
        }


@dataclass
class TrialLog:
    """What a synthetic participant did in one trial (its hidden VT's own motion)."""

    trial: int
    samples: list[int] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    seen: list[int] = field(default_factory=list)  # dots shown besides its own


@dataclass
class ParticipantLog:
    """A synthetic participant's session: welcome, trials and message counts."""

    welcome: dict[str, Any] | None = None
    welcomed_unix: float = math.nan  # when the welcome came (this machine's clock)
    consented: bool = False
    finished: bool = False
    sent: int = 0
    pongs: int = 0
    trials: dict[int, TrialLog] = field(default_factory=dict)
    ends: list[dict[str, Any]] = field(default_factory=list)


class HiddenVT:
    """The participant's virtual trainer, stepped once per game step of the server."""

    def __init__(self, spec: SyntheticParticipant, rng: np.random.Generator) -> None:
        self.spec, self.rng = spec, rng
        self.alone = replace(spec.vt.params, theta_p=0.0, theta_v=0.0)
        self.x, self.v, self.k = 0.0, 0.0, -1
        self.v_sigma = np.zeros(0)
        # (client time, server trial time, mean position of the others or None)
        self.seen: deque[tuple[float, float, float | None]] = deque()

    def start(self, x0: float, duration_s: float) -> None:
        """A new trial from position ``x0`` at rest, with a fresh draw of the signature."""
        self.x, self.v, self.k = float(x0), 0.0, 0
        _, self.v_sigma = self.spec.vt.signature.generate(duration_s + 1.0, self.rng)
        self.seen.clear()

    def observe(self, now: float, t: float, others: list[float]) -> None:
        """The dots a frame shows (``now``: this client's clock, ``t``: the trial's time)."""
        self.seen.append((now, t, float(np.mean(others)) if others else None))
        while self.seen and self.seen[0][0] < now - _BUFFER_S:
            self.seen.popleft()

    def _perceived(self, now: float) -> tuple[float | None, float]:
        """The others' mean position and velocity as seen ``delay_s`` ago."""
        cut = now - self.spec.delay_s
        frames = [f for f in self.seen if f[0] <= cut] or list(self.seen)[:1]
        if not frames or frames[-1][2] is None:
            return None, 0.0
        _, t1, m1 = frames[-1]
        earlier = [f for f in frames[:-1] if f[1] < t1 and f[2] is not None]
        if not earlier or m1 is None:
            return m1, 0.0
        _, t0, m0 = earlier[-1]
        assert m0 is not None
        return m1, (m1 - m0) / (t1 - t0)

    def advance(self, k: int, now: float) -> None:
        """Step the VT up to game step ``k`` (the server may have skipped frames)."""
        from cyberplayer.game.optimal_control import optimal_control_step

        while self.k < k:
            mean_x, mean_v = self._perceived(now)
            sigma = float(self.v_sigma[min(self.k, self.v_sigma.size - 1)])
            params = self.spec.vt.params if mean_x is not None else self.alone
            ref_x = mean_x if mean_x is not None else self.x
            xs, vs = optimal_control_step(
                self.x, self.v, ref_x + DT * mean_v, mean_v, sigma, params, on_failure="nan"
            )
            x1, v1 = float(xs), float(vs)
            if not (math.isfinite(x1) and math.isfinite(v1)):
                x1, v1 = self.x, 0.0  # as a VT seat that cannot solve: it holds
            self.x, self.v = min(X_MAX, max(X_MIN, x1)), v1
            self.k += 1


def _ws_url(url: str) -> str:
    """The WebSocket address of a seat's join link (``http://.../play/ROOM?...``)."""
    return url.replace("https://", "wss://").replace("http://", "ws://").replace("/play/", "/ws/")


async def play_participant(
    url: str, spec: SyntheticParticipant, *, timeout_s: float = 3600.0
) -> ParticipantLog:
    """Play the seat of join link ``url`` as ``spec`` until the protocol finishes.

    Returns the session's log; the connection closing (the server stopping) ends it too.
    """
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    rng = np.random.default_rng(spec.seed)
    vt = HiddenVT(spec, rng)
    log = ParticipantLog()
    state: dict[str, Any] = {"running": False, "trial": None}
    t0 = time.perf_counter()

    def clock() -> float:
        return time.perf_counter() - t0

    async with connect(_ws_url(url)) as ws:

        async def agree() -> None:
            await asyncio.sleep(spec.consent_s)
            await ws.send(json.dumps({"type": "consent"}))
            log.consented = True

        async def sender() -> None:
            period = 1.0 / spec.send_hz
            while True:
                gap = period + spec.jitter_s * float(rng.standard_normal())
                await asyncio.sleep(min(MAX_DELAY_S, max(0.001, gap)))
                if state["running"]:
                    await ws.send(json.dumps({"x": round(vt.x, 6), "t": clock()}))
                    log.sent += 1

        tasks = [asyncio.create_task(sender())]
        try:
            async with asyncio.timeout(timeout_s):
                async for raw in ws:
                    m = json.loads(raw)
                    kind = m.get("type")
                    if kind == "ping":
                        await ws.send(json.dumps({"type": "pong", "s": m["s"], "c": clock()}))
                        log.pongs += 1
                    elif kind == "welcome":
                        log.welcome, log.welcomed_unix = m, time.time()
                        asked = m.get("consent") and m.get("stage") == "consent"
                        if asked and not m.get("consented") and not log.consented:
                            tasks.append(asyncio.create_task(agree()))
                    elif kind == "end":
                        log.ends.append(m)
                        state["running"] = False
                    elif kind == "finished":
                        log.finished = True
                        return log
                    elif "phase" in m:
                        _frame(m, vt, log, state, clock())
        except ConnectionClosed:
            return log
        finally:
            for task in tasks:
                task.cancel()
    return log


def _frame(
    m: dict[str, Any], vt: HiddenVT, log: ParticipantLog, state: dict[str, Any], now: float
) -> None:
    """One game frame: start a trial's VT, step it, note what it saw."""
    players = m.get("players") or []
    if not players:
        return
    own, others = players[0], [float(p["x"]) for p in players[1:]]
    trial = int(m["trial"])
    if m["phase"] != "running":
        state["running"] = False
        if m["phase"] == "countdown":
            vt.x, vt.v = float(own["x"]), 0.0
        return
    if state["trial"] != trial or not state["running"]:
        if state["trial"] != trial:
            duration = float((log.welcome or {}).get("duration", 60.0))
            vt.start(float(own["x"]), max(duration, float(m["t"]) + 1.0))
            log.trials[trial] = TrialLog(trial)
        state["trial"], state["running"] = trial, True
    vt.observe(now, float(m["t"]), others)
    k = round(float(m["t"]) / DT)
    vt.advance(k, now)
    tl = log.trials[trial]
    tl.samples.append(k)
    tl.x.append(vt.x)
    tl.v.append(vt.v)
    tl.seen.append(len(others))


async def play_reconnecting(
    url: str, spec: SyntheticParticipant, *, retry_s: float = 0.3, timeout_s: float = 3600.0
) -> list[ParticipantLog]:
    """:func:`play_participant` again whenever its connection is lost or refused before
    the protocol finished, ``retry_s`` later (as the participant page reconnects); the
    logs of every connection, in order."""
    from websockets.exceptions import InvalidHandshake

    logs: list[ParticipantLog] = []
    async with asyncio.timeout(timeout_s):
        while not (logs and logs[-1].finished):
            try:
                logs.append(await play_participant(url, spec, timeout_s=timeout_s))
            except (OSError, InvalidHandshake):
                pass  # the server (or the room's worker) is not up: try again
            if not logs or not logs[-1].finished:
                await asyncio.sleep(retry_s)
    return logs


async def run_experimenter(
    url: str, *, timeout_s: float = 3600.0, retry_s: float | None = None
) -> list[dict[str, Any]]:
    """Drive a protocol room from its experimenter WebSocket ``url`` to its end.

    Sends ``next`` whenever the room allows it (every seat connected and agreed, no trial
    or break under way) and ``end`` once every planned trial is played; returns the
    replies to those commands. Refused commands are not errors: the room says why. With
    ``retry_s``, a lost or refused connection is opened again that much later, until the
    protocol finished.
    """
    from websockets.exceptions import ConnectionClosed, InvalidHandshake

    replies: list[dict[str, Any]] = []
    async with asyncio.timeout(timeout_s):
        while True:
            try:
                if await _experiment(url, replies) or retry_s is None:
                    return replies
            except (OSError, InvalidHandshake, ConnectionClosed):
                if retry_s is None:
                    raise
            await asyncio.sleep(retry_s)


async def _experiment(url: str, replies: list[dict[str, Any]]) -> bool:
    """One connection of :func:`run_experimenter`; True once the protocol finished."""
    from websockets.asyncio.client import connect

    async with connect(url) as ws:
        pending: str | None = None
        async for raw in ws:
            m = json.loads(raw)
            if m.get("type") in ("next", "end"):
                replies.append(m)
                pending = None
                continue
            if m.get("type") != "state" or pending is not None:
                continue
            proto, commands = m.get("protocol") or {}, m.get("commands") or {}
            if proto.get("stage") == "finished":
                return True
            if commands.get("next"):
                pending = "next"
            elif proto.get("next") is None and proto.get("current") is None and commands.get("end"):
                pending = "end"
            if pending is not None:
                await ws.send(json.dumps({"type": pending}))
    return False


@dataclass
class StudyLog:
    """A synthetic participant's way through an online study (:mod:`.online`)."""

    stages: list[str] = field(default_factory=list)  # as the study page showed them
    final: dict[str, Any] = field(default_factory=dict)  # the last view: outcome, code
    play: ParticipantLog | None = None


def _http(url: str, body: dict[str, Any] | None = None) -> tuple[str, dict[str, Any]]:
    """GET (or POST ``body`` as JSON) ``url``: the final URL after redirects, the JSON."""
    import urllib.request

    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        text = r.read().decode()
        final = r.geturl()
    try:
        return final, json.loads(text)
    except ValueError:
        return final, {}


async def join_study(
    base: str,
    params: dict[str, str],
    spec: SyntheticParticipant,
    *,
    answers: dict[str, Any] | None = None,
    decline: bool = False,
    withdraw_after_s: float | None = None,
    leave_after_s: float | None = None,
    timeout_s: float = 3600.0,
) -> StudyLog:
    """Take part in the online study served at ``base`` as a person would on its pages.

    Opens the study link with the URL ``params``, agrees to the consent text after
    ``spec.consent_s`` (or declines), answers the forms with ``answers`` (question name ->
    answer, the same for the pre- and the post-study form), waits in the lobby, plays the
    room's seat as ``spec`` (:func:`play_participant`) and returns the pages' stages and
    the final view (outcome, code). ``withdraw_after_s`` into the game it presses
    *withdraw*; ``leave_after_s`` into it, it closes the connection and never comes back
    (the lobby drops it).
    """
    from urllib.parse import urlencode

    log = StudyLog()
    answers = answers or {}
    final, _ = await asyncio.to_thread(_http, f"{base}/join?{urlencode(params)}")
    api = f"{base}/api/p/{final.rstrip('/').rsplit('/', 1)[-1]}"
    async with asyncio.timeout(timeout_s):
        while True:
            _, view = await asyncio.to_thread(_http, api)
            stage = view["stage"]
            if not log.stages or log.stages[-1] != stage:
                log.stages.append(stage)
            if stage == "consent":
                await asyncio.sleep(spec.consent_s)
                await asyncio.to_thread(_http, f"{api}/{'decline' if decline else 'consent'}", {})
            elif stage in ("pre", "post"):
                mine = {q["name"]: answers.get(q["name"]) for q in view["questions"]}
                await asyncio.to_thread(_http, f"{api}/{stage}", {"answers": mine})
            elif stage == "playing":
                url = base + view["play_url"]
                if leave_after_s is not None:
                    with contextlib.suppress(TimeoutError):
                        await play_participant(url, spec, timeout_s=leave_after_s)
                elif withdraw_after_s is None:
                    log.play = await play_participant(url, spec, timeout_s=timeout_s)
                else:
                    task = asyncio.create_task(play_participant(url, spec, timeout_s=timeout_s))
                    await asyncio.sleep(withdraw_after_s)
                    await asyncio.to_thread(_http, f"{api}/withdraw", {})
                    log.play = await task  # the server closes the seat's connection
                await _until_left(api, stage)
            elif stage == "done":
                log.final = view
                return log
            else:
                await asyncio.sleep(0.2)


async def _until_left(api: str, stage: str) -> None:
    """Wait until the study page's stage is no longer ``stage`` (the lobby moved it on)."""
    while (await asyncio.to_thread(_http, api))[1]["stage"] == stage:
        await asyncio.sleep(0.1)
