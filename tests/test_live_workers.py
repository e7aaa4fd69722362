"""``serve --protocol P --workers N``: the proxy's routing, a worker SIGKILLed mid-trial
restarted on its rooms, workers dying with their parent, the options' refusals (real
``serve`` subprocesses, real sockets on 127.0.0.1, synthetic participants)."""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any
from urllib.request import urlopen

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("websockets")

from websockets.asyncio.client import connect

from cyberplayer.app.live.game import LiveConfig
from cyberplayer.app.live.proxy import Front, forwarded_head, route
from cyberplayer.app.live.server import ServerThread, create_app
from cyberplayer.app.live.workers import shares
from cyberplayer.core.constants import n_steps
from cyberplayer.io.files import read_table, read_trajectories

PROTOCOL = """
name = "workers-test"
seed = 3
countdown = 0.3
consent = "I agree."

[[rooms]]
name = "a"

[[rooms]]
name = "b"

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
conditions = [
    { topology = "ring", duration = DURATION },
    { topology = "ring", duration = DURATION },
]
"""
DURATION = 4.0


# ------------------------------------------------------------------ pure logic


def test_rooms_are_shared_round_robin_and_paths_routed_by_room() -> None:
    assert shares(5, 2) == [[0, 2, 4], [1, 3]] and shares(2, 2) == [[0], [1]]
    assert [route(p) for p in ("/play/a?seat=0&token=x", "/experimenter/b", "/ws/c?seat=1")] == [
        "a",
        "b",
        "c",
    ]
    assert route("/ws/c/experimenter?token=t") == "c" and route("/api/c/stats?token=t") == "c"
    for home in ("/", "/study", "/api/study", "/join?a=1", "/p/tok", "/api/p/tok", "/ws/", "x"):
        assert route(home) is None, home
    assert route("/api/p/stats") is None  # a participant's page of an online study
    path, head = forwarded_head(b"GET /play/a HTTP/1.1\r\nHost: h\r\nConnection: keep-alive")
    assert path == "/play/a"
    assert head == b"GET /play/a HTTP/1.1\r\nHost: h\r\nConnection: close\r\n\r\n"
    ws = b"GET /ws/a HTTP/1.1\r\nHost: h\r\nConnection: Upgrade\r\nUpgrade: websocket"
    assert forwarded_head(ws) == ("/ws/a", ws + b"\r\n\r\n")  # a WebSocket: unchanged
    assert forwarded_head(b"hello") is None and forwarded_head(b"GET / SPDY/3\r\n") is None


# ------------------------------------------------------------------ the proxy


def _raw(port: int, data: bytes) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(data)
        out = b""
        while chunk := s.recv(65536):
            out += chunk
    return out


