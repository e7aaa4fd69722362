"""Many rooms on one live server: 5 rooms x 4 people at 60 Hz, each with a CP and a VT.

The server runs in a subprocess (5 rooms of :func:`cyberplayer.app.live.server.create_app`,
ring graphs of 6 players, the shipped closed-loop CP, recording on); 20 human clients in
this process each send their position (with its send time) at 60 Hz, answer the pings and
read every tick. In the second half one client of room ``r0`` floods: it sends 1,000
messages/s, is closed by the server (over 400/s) and reconnects at once, again and again.

Reported, per room: the tick interval p99 in the calm half and in the flooded half, the CP
decision (policy evaluation) per tick p99; and the largest change of another room's tick
p99 under the flood (targets: tick p99 <= 35 ms, CP decision p99 <= 1 ms, change < 2 ms).

    .venv/bin/python benchmarks/run.py bench_live_rooms            # 60 s
    .venv/bin/python benchmarks/bench_live_rooms.py --duration 20
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOMS = 5
HUMANS = 4

_SERVER = r"""
import json, sys
from pathlib import Path
import cyberplayer
from cyberplayer.app.live.game import LiveConfig
from cyberplayer.app.live.room import Room
from cyberplayer.app.live.server import ServerThread, create_app
out, duration = Path(sys.argv[1]), float(sys.argv[2])
rooms, humans = int(sys.argv[3]), int(sys.argv[4])
policy = cyberplayer.load_policy(cyberplayer.pretrained_policy_path("closed_loop"))
made = [Room(LiveConfig(humans=humans, cp=1, vt=1, topology="ring", duration_s=duration + 30,
                        countdown_s=0.3, record=out / "rec" / f"r{i}", room=f"r{i}", seed=i,
                        auto_start=False), policy) for i in range(rooms)]
srv = ServerThread(create_app(made))
marks = {}
with srv:
    (out / "info.tmp").write_text(json.dumps({"port": srv.port, "rooms": {
        r.id: {"tokens": r.tokens, "experimenter": r.experimenter_token} for r in made}}))
    (out / "info.tmp").rename(out / "info.json")
    for line in sys.stdin:  # "mark NAME" lines until the benchmark closes stdin
        marks[line.split()[1]] = {r.id: len(r.intervals) for r in made}
        if line.split()[1] == "end":
            dec = {r.id: list(r.game.decision_s) for r in made}
    res = {r.id: list(r.intervals) for r in made}
(out / "ticks.json").write_text(json.dumps({"intervals": res, "marks": marks, "decisions": dec}))
"""


def _p(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))] if v else math.nan


async def _player(url: str, stop: asyncio.Event, flood: asyncio.Event | None = None) -> None:
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    while not stop.is_set():
        try:
            async with connect(url) as ws:

                async def sender() -> None:
                    t0 = time.perf_counter()
                    while True:
                        t = time.perf_counter() - t0
                        burst = 17 if flood is not None and flood.is_set() else 1  # 1,000/s
                        for _ in range(burst):
                            msg = {"x": 0.3 * math.sin(2.5 * t), "t": time.perf_counter()}
                            await ws.send(json.dumps(msg))
                        await asyncio.sleep(1 / 60)

                task = asyncio.create_task(sender())
                try:
                    while not stop.is_set():
                        try:
                            raw = await asyncio.wait_for(ws.recv(), 0.5)
                        except TimeoutError:
                            continue
                        m = json.loads(raw)
                        if m.get("type") == "ping":
                            await ws.send(
                                json.dumps({"type": "pong", "s": m["s"], "c": time.perf_counter()})
                            )
                finally:
                    task.cancel()
        except (ConnectionClosed, OSError):
            if flood is None:
                return
            await asyncio.sleep(0.01)  # the flooder comes back at once


async def _scenario(info: dict[str, Any], proc: subprocess.Popen[bytes], duration: float) -> None:
    from websockets.asyncio.client import connect

    base = f"ws://127.0.0.1:{info['port']}/ws"
    stop, flood = asyncio.Event(), asyncio.Event()

    def mark(name: str) -> None:
        assert proc.stdin is not None
        proc.stdin.write(f"mark {name}\n".encode())
        proc.stdin.flush()

    tasks = []
    for room, r in info["rooms"].items():
        for seat, tok in r["tokens"].items():
            flooder = flood if room == "r0" and seat == str(HUMANS - 1) else None
            url = f"{base}/{room}?seat={seat}&token={tok}"
            tasks.append(asyncio.create_task(_player(url, stop, flooder)))
    await asyncio.sleep(1.0)
    for room, r in info["rooms"].items():
        async with connect(f"{base}/{room}/experimenter?token={r['experimenter']}") as exp:
            await exp.send(json.dumps({"type": "start"}))
            while json.loads(await exp.recv()).get("type") != "start":
                pass
    await asyncio.sleep(1.5)
    mark("calm")
    await asyncio.sleep(duration / 2)
    mark("flood")
    flood.set()
    await asyncio.sleep(duration / 2)
    mark("end")
    stop.set()
    await asyncio.gather(*tasks, return_exceptions=True)


def _figures(out: Path) -> dict[str, float]:
    data = json.loads((out / "ticks.json").read_text())
    m, res = data["marks"], {}
    change = []
    for room, iv in data["intervals"].items():
        calm = iv[m["calm"][room] : m["flood"][room]]
        flooded = iv[m["flood"][room] : m["end"][room]]
        res[f"rooms_{room}_tick_p99_ms"] = _p(calm, 0.99) * 1e3
        res[f"rooms_{room}_flood_tick_p99_ms"] = _p(flooded, 0.99) * 1e3
        res[f"rooms_{room}_cp_decision_p99_ms"] = _p(data["decisions"][room], 0.99) * 1e3
        if room != "r0":
            change.append(res[f"rooms_{room}_flood_tick_p99_ms"] - res[f"rooms_{room}_tick_p99_ms"])
    res["rooms_tick_p99_max_ms"] = max(
        v for k, v in res.items() if k.endswith("_tick_p99_ms") and "flood" not in k
    )
    res["rooms_cp_decision_p99_max_ms"] = max(
        v for k, v in res.items() if k.endswith("cp_decision_p99_ms")
    )
    res["rooms_flood_other_p99_change_max_ms"] = max(change, key=abs) if change else math.nan
    return res


def run(quick: bool = False, duration: float | None = None) -> dict[str, float]:
    """The figures above; ``duration`` (s, calm + flooded) defaults to 60, or 10 in quick mode."""
    duration = duration if duration is not None else (10.0 if quick else 60.0)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        proc = subprocess.Popen(
            [sys.executable, "-c", _SERVER, str(out), str(duration), str(ROOMS), str(HUMANS)],
            stdin=subprocess.PIPE,
        )
        try:
            deadline = time.monotonic() + 90
            while not (out / "info.json").is_file():
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("live server did not start")
                time.sleep(0.05)
            info = json.loads((out / "info.json").read_text())
            asyncio.run(_scenario(info, proc, duration))
        finally:
            if proc.stdin:
                proc.stdin.close()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        res = _figures(out)
    res = {
        "rooms": float(ROOMS),
        "rooms_humans_each": float(HUMANS),
        "rooms_duration_s": duration,
        **dict(sorted(res.items())),
    }
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="seconds (default 60)")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    for key, value in run(quick=a.quick, duration=a.duration).items():
        print(f"{key}: {value:.6g}")
