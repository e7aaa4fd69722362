"""Many groups on one machine: R rooms x 4 participants + a CP + a VT, 1 and 2 workers.

``cyberplayer serve --protocol P --workers N`` runs in a subprocess (recording on, the
shipped closed-loop CP, a paper VT, ring graphs of 6 players, one trial of ``--duration``
seconds per room). Every human seat is played in this process over a real WebSocket
through the server's one public port: by a synthetic participant (the package's client,
:func:`cyberplayer.app.live.synthetic.play_participant`: a hidden VT sending its position
at 60 Hz), or with ``--clients light`` by a cheaper load generator (a sine wave at 60 Hz,
answering the pings) for room counts whose hidden VTs would take the cores from the server.
An automatic experimenter starts each room's trial and leaves.

Reported (``name: value``): the CPU of one room's tick without sockets
(``room_tick_cpu_ms``: R rooms need R times that per 30 ms tick); per run (``w1_``,
``w2_`` ...): rooms whose trial started (a seat that never connects keeps its room
waiting), the clients' connections made and lost, the largest room's tick interval p99
and the median room's during the trial (``/api/<room>/stats?since=``), the largest CP
decision p99, samples lost (every seat of every started room should have the trial's
``n_steps`` samples in its recording), human samples played by the stand-in (a client
disconnected), the recorded one-way input latency p50/p99, the CPU used by the serve
process (with workers: the parent and its proxy) and by the workers, and the load
average before and after.

    .venv/bin/python benchmarks/bench_online.py --rooms 10                 # synthetic
    .venv/bin/python benchmarks/bench_online.py --rooms 50 --clients light
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np

HUMANS = 4
#: Seconds between two participants' arrivals.
STAGGER_S = 0.025
PROTOCOL = """
name = "bench-online"
seed = 11
countdown = 1.0
{rooms}
[[seats]]
kind = "human"
[[seats]]
kind = "human"
[[seats]]
kind = "human"
[[seats]]
kind = "human"
[[seats]]
kind = "cp"
[[seats]]
kind = "vt"
preset = 5

[[blocks]]
name = "main"
conditions = [{{ topology = "ring", duration = {duration} }}]
"""


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (0 when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _load() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0])


def _serve(folder: Path, protocol: Path, workers: int) -> tuple[subprocess.Popen[str], list[str]]:
    import cyberplayer

    src = str(Path(cyberplayer.__file__).parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-m", "cyberplayer", "serve", "--port", "0", "--protocol"]
    cmd += [str(protocol), "--workers", str(workers), "--record", str(folder / "rec")]
    proc = subprocess.Popen(
        cmd, cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    lines: list[str] = []
    assert proc.stdout is not None
    while not lines or not lines[-1].startswith("press Ctrl-C"):
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"serve --workers {workers} did not start")
        lines.append(line.strip())
    return proc, lines


async def _light(url: str, stop: asyncio.Event, seed: int, log: dict[str, int]) -> None:
    """A load generator: a sine wave at 60 Hz with its send time, pings answered; a lost
    or refused connection is opened again 0.3 s later (as the participant page does)."""
    from websockets.exceptions import ConnectionClosed, InvalidHandshake

    while not stop.is_set():
        try:
            await _light_once(url, stop, seed, log)
            return
        except (OSError, ConnectionClosed, InvalidHandshake, TimeoutError):
            log["lost"] += 1
            await asyncio.sleep(0.3)


async def _light_once(url: str, stop: asyncio.Event, seed: int, log: dict[str, int]) -> None:
    from websockets.asyncio.client import connect

    phase = np.random.default_rng(seed).uniform(0, 2 * math.pi)
    async with connect(url, open_timeout=30) as ws:
        log["connected"] += 1

        async def sender() -> None:
            while True:
                t = time.perf_counter()  # the clock of its pongs too
                await ws.send(json.dumps({"x": 0.3 * math.sin(2.0 * t + phase), "t": t}))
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
                    c = time.perf_counter()
                    await ws.send(json.dumps({"type": "pong", "s": m["s"], "c": c}))
                elif m.get("type") == "finished":
                    return
        finally:
            task.cancel()


async def _start_trial(url: str, timeout_s: float) -> bool:
    """The experimenter: ``next`` once the room allows it, then away; False when the room
    could not start within ``timeout_s`` (a seat never connected)."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed, InvalidHandshake

    try:
        async with asyncio.timeout(timeout_s):
            while True:
                try:
                    async with connect(url, open_timeout=30) as ws:
                        async for raw in ws:
                            m = json.loads(raw)
                            if m.get("type") == "next" and m.get("ok"):
                                return True
                            if m.get("type") == "state" and (m.get("commands") or {}).get("next"):
                                await ws.send(json.dumps({"type": "next"}))
                                await asyncio.sleep(0.2)
                except (OSError, ConnectionClosed, InvalidHandshake):
                    await asyncio.sleep(0.5)
    except TimeoutError:
        return False


