"""The live server under attack: idle sockets and an accept-storm while people play.

The server runs in a subprocess limited to 1,024 open files (``ulimit -n 1024``), with
recording on; 4 human clients in this process send their position at 60 Hz and read every
tick, an experimenter page is connected. An attacker subprocess on another loopback
address (127.0.0.2) then

1. ``idle``: opens 1,100 TCP connections and sends nothing on them for 6 s; meanwhile a new
   participant joins the free fifth seat;
2. ``storm``: makes 2,000 WebSocket upgrades with a wrong token, each reset (RST) right
   after its request, as fast as it can; a new participant joins again after it.

Reported, per phase (``baseline`` measured in the same run before any attack): the
server's tick-interval p99 and max, the players' frame gaps p99/max, the share of frames
delivered (of one per 0.03 s tick), whether (1/0) and how fast the new participant got its
welcome, and the bytes and lines the server logged.

    .venv/bin/python benchmarks/run.py bench_live_attack
"""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

PLAYERS = 4
IDLE = 1100
STORM = 2000
ATTACKER_IP = "127.0.0.2"
DT = 0.03
_NEXT = {"baseline": "idle", "idle": "storm", "storm": "end"}

_SERVER = r"""
import json, resource, sys, threading
from pathlib import Path
resource.setrlimit(resource.RLIMIT_NOFILE, (1024, 1024))
from cyberplayer.app.live.game import LiveConfig
from cyberplayer.app.live.server import ServerThread, create_app
out, n = Path(sys.argv[1]), int(sys.argv[2])
config = LiveConfig(humans=n + 1, cp=0, vt=1, topology="complete", duration_s=600,
                    countdown_s=0.3, record=out / "rec", auto_start=False)
srv = ServerThread(create_app(config))
marks = {}
with srv:
    room = srv.app.state.room
    (out / "info.tmp").write_text(json.dumps({"port": srv.port, "room": room.id,
        "tokens": room.tokens, "experimenter": room.experimenter_token}))
    (out / "info.tmp").rename(out / "info.json")
    for line in sys.stdin:  # "mark NAME" lines until the benchmark closes stdin
        marks[line.split()[1]] = len(room.intervals)
    iv = list(room.intervals)
(out / "ticks.json").write_text(json.dumps({"intervals": iv, "marks": marks}))
"""

_ATTACKER = r"""
import socket, struct, sys, time
mode, port, room, n, ip = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5]
linger = struct.pack("ii", 1, 0)
req = (f"GET /ws/{room}?seat=0&token=wrong HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
       "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n"
       "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n").encode()
socks = []
t0 = time.perf_counter()
for _ in range(n):
    s = socket.socket()
    s.bind((ip, 0))
    try:
        s.connect((("127.0.0.1"), port))
    except OSError:
        s.close()
        continue
    if mode == "storm":
        try:
            s.sendall(req)
        except OSError:
            pass
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, linger)
        s.close()
    else:
        socks.append(s)
print(f"{mode}: {n} connections in {time.perf_counter() - t0:.3f} s", file=sys.stderr)
if mode == "idle":
    time.sleep(float(sys.argv[6]))
    for s in socks:
        s.close()
"""


def _p(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))] if v else math.nan


class _Players:
    """The playing clients: frame gaps per phase (``phase`` is switched by the benchmark)."""

    def __init__(self, info: dict[str, Any]) -> None:
        self.base = f"ws://127.0.0.1:{info['port']}/ws/{info['room']}"
        self.info = info
        self.phase = "warmup"
        self.started: dict[str, float] = {}
        self.gaps: dict[str, list[float]] = {}
        self.frames: dict[str, int] = {}
        self.stop = asyncio.Event()

    async def player(self, seat: str, token: str, running: asyncio.Event) -> None:
        from websockets.asyncio.client import connect

        async with connect(f"{self.base}?seat={seat}&token={token}") as ws:

            async def sender() -> None:
                t0 = time.perf_counter()
                while True:
                    t = time.perf_counter() - t0
                    await ws.send(json.dumps({"x": 0.3 * math.sin(2.5 * t + int(seat))}))
                    await asyncio.sleep(1 / 60)

            task = asyncio.create_task(sender())
            last = None
            try:
                while not self.stop.is_set():
                    try:
                        raw = await asyncio.wait_for(ws.recv(), 0.5)
                    except TimeoutError:
                        continue
                    m = json.loads(raw)
                    if m.get("phase") != "running":
                        continue
                    running.set()
                    now = time.perf_counter()
                    self.frames[self.phase] = self.frames.get(self.phase, 0) + 1
                    if last is not None and last[1] == self.phase:
                        self.gaps.setdefault(self.phase, []).append(now - last[0])
                    last = (now, self.phase)
            finally:
                task.cancel()

    async def join(self, seat: str) -> float:
        """Seconds until a new participant on ``seat`` gets its welcome (NaN: not in 5 s)."""
        from websockets.asyncio.client import connect

        t0 = time.perf_counter()
        try:
            async with asyncio.timeout(5):
                async with connect(
                    f"{self.base}?seat={seat}&token={self.info['tokens'][seat]}", open_timeout=5
                ) as ws:
                    while json.loads(await ws.recv()).get("type") != "welcome":
                        pass
                    return time.perf_counter() - t0
        except (TimeoutError, OSError, Exception):
            return math.nan


