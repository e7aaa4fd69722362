"""Live experiments: blinding, clocks and latencies, stand-in flags, recordings that survive
``SIGKILL`` and restarts (uvicorn in a thread or a real ``serve`` subprocess, 127.0.0.1)."""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("websockets")

from websockets.asyncio.client import connect

from cyberplayer.app.live.game import LiveConfig
from cyberplayer.app.live.record import Recorder, check_record_dir
from cyberplayer.app.live.server import ServerThread, create_app
from cyberplayer.app.live.summary import explain, longest_run, trial_summary
from cyberplayer.app.live.timing import ClientClock
from cyberplayer.core.constants import DT, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.io.files import read_table, read_trajectories

# ------------------------------------------------------------------ pure logic


def test_the_clock_filter_keeps_the_shortest_round_trip() -> None:
    clock = ClientClock()
    # Client clock 100 s ahead; round trips 40 ms (20 ms each way), then 10 ms symmetric,
    # then one of 200 ms queued on the way back (asymmetric).
    assert clock.pong(0.0, 100.02, 0.04)
    assert clock.pong(1.0, 101.005, 1.01)
    assert clock.pong(2.0, 102.005, 2.2)
    assert clock.offset == pytest.approx(100.0) and clock.rtt == pytest.approx(0.01)
    clock.position(105.0, 5.03)  # sent at server time 5.0, arrived 30 ms later
    assert clock.last_sent == pytest.approx(5.0) and clock.last_latency == pytest.approx(0.03)
    assert not clock.pong("a", 1, 2) and not clock.pong(5.0, 1.0, 4.0)  # garbage, negative rtt
    report = clock.describe()
    assert report["latency"]["p50_ms"] == pytest.approx(30.0) and report["pongs"] == 3


def test_pings_start_with_a_burst_then_once_a_second_and_restart_on_reconnection() -> None:
    clock = ClientClock()
    times = np.round(np.arange(0.0, 3.0, DT), 6)
    assert not any(clock.ping_due(t) for t in times)  # untimed: never pinged
    clock.position(0.0, 0.0)  # a message with its send time: a timed client

    def sent(start: float) -> list[float]:
        return [t for t in start + times if clock.ping_due(t)]

    def gaps(pings: list[float]) -> list[float]:
        return np.round(np.diff(pings), 6).tolist()

    # Four pings 0.1 s apart (the first tick of 0.03 s after), then one a second.
    first = sent(0.0)
    assert first[0] == 0.0 and len(first) == 6 and clock.pings == 6 and clock.burst == 0
    assert all(0.1 <= g <= 0.13 for g in gaps(first)[:3])
    assert all(1.0 <= g <= 1.03 for g in gaps(first)[3:])
    clock.pong(2.36, 2.37, 2.38)
    clock.new_connection()
    assert clock.offset is None and not clock.exchanges and not clock.ping_due(10.0)
    clock.position(10.0, 10.0)
    again = sent(10.0)
    assert again[0] == 10.0 and all(0.1 <= g <= 0.13 for g in gaps(again)[:3])


def test_a_stand_in_stretch_is_left_out_of_the_persons_figures() -> None:
    t = np.arange(600) * DT
    x = np.stack([0.3 * np.sin(2 * np.pi * 0.5 * t), 0.3 * np.sin(2 * np.pi * 0.5 * (t - 0.2))])
    stand_in = np.zeros_like(x, dtype=bool)
    stand_in[1, 400:] = True
    x[1, 400:] = 0.0  # what the stand-in did must not count
    graph = ~np.eye(2, dtype=bool)
    s = trial_summary(x, graph, ["H0", "H1"], ["human", "human"], stand_in)
    p1 = s["players"][1]
    assert p1["samples_used"] == [0, 400] and p1["stand_in"]["samples"] == 200
    assert p1["lag_s"] == pytest.approx(-0.21, abs=0.02) and p1["K"] > 0.95
    assert "stand_in" not in s["players"][0]
    assert longest_run(np.array([False, False])) == (0, 0)
    assert "after the others" in explain(-0.2, None, None)[0]
    assert "before the others" in explain(0.3, None, None)[0]