def test_the_proxy_routes_rooms_to_their_server_and_answers_the_rest_itself() -> None:
    config = LiveConfig(humans=1, cp=0, vt=1, room="r", record=None, auto_start=False)
    app = create_app(config)
    room = app.state.room
    with ServerThread(app) as srv:
        loop = asyncio.new_event_loop()
        front = Front(lambda name: srv.port if name == "r" else None, srv.port)
        sock = socket.socket(socket.AF_INET)
        sock.bind(("127.0.0.1", 0))
        port = int(sock.getsockname()[1])
        loop.run_until_complete(front.start(sock))
        thread = threading.Thread(target=loop.run_forever, daemon=True)
        thread.start()
        try:
            room.port = port  # the links name the public port, as serve's do
            url = room.join_urls()[0].replace("http://", "ws://").replace("/play/", "/ws/")

            async def play() -> dict[str, Any]:
                async with connect(url) as ws:
                    return dict(json.loads(await ws.recv()))

            welcome = asyncio.run(play())
            assert welcome["type"] == "welcome" and welcome["seat"] == 0
            page = _raw(port, b"GET /play/r HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            assert page.startswith(b"HTTP/1.1 200") and b"<html" in page  # closed after it
            down = _raw(port, b"GET /play/gone HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            assert down.startswith(b"HTTP/1.1 503") and b"restarting" in down
            assert _raw(port, b"BREW coffee\r\n\r\n").startswith(b"HTTP/1.1 400")
            big = b"GET / HTTP/1.1\r\nX: " + b"a" * 20_000 + b"\r\n\r\n"
            assert _raw(port, big).startswith(b"HTTP/1.1 431")
            foreign = _raw(port, b"GET /play/r HTTP/1.1\r\nHost: evil.example\r\n\r\n")
            assert foreign.startswith(b"HTTP/1.1 400")  # the room's own Host check, unchanged
            assert front.forwarded == 3 and front.refused == 3
        finally:
            loop.call_soon_threadsafe(front.close)
            loop.call_soon_threadsafe(loop.stop)
            thread.join(timeout=5)
            sock.close()


# ------------------------------------------------------------------ real serve processes


def _protocol(tmp_path: Path) -> Path:
    path = tmp_path / "protocol.toml"
    path.write_text(PROTOCOL.replace("DURATION", str(DURATION)))
    return path


def _serve_workers(tmp_path: Path, *args: str) -> tuple[subprocess.Popen[str], list[str]]:
    cmd = [sys.executable, "-m", "cyberplayer", "serve", "--port", "0", *args]
    import cyberplayer

    src = str(Path(cyberplayer.__file__).parents[1])  # the package under test, and its workers
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    lines: list[str] = []
    assert proc.stdout is not None
    while not lines or not lines[-1].startswith("press Ctrl-C"):
        line = proc.stdout.readline()
        if not line:
            proc.kill()
            err = proc.stderr.read() if proc.stderr else ""
            raise AssertionError(f"serve did not start: {err}")
        lines.append(line.strip())
    return proc, lines


def _worker_pids(lines: list[str]) -> dict[str, int]:
    """The pid of the worker of each room, from serve's start-up lines."""
    out = {}
    for line in lines:
        if m := re.match(r"worker \d+: pid (\d+), rooms (.+) \(127", line):
            out.update({name: int(m.group(1)) for name in m.group(2).split(", ")})
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except FileNotFoundError:
        return False


def test_a_worker_killed_mid_trial_is_back_within_5_s_and_its_rooms_continue(
    tmp_path: Path,
) -> None:
    from cyberplayer.app.live.synthetic import (
        SyntheticParticipant,
        play_reconnecting,
        run_experimenter,
    )
    from cyberplayer.game.presets import paper_vt

    proc, lines = _serve_workers(
        tmp_path, "--protocol", str(_protocol(tmp_path)), "--workers", "2", "--record", "rec"
    )
    killed = float("nan")
    try:
        pids = _worker_pids(lines)
        assert set(pids) == {"a", "b"} and pids["a"] != pids["b"]
        seats = [re.search(r"(http://\S+/play/(\w+)\?\S+)", x) for x in lines]
        links = [(m.group(2), m.group(1)) for m in seats if m is not None]
        experimenters = [x.split("experimenter: ")[1] for x in lines if "experimenter: " in x]
        assert len(links) == 4 and len(experimenters) == 2
        rec = tmp_path / "rec"

        async def scenario() -> dict[str, Any]:
            nonlocal killed
            players = {
                (room, k): asyncio.create_task(
                    play_reconnecting(
                        url,
                        SyntheticParticipant(paper_vt(4 + k % 3), consent_s=0.1, seed=k),
                        retry_s=0.2,
                        timeout_s=90,
                    )
                )
                for k, (room, url) in enumerate(links)
            }
            bosses = [
                asyncio.create_task(
                    run_experimenter(
                        re.sub(
                            r"http://([^/]+)/experimenter/(\w+)\?",
                            r"ws://\1/ws/\2/experimenter?",
                            u,
                        ),
                        timeout_s=90,
                        retry_s=0.2,
                    )
                )
                for u in experimenters
            ]
            csv = rec / "b" / "trajectories.csv"
            deadline = time.monotonic() + 60
            # mid-trial: about 2 s into room b's first trial (6 players a sample)
            while time.monotonic() < deadline:
                if csv.is_file() and csv.read_text().count("\n") > 6 * 65:
                    break
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.23)  # somewhere between two flushes
            os.kill(pids["b"], signal.SIGKILL)
            killed = time.time()
            done = await asyncio.gather(*players.values(), *bosses)
            overview = next(x for x in lines if x.startswith("study overview: "))
            url = overview.split(": ", 1)[1].replace("/study?", "/api/study?")
            study = await asyncio.to_thread(lambda: json.loads(urlopen(url, timeout=10).read()))
            return {
                "players": dict(zip(players, done[: len(players)], strict=True)),
                "study": study,
            }

        result = asyncio.run(scenario())
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode in (0, 130), err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert killed == killed  # the kill happened (not NaN)
    restarted = re.search(r"worker 1 restarted: pid (\d+), rooms b, serving ([\d.]+) s", out)
    assert restarted is not None, out
    assert float(restarted.group(2)) < 5.0
    assert not _alive(pids["b"]) and not _alive(int(restarted.group(1)))  # stopped by pid
    assert not _alive(pids["a"])
    study = result["study"]  # the parent's overview gathers the workers' rooms
    assert [r["room"] for r in study["rooms"]] == ["a", "b"]
    assert all(r["protocol"]["stage"] == "finished" for r in study["rooms"])
    assert [w["restarts"] for w in study["workers"]] == [0, 1]
    for (room, seat), logs in result["players"].items():
        assert logs[-1].finished, (room, seat)
        if room == "a":
            assert len(logs) == 1  # the other worker's room never noticed
            continue
        assert len(logs) >= 2  # cut by the kill, then played on
        back = min(log.welcomed_unix for log in logs[1:]) - killed
        print(f"room b seat {seat}: welcomed again {back:.2f} s after the kill")  # -s: figures
        assert 0 < back < 5.0, f"room b back {back:.2f} s after the kill"
    # Room a: its two trials, every sample of every seat, in its first session's files.
    a = read_trajectories(rec / "a" / "trajectories.csv")
    assert a["x"].shape == (2, 4, n_steps(DURATION)) and a["cut_trial"] is None
    # Room b: the killed session's file is readable and lost < 1 s per participant ...
    b0 = rec / "b" / "trajectories.csv"
    read_trajectories(b0)
    table = read_table(b0)
    for pid in {p for p in table.column("participant").to_pylist() if p}:
        times = [
            t
            for t, p in zip(
                table.column("server_time").to_pylist(),
                table.column("participant").to_pylist(),
                strict=True,
            )
            if p == pid
        ]
        print(f"{pid}: {killed - max(times):.3f} s of samples lost, restart {restarted[2]} s")
        assert killed - max(times) < 1.0, f"{pid}: {killed - max(times):.2f} s of samples lost"
        assert len(times) > 60  # it was mid-trial
    # ... and the next session plays the interrupted trial again, then the second one.
    summary = json.loads((rec / "b" / "summary-1.json").read_text())
    positions = [t["protocol"]["position"] for t in summary["trials"]]
    assert positions == [0, 1] and not any(t["protocol"]["aborted"] for t in summary["trials"])
    b1 = read_trajectories(rec / "b" / "trajectories-1.csv")
    assert b1["x"].shape == (2, 4, n_steps(DURATION)) and b1["cut_trial"] is None
    meta = json.loads((rec / "b" / "meta-1.json").read_text())
    restored = [e["seat"] for e in meta["connections"] if e["event"] == "consent_restored"]
    assert sorted(restored) == [0, 1]  # nobody asked to agree again


def test_workers_die_with_their_parent_and_options_are_checked(tmp_path: Path, cli) -> None:
    proto = _protocol(tmp_path)
    proc, lines = _serve_workers(
        tmp_path, "--protocol", str(proto), "--workers", "2", "--no-record"
    )
    try:
        pids = set(_worker_pids(lines).values())
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in pids)  # PR_SET_PDEATHSIG: none outlives it
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    online = Path(__file__).parents[1] / "examples" / "protocol_online.toml"
    for argv, words in (
        (["--workers", "2"], "needs --protocol"),
        (["--protocol", str(proto), "--workers", "3"], "at most one worker per room"),
        (["--protocol", str(proto), "--workers", "0"], "1 or more"),
        (["--protocol", str(online), "--workers", "2"], "online study"),
        (["--shard", "0/2"], "needs --protocol"),
        (["--protocol", str(proto), "--shard", "2/2"], "0 <= K < N"),
        (["--protocol", str(proto), "--shard", "2/3"], "none for it"),
        (["--protocol", str(online), "--shard", "0/2"], "online study"),
    ):
        res = cli("serve", "--port", "0", "--no-record", *argv)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert res.stderr.startswith("error: ") and words in res.stderr, res.stderr