async def _scenario(info: dict[str, Any], proc: subprocess.Popen[bytes]) -> dict[str, float]:
    from websockets.asyncio.client import connect

    players = _Players(info)
    seats = sorted(info["tokens"], key=int)
    running = asyncio.Event()
    out: dict[str, float] = {}

    def mark(name: str) -> None:
        assert proc.stdin is not None
        proc.stdin.write(f"mark {name}\n".encode())
        proc.stdin.flush()
        players.phase = name
        players.started[name] = time.perf_counter()

    async def attack(mode: str, n: int, *extra: str) -> None:
        attacker = await asyncio.create_subprocess_exec(
            sys.executable,
            "-c",
            _ATTACKER,
            mode,
            str(info["port"]),
            info["room"],
            str(n),
            ATTACKER_IP,
            *extra,
        )
        await asyncio.wait_for(attacker.wait(), 60)

    async with connect(f"{players.base}/experimenter?token={info['experimenter']}") as exp:
        tasks = [
            asyncio.create_task(players.player(s, info["tokens"][s], running))
            for s in seats[:PLAYERS]
        ]
        await exp.send(json.dumps({"type": "start"}))
        await asyncio.wait_for(running.wait(), 20)
        await asyncio.sleep(1.0)
        mark("baseline")
        await asyncio.sleep(4.0)
        mark("idle")
        idle = asyncio.create_task(attack("idle", IDLE, "6"))
        await asyncio.sleep(3.0)
        out["attack_idle_join_s"] = await players.join(seats[PLAYERS])
        await idle
        mark("storm")
        await attack("storm", STORM)
        await asyncio.sleep(0.5)
        out["attack_storm_join_s"] = await players.join(seats[PLAYERS])
        await asyncio.sleep(2.5)
        mark("end")
        players.stop.set()
        await asyncio.gather(*tasks)
    for phase in ("baseline", "idle", "storm"):
        gaps = players.gaps.get(phase, [])
        out[f"attack_{phase}_client_gap_p99_ms"] = _p(gaps, 0.99) * 1e3
        out[f"attack_{phase}_client_gap_max_ms"] = max(gaps, default=math.nan) * 1e3
        ticks = (players.started[_NEXT[phase]] - players.started[phase]) / DT
        out[f"attack_{phase}_frames_delivered"] = players.frames.get(phase, 0) / PLAYERS / ticks
    return out


def _server_ticks(out: Path) -> dict[str, float]:
    data = json.loads((out / "ticks.json").read_text())
    iv, m = data["intervals"], data["marks"]
    res: dict[str, float] = {}
    for phase, nxt in _NEXT.items():
        part = iv[m[phase] : m[nxt]]
        res[f"attack_{phase}_tick_p99_ms"] = _p(part, 0.99) * 1e3
        res[f"attack_{phase}_tick_max_ms"] = max(part, default=math.nan) * 1e3
    return res


def run(quick: bool = False) -> dict[str, float]:
    del quick  # one size: about 25 s
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        with (out / "server.log").open("wb") as log:
            proc = subprocess.Popen(
                [sys.executable, "-c", _SERVER, str(out), str(PLAYERS)],
                stdin=subprocess.PIPE,
                stderr=log,
            )
        try:
            deadline = time.monotonic() + 60
            while not (out / "info.json").is_file():
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("live server did not start")
                time.sleep(0.05)
            info = json.loads((out / "info.json").read_text())
            res = asyncio.run(_scenario(info, proc))
        finally:
            if proc.stdin:
                proc.stdin.close()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        res.update(_server_ticks(out))
        text = (out / "server.log").read_bytes()
    res["attack_server_log_bytes"] = float(len(text))
    res["attack_server_log_lines"] = float(text.count(b"\n"))
    res["attack_idle_join_ok"] = float(math.isfinite(res["attack_idle_join_s"]))
    res["attack_storm_join_ok"] = float(math.isfinite(res["attack_storm_join_s"]))
    base = res["attack_baseline_tick_p99_ms"]
    res["attack_idle_tick_p99_over_baseline_ms"] = res["attack_idle_tick_p99_ms"] - base
    res["attack_storm_tick_p99_over_baseline_ms"] = res["attack_storm_tick_p99_ms"] - base
    return dict(sorted(res.items()))


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