def test_a_recording_folder_continues_in_new_files(tmp_path: Path) -> None:
    rec = tmp_path / "rec"
    names = ["H0", "VT4"]
    for session in range(3):
        r = Recorder(rec)
        assert r.session == session
        r.write_meta({"command": "serve"})
        for k in range(5):
            r.sample(0, k, names, np.full(2, session / 10), np.zeros(2), np.zeros(2))
        r.close()
    assert sorted(p.name for p in rec.iterdir()) == [
        "columns.json",  # one data dictionary for every session's tables
        "meta-1.json",
        "meta-2.json",
        "meta.json",
        "trajectories-1.csv",
        "trajectories-2.csv",
        "trajectories.csv",
    ]
    assert read_trajectories(rec / "trajectories.csv")["x"].max() == 0.0  # not overwritten
    assert read_trajectories(rec / "trajectories-2.csv")["x"].max() == pytest.approx(0.2)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(CyberplayerError, match="holds no earlier recording"):
        check_record_dir(tmp_path / "other")
    (tmp_path / "file").write_text("x")
    with pytest.raises(CyberplayerError, match="cannot write"):
        check_record_dir(tmp_path / "file" / "rec")


# ---------------------------------------------------------- over WebSockets


async def _timed_player(url: str, offset: float, out: dict[str, Any], leave_at: float = 0) -> None:
    """A client whose clock is ``offset`` s ahead of the server's; it answers pings, and
    leaves at trial time ``leave_at`` (0: stays to the end)."""
    async with connect(url) as ws:
        out["welcome"] = json.loads(await ws.recv())
        async with asyncio.timeout(30):
            async for raw in ws:
                m = json.loads(raw)
                now = time.time() + offset
                if m.get("type") == "ping":
                    await ws.send(json.dumps({"type": "pong", "s": m["s"], "c": now}))
                elif m.get("type") == "end":
                    out["end"] = m["summary"]
                    return
                elif m.get("phase") == "running":
                    out.setdefault("frames", []).append(m)
                    await ws.send(json.dumps({"x": 0.3 * math.sin(3 * m["t"]), "t": now}))
                    if leave_at and m["t"] > leave_at:
                        return


def test_blinded_frames_timing_and_stand_in_flags(tmp_path: Path) -> None:
    rec = tmp_path / "rec"
    config = LiveConfig(
        humans=2,
        cp=0,
        vt=1,
        duration_s=3.0,
        countdown_s=0.2,
        record=rec,
        participants=("p-one",),
        seed=3,
    )
    with ServerThread(create_app(config)) as srv:
        room = srv.app.state.room
        urls = {
            k: u.replace("http://", "ws://").replace("/play/", "/ws/")
            for k, u in room.join_urls().items()
        }
        a: dict[str, Any] = {}
        b: dict[str, Any] = {}

        async def both() -> None:
            await asyncio.gather(
                _timed_player(urls[0], 1000.0, a), _timed_player(urls[1], -5.0, b, leave_at=1.5)
            )

        asyncio.run(both())
    assert room.pids[0] == "p-one" and room.pids[1].startswith("P-")
    # Blinded: own seat, the others by alias only; no kinds, names or seat numbers.
    frame = a["frames"][-1]
    assert frame["players"][0] == {"seat": 0, "x": frame["players"][0]["x"]}
    assert all(set(p) == {"id", "x"} for p in frame["players"][1:])
    assert sorted(a["welcome"]["neighbours"]) == sorted(p["id"] for p in frame["players"][1:])
    assert not {1, 2} & set(a["welcome"]["neighbours"])  # aliases are 100..999
    assert a["end"]["plot"]["you"] and len(a["end"]["lines"]) == 3
    table = read_table(rec / "trajectories.csv").to_pandas()
    assert len(table) == 3 * n_steps(3.0)
    seat1 = table[table.agent == 1]
    assert seat1.controller.iloc[0] == "human" and seat1.controller.iloc[-1] == "vt"
    assert seat1.latency_s[seat1.controller == "vt"].isna().all()
    seat0 = table[table.agent == 0]
    assert set(seat0.controller) == {"human"}
    assert set(seat0.participant) == {"p-one"} and set(seat1.participant) == {room.pids[1]}
    assert table[table.agent == 2].participant.isna().all()  # a CP or VT seat: nobody
    assert table.block.isna().all() and table.condition.isna().all()  # not a study
    lat = seat0.latency_s.dropna()
    assert len(lat) > 0.8 * len(seat0) and lat.between(-0.01, 0.2).all()
    sent = seat0.client_time.notna()
    assert (seat0.server_time[sent] - seat0.client_time[sent]).between(-0.01, 0.2).all()
    summary = json.loads((rec / "summary.json").read_text())
    people = {p["participant"]: p for p in summary["participants"]}
    assert people["p-one"]["clock_offset_s"] == pytest.approx(1000.0, abs=0.05)
    assert people[room.pids[1]]["clock_offset_s"] == pytest.approx(-5.0, abs=0.05)
    for key in ("p50_ms", "p95_ms", "p99_ms"):
        assert 0 <= people["p-one"]["latency"][key] < 200
    assert people["p-one"]["dropped_messages"] == 0
    p1 = summary["trials"][0]["players"][1]
    assert p1["participant"] == room.pids[1] and p1["stand_in"]["seconds"] > 0.5
    assert p1["samples_used"][0] == 0 and p1["samples_used"][1] < n_steps(3.0)
    meta = json.loads((rec / "meta.json").read_text())
    assert [e["event"] for e in meta["connections"] if e["seat"] == 1] == ["connect", "disconnect"]


