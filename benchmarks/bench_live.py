"""Live server tick timing under load: 20 WebSocket clients in one room.

The server runs in a subprocess (``cyberplayer.app.live.server`` on uvicorn, recording on, an
experimenter page connected); 20 human clients in this process each send their position at
60 Hz and read every tick. Reported: the server's tick-interval p50/p99/max (target: p99
within 5 ms of 30 ms) and the interval between ticks as the clients received them.

    .venv/bin/python -c "from benchmarks.bench_live import run; print(run(quick=True))"
"""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

CLIENTS = 20

_SERVER = r"""
import json, sys
from pathlib import Path
from cyberplayer.app.live.game import LiveConfig
from cyberplayer.app.live.server import ServerThread, create_app
out, duration, n = Path(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
config = LiveConfig(humans=n, cp=0, vt=2, topology="complete", duration_s=duration,
                    countdown_s=0.5, record=out / "rec")
srv = ServerThread(create_app(config))
with srv:
    room = srv.app.state.room
    (out / "info.tmp").write_text(json.dumps({"port": srv.port, "room": room.id,
        "tokens": room.tokens, "experimenter": room.experimenter_token}))
    (out / "info.tmp").rename(out / "info.json")
    sys.stdin.read()  # run until the benchmark closes stdin
"""


def _percentiles(values: list[float]) -> tuple[float, float, float]:
    v = sorted(values)
    if not v:
        return math.nan, math.nan, math.nan
    return v[len(v) // 2], v[min(len(v) - 1, int(0.99 * len(v)))], v[-1]


async def _clients(info: dict[str, Any], timeout: float) -> dict[str, Any]:
    from websockets.asyncio.client import connect

    base = f"ws://127.0.0.1:{info['port']}/ws/{info['room']}"
    gaps: list[float] = []
    ends = 0

    async def player(seat: str, token: str) -> None:
        nonlocal ends
        async with connect(f"{base}?seat={seat}&token={token}") as ws:

            async def sender() -> None:
                t0 = time.perf_counter()
                while True:
                    t = time.perf_counter() - t0
                    await ws.send(
                        json.dumps({"x": 0.3 * math.sin(2 * math.pi * 0.4 * t + int(seat))})
                    )
                    await asyncio.sleep(1 / 60)

            task = asyncio.create_task(sender())
            last = None
            try:
                async for raw in ws:
                    m = json.loads(raw)
                    if m.get("type") == "end":
                        ends += 1
                        return
                    if m.get("phase") == "running":
                        now = time.perf_counter()
                        if last is not None:
                            gaps.append(now - last)
                        last = now
            finally:
                task.cancel()

    async def experimenter() -> None:
        async with connect(f"{base}/experimenter?token={info['experimenter']}") as ws:
            async for raw in ws:
                if json.loads(raw).get("type") == "end":
                    return

    async with asyncio.timeout(timeout):
        await asyncio.gather(experimenter(), *(player(s, t) for s, t in info["tokens"].items()))
    return {"gaps": gaps, "ends": ends}


def run(quick: bool = False) -> dict[str, float]:
    duration = 10.0 if quick else 60.0
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        proc = subprocess.Popen(
            [sys.executable, "-c", _SERVER, str(out), str(duration), str(CLIENTS)],
            stdin=subprocess.PIPE,
        )
        try:
            deadline = time.monotonic() + 60
            while not (out / "info.json").is_file():
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("live server did not start")
                time.sleep(0.05)
            info = json.loads((out / "info.json").read_text())
            res = asyncio.run(_clients(info, duration + 60))
            url = (
                f"http://127.0.0.1:{info['port']}/api/{info['room']}/stats"
                f"?token={info['experimenter']}"
            )
            with urllib.request.urlopen(url, timeout=10) as r:
                stats = json.load(r)
        finally:
            if proc.stdin:
                proc.stdin.close()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
    c50, c99, cmax = _percentiles(res["gaps"])
    return {
        "live_clients": float(CLIENTS),
        "live_duration_s": duration,
        "live_tick_p50_ms": stats["tick_p50_ms"],
        "live_tick_p99_ms": stats["tick_p99_ms"],
        "live_tick_max_ms": stats["tick_max_ms"],
        "live_client_gap_p50_ms": c50 * 1e3,
        "live_client_gap_p99_ms": c99 * 1e3,
        "live_client_gap_max_ms": cmax * 1e3,
        "live_clients_finished": float(res["ends"]),
    }


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