def _get(url: str) -> dict[str, Any]:
    with urllib.request.urlopen(url, timeout=30) as r:
        return dict(json.loads(r.read()))


async def _scenario(lines: list[str], duration: float, clients: str) -> dict[str, Any]:
    from cyberplayer.app.live.synthetic import SyntheticParticipant, play_participant
    from cyberplayer.game.presets import paper_vt

    seats = [m.group(1) for x in lines if (m := re.search(r"(http://\S+/play/\S+)", x))]
    bosses = [x.split("experimenter: ")[1] for x in lines if "experimenter: " in x]
    stop = asyncio.Event()
    log = {"connected": 0, "lost": 0}
    tasks = []
    for k, url in enumerate(seats):
        # Arrivals 25 ms apart: all from 127.0.0.1, they would otherwise meet the server's
        # cap of pending connections per address (PER_IP_PENDING), as a storm would.
        await asyncio.sleep(STAGGER_S)
        ws = url.replace("http://", "ws://").replace("/play/", "/ws/")
        if clients == "light":
            tasks.append(asyncio.create_task(_light(ws, stop, k, log)))
        else:
            spec = SyntheticParticipant(paper_vt(4 + k % 4), seed=k)
            tasks.append(asyncio.create_task(play_participant(ws, spec, timeout_s=duration + 120)))
    await asyncio.sleep(1.0)
    exp = [
        re.sub(r"http://([^/]+)/experimenter/([\w-]+)\?", r"ws://\1/ws/\2/experimenter?", u)
        for u in bosses
    ]
    started = await asyncio.gather(*(_start_trial(u, 90.0) for u in exp))
    await asyncio.sleep(2.0)  # the countdowns (1 s) are over: every trial runs
    stats = [
        u.replace("/experimenter/", "/api/").replace("?token", "/stats?token")
        for u, ok in zip(bosses, started, strict=True)
        if ok
    ]
    first = await asyncio.to_thread(lambda: [_get(u) for u in stats])
    t0 = time.monotonic()
    await asyncio.sleep(max(1.0, duration - 5.0))
    since = [f"{u}&since={s['ticks']}" for u, s in zip(stats, first, strict=True)]
    last = await asyncio.to_thread(lambda: [_get(u) for u in since])
    measured = time.monotonic() - t0
    await asyncio.sleep(4.0)  # the trials end (and their summaries)
    stop.set()
    await asyncio.wait(tasks, timeout=30)
    for task in tasks:
        task.cancel()
    return {"stats": last, "measured_s": measured, "started": sum(started), **log}


def _recordings(rec: Path, duration: float) -> dict[str, float]:
    from cyberplayer.core.constants import n_steps
    from cyberplayer.io.files import read_table

    lost = stand_in = 0
    latency: list[float] = []
    for room in sorted(p for p in rec.iterdir() if p.is_dir()):
        if not (room / "summary.json").is_file():
            continue  # its trial never started (a seat never connected): counted apart
        t = read_table(room / "trajectories.csv")
        names = t.column("name").to_pylist()
        controller = t.column("controller").to_pylist()
        lat = t.column("latency_s").to_numpy(zero_copy_only=False)
        for name in sorted(set(names)):
            lost += max(0, n_steps(duration) - names.count(name))
        for n, c, v in zip(names, controller, lat, strict=True):
            if n.startswith("H"):
                stand_in += c != "human"
                if math.isfinite(v):
                    latency.append(v)
    lat_ms = np.array(latency) * 1e3
    return {
        "samples_lost": float(lost),
        "human_samples_stand_in": float(stand_in),
        "latency_p50_ms": float(np.percentile(lat_ms, 50)) if lat_ms.size else math.nan,
        "latency_p99_ms": float(np.percentile(lat_ms, 99)) if lat_ms.size else math.nan,
    }