# ------------------------------------------------- a real `serve` subprocess


def _serve(cwd: Path, *args: str) -> tuple[subprocess.Popen[str], list[str]]:
    """Start ``cyberplayer serve`` (two VTs, no people) and read its start-up lines."""
    cmd = [
        sys.executable,
        "-m",
        "cyberplayer",
        "serve",
        "--port",
        "0",
        "--humans",
        "0",
        "--cp",
        "0",
        "--vt",
        "2",
        "--countdown",
        "0",
        *args,
    ]
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    assert proc.stdout is not None
    while not lines or not lines[-1].startswith("press Ctrl-C"):
        line = proc.stdout.readline()
        if not line:
            proc.kill()
            raise AssertionError(
                f"serve did not start: {proc.stderr.read() if proc.stderr else ''}"
            )
        lines.append(line.strip())
    return proc, lines


def _rows(path: Path) -> int:
    return path.read_text().count("\n") if path.is_file() else 0


def test_sigkill_loses_under_a_second_and_a_restart_continues(tmp_path: Path) -> None:
    proc, lines = _serve(tmp_path, "--duration", "30")
    try:
        assert any(line.startswith("recording to cyberplayer-recordings") for line in lines)
        rec = tmp_path / "cyberplayer-recordings"
        csv = rec / "trajectories.csv"
        deadline = time.monotonic() + 20
        while _rows(csv) < 2 * 80 and time.monotonic() < deadline:  # 80 samples: 2.4 s
            time.sleep(0.05)
        time.sleep(0.37)  # somewhere between two flushes
        os.kill(proc.pid, signal.SIGKILL)
        killed = time.time()
    finally:
        proc.kill()
        proc.wait(timeout=10)
    traj = read_trajectories(csv)  # readable after SIGKILL
    last = read_table(csv).column("server_time").to_numpy()[-1]
    assert killed - last < 1.0, f"{killed - last:.2f} s of samples lost"
    assert traj["x"].shape[2] > 80
    assert json.loads((rec / "meta.json").read_text())["command"] == "serve"
    before = csv.read_bytes()
    proc, lines = _serve(tmp_path, "--duration", "30")
    try:
        assert any("session 1: trajectories-1.csv" in line for line in lines)
        deadline = time.monotonic() + 20
        while _rows(rec / "trajectories-1.csv") < 2 * 20 and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) in (0, 130)  # stopped cleanly
    finally:
        proc.kill()
        proc.wait(timeout=10)
    assert csv.read_bytes() == before  # the first session's file untouched
    assert read_trajectories(rec / "trajectories-1.csv")["x"].shape[2] >= 20
    assert json.loads((rec / "meta-1.json").read_text())["session"] == 1


def test_serve_refuses_an_unwritable_recording_folder_in_one_line(tmp_path, cli) -> None:
    (tmp_path / "file").write_text("x")
    for argv, words in (
        (["--record", str(tmp_path / "file" / "rec")], "cannot write"),
        (["--record", str(tmp_path), "--no-record"], "do not go together"),
        (["--participant", "a b"], "participant id"),
        (["--humans", "1", "--participant", "a", "--participant", "b"], "2 --participant"),
    ):
        res = cli("serve", "--port", "0", *argv)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert res.stderr.startswith("error: ") and words in res.stderr


def test_a_clock_survives_numbers_beyond_float() -> None:
    # After one valid pong, 400-digit integers in a pong's s/c or a sample's t are not
    # numbers the clock can use: ignored, never an OverflowError.
    clock = ClientClock()
    assert clock.pong(0.0, 100.02, 0.04)
    huge = 10**400
    assert not clock.pong(huge, 1.0, 2.0) and not clock.pong(1.0, huge, 1.01)
    clock.position(huge, 5.0)
    assert math.isnan(clock.last_latency) and clock.pongs == 1
    assert clock.offset == pytest.approx(100.0)