def test_a_router_sends_each_room_to_the_server_of_its_shard(tmp_path: Path) -> None:
    import cyberplayer

    proto = _protocol(tmp_path)
    shards: list[tuple[subprocess.Popen[str], list[str]]] = []
    try:
        for k in range(2):
            args = ("--protocol", str(proto), "--shard", f"{k}/2", "--record", "rec")
            shards.append(_serve_workers(tmp_path, *args))
    except BaseException:
        for proc, _ in shards:
            proc.kill()
            proc.wait(timeout=10)
        raise
    src = str(Path(cyberplayer.__file__).parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    ports = [re.findall(r"http://127.0.0.1:(\d+)/", "\n".join(lines))[0] for _, lines in shards]
    addresses = [f"127.0.0.1:{port}" for port in ports]
    cmd = [sys.executable, "-m", "cyberplayer.app.live.proxy", "--listen", "127.0.0.1:0"]
    cmd += ["--protocol", str(proto), "--shard", addresses[0], "--shard", addresses[1]]
    router = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert router.stdout is not None
        table = [router.stdout.readline().strip() for _ in range(3)]
        assert table[:2] == [f"room a: {addresses[0]}", f"room b: {addresses[1]}"]
        port = int(table[2].rsplit(":", 1)[1])
        for k, (_, lines) in enumerate(shards):
            rooms = [x for x in lines if x.startswith("room ")]
            assert rooms == [f"room {'ab'[k]}:"]  # a shard serves its own rooms only
            link = next(x for x in lines if "/play/" in x).split(": ", 1)[1]
            url = re.sub(r"http://[^/]+/play/", f"ws://127.0.0.1:{port}/ws/", link)

            async def welcome(u: str = url) -> dict[str, Any]:
                async with connect(u) as ws:
                    return dict(json.loads(await ws.recv()))

            assert asyncio.run(welcome())["type"] == "welcome"
        assert _raw(port, b"GET /study HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n").startswith(
            b"HTTP/1.1 404"  # nothing but rooms behind the router
        )
        page = _raw(port, b"GET /play/b HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        assert page.startswith(b"HTTP/1.1 200")
    finally:
        router.send_signal(signal.SIGINT)
        for proc, _ in shards:  # each stopped by its pid, whatever happened above
            proc.send_signal(signal.SIGTERM)
        codes = [p.wait(timeout=30) for p in (router, *(proc for proc, _ in shards))]
    assert codes[0] == 130 and all(c in (0, 130) for c in codes[1:]), codes
    rec = tmp_path / "rec"  # shared storage: one folder per room, each with one writer
    assert sorted(p.name for p in rec.iterdir()) == ["a", "b"]
    for room in "ab":
        assert json.loads((rec / room / "meta.json").read_text())["config"]["room"] == room