def run_one(rooms: int, workers: int, duration: float, clients: str) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        protocol = folder / "protocol.toml"
        names = "".join(f'[[rooms]]\nname = "r{i}"\n' for i in range(rooms))
        protocol.write_text(PROTOCOL.format(rooms=names, duration=duration))
        load0 = _load()
        proc, lines = _serve(folder, protocol, workers)
        pids = [proc.pid] + [
            int(m.group(1)) for x in lines if (m := re.match(r"worker \d+: pid (\d+)", x))
        ]
        try:
            cpu0 = [_cpu_s(p) for p in pids]
            t0 = time.monotonic()
            res = asyncio.run(_scenario(lines, duration, clients))
            wall = time.monotonic() - t0
            cpu = [_cpu_s(p) - c for p, c in zip(pids, cpu0, strict=True)]
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        rec = _recordings(folder / "rec", duration)
    ticks = [s["tick_p99_ms"] for s in res["stats"]] or [math.nan]
    decisions = [s.get("cp_decision_p99_ms", math.nan) for s in res["stats"]] or [math.nan]
    out = {
        "rooms_started": float(res["started"]),
        "client_connections": float(res["connected"]),
        "client_connections_lost": float(res["lost"]),
        "tick_p99_max_ms": max(ticks),
        "tick_p99_median_ms": float(np.median(ticks)),
        "tick_p50_max_ms": max([s["tick_p50_ms"] for s in res["stats"]] or [math.nan]),
        "cp_decision_p99_max_ms": max(decisions),
        "measured_s": res["measured_s"],
        **rec,
        # CPU over the whole scenario (connects, the trial, its end), % of one core
        "parent_cpu_pct": 100 * cpu[0] / wall,
        "workers_cpu_pct": 100 * sum(cpu[1:]) / wall if workers > 1 else math.nan,
        "load1_before": load0,
        "load1_after": _load(),
    }
    return out


def room_tick_cpu_ms(ticks: int = 600) -> float:
    """CPU per tick of one room (4 people + CP + VT, recording on, frames queued for 4
    clients), in this process, without sockets: what R rooms cost a core before I/O."""
    import tempfile as _tempfile

    import cyberplayer
    from cyberplayer.app.live.game import LiveConfig
    from cyberplayer.app.live.room import Client, Room

    async def main() -> float:
        policy = cyberplayer.load_policy(cyberplayer.pretrained_policy_path("closed_loop"))
        with _tempfile.TemporaryDirectory() as tmp:
            config = LiveConfig(
                humans=HUMANS,
                cp=1,
                vt=1,
                topology="ring",
                duration_s=600.0,
                record=Path(tmp) / "r",
                room="r",
                auto_start=False,
            )
            room = Room(config, policy)
            g = room.game
            for s in g.humans:  # frames stay in the clients' bounded queues
                room.attach(s, Client(None, g.stats[s], room.server_now))  # type: ignore[arg-type]
            room.phase = "running"
            room.history, room.stand_in = [g.x.copy()], [g.stand_in()]
            for k in range(50 + ticks):
                if k == 50:
                    t0 = time.process_time()
                for s in g.humans:
                    g.set_input(s, 0.3 * math.sin(0.05 * k + s))
                room.tick(time.monotonic())
            spent = time.process_time() - t0
            assert room.recorder is not None
            room.recorder.close()
        return 1e3 * spent / ticks

    return asyncio.run(main())


def run(
    quick: bool = False,
    rooms: int | None = None,
    workers: tuple[int, ...] = (1, 2),
    duration: float | None = None,
    clients: str = "synthetic",
) -> dict[str, float]:
    """The figures above for ``rooms`` (default 10; 2 in quick mode) and each worker count."""
    duration = duration if duration is not None else (15.0 if quick else 30.0)
    rooms = rooms if rooms is not None else (2 if quick else 10)
    out: dict[str, float] = {"online_rooms": float(rooms), "online_duration_s": duration}
    out["online_room_tick_cpu_ms"] = room_tick_cpu_ms()
    for n in workers:
        for key, value in run_one(rooms, n, duration, clients).items():
            out[f"online_w{n}_{key}"] = value
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rooms", type=int, default=None, help="default 10")
    ap.add_argument("--workers", default="1,2", help="comma-separated (default 1,2)")
    ap.add_argument("--duration", type=float, default=None, help="trial, s (default 30)")
    ap.add_argument("--clients", choices=("synthetic", "light"), default="synthetic")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    ws = tuple(int(w) for w in a.workers.split(","))
    for key, value in run(a.quick, a.rooms, ws, a.duration, a.clients).items():
        print(f"{key}: {value:.6g}")
