"""The live server's defences, driven by real sockets and WebSocket clients (uvicorn in a
thread on a free port), and the integrity of recordings (a full disk, files cut short)."""

from __future__ import annotations

import asyncio
import contextlib
import errno
import json
import logging
import os
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("websockets")

from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from cyberplayer.app.live import record as record_module
from cyberplayer.app.live.game import LiveConfig, parse_position
from cyberplayer.app.live.guard import (
    ConnectionGuard,
    RateLimitFilter,
    check_origin_url,
    host_allowed,
    origin_allowed,
)
from cyberplayer.app.live.server import ServerThread, create_app
from cyberplayer.core.constants import n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.io.files import read_trajectories, write_trajectories

# ------------------------------------------------------------------ pure logic


def test_numbers_that_overflow_or_are_not_numbers_are_malformed() -> None:
    assert parse_position(json.loads('{"x": 1' + "0" * 400 + "}")) == (None, False)
    assert parse_position(json.loads('{"x": 1e400}')) == (None, False)  # inf
    assert parse_position({"x": 10**20}) == (0.5, True)


def test_seat_numbers_are_ascii_and_short() -> None:
    room = create_app(LiveConfig(humans=2, cp=0, vt=1)).state.room
    tok = room.tokens[1]
    assert room.check_seat(room.id, "1", tok) == 1
    for seat in ("²", "1" * 5000, "-1", " 1", "١"):  # superscript two, Arabic-Indic one
        assert room.check_seat(room.id, seat, tok) is None


def test_host_and_origin_checks() -> None:
    lab = (check_origin_url("http://Lab.Example:8000/"),)
    assert lab == ("http://lab.example:8000",)
    bad_origins = ("ftp://x", "http://x/path", "lab.example", "http://x:99999", "http://u@x")
    for bad in (*bad_origins, "http://[::1", "http://a b", "http://ä.example"):
        with pytest.raises(CyberplayerError, match="--allow-origin"):
            check_origin_url(bad)
    for host in ("127.0.0.1:8000", "[::1]:8000", "localhost:1", "192.168.1.5", "lab.example:8000"):
        assert host_allowed(host, lab)
    assert not host_allowed("evil.example:8000", lab)  # DNS rebinding
    own = "127.0.0.1:8000"
    assert origin_allowed(None, own, "ws", ())  # not a browser
    assert origin_allowed("http://127.0.0.1:8000", own, "ws", ())
    assert origin_allowed("https://127.0.0.1:8000", own, "wss", ())
    assert not origin_allowed("https://127.0.0.1:8000", own, "ws", ())
    assert not origin_allowed("http://evil.example", own, "ws", ())
    assert not origin_allowed("null", own, "ws", ())
    assert origin_allowed("http://lab.example:8000", own, "ws", lab)


class _Transport:
    def __init__(self) -> None:
        self.aborted = False

    def abort(self) -> None:
        self.aborted = True


def test_connection_guard_caps_and_deadline() -> None:
    async def scenario() -> None:
        g = ConnectionGuard(timeout_s=0.2, per_ip=3, total=5)
        a = [_Transport() for _ in range(4)]
        for i, t in enumerate(a):
            g.admit(("10.0.0.1", 1000 + i), t)  # type: ignore[arg-type]
        assert [t.aborted for t in a] == [True, False, False, False]  # the oldest made room
        b = [_Transport() for _ in range(3)]
        for i, t in enumerate(b):
            g.admit(("10.0.0.2", 2000 + i), t)  # type: ignore[arg-type]
        assert g.pending == 5 and a[1].aborted and not b[2].aborted  # total cap: oldest
        g.trust(("10.0.0.2", 2002))  # authenticated: no deadline, not counted
        assert g.pending == 4
        await asyncio.sleep(0.35)
        assert g.pending == 0 and all(t.aborted for t in a + b[:2]) and not b[2].aborted
        assert g.closed == {"timeout": 4, "per_ip": 1, "total": 1}

    asyncio.run(scenario())


def test_identical_log_records_are_rate_limited() -> None:
    f = RateLimitFilter(burst=5, window_s=0.2)
    logger = logging.getLogger("test.ratelimit")

    def rec(msg: str) -> logging.LogRecord:
        return logger.makeRecord(logger.name, logging.ERROR, __file__, 1, msg, (), None)

    passed = [f.filter(rec("accept failed")) for _ in range(1000)]
    assert sum(passed) == 5 and f.filter(rec("another message"))
    time.sleep(0.25)
    r = rec("accept failed")
    assert f.filter(r) and r.getMessage() == "accept failed (995 similar messages suppressed)"


# -------------------------------------------------- trajectory files cut short


def _two_trials(path: Path, samples: int = 675, agents: int = 4) -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2, agents, samples))
    t = np.arange(samples) * 0.03
    write_trajectories(path, t, x, x / 2, [f"H{i}" for i in range(agents)])


def test_read_trajectories_reads_the_complete_trials_of_a_recording_cut_in_a_later_one(
    tmp_path, cli
):
    path = tmp_path / "trajectories.csv"
    _two_trials(path)
    ok = read_trajectories(path)
    assert ok["x"].shape == (2, 4, 675) and ok["t"][-1] == pytest.approx(674 * 0.03)
    assert ok["cut_trial"] is None
    lines = path.read_text().splitlines(keepends=True)
    # Trial 0 complete (675 samples), trial 1 cut after 221 (a server killed mid-trial):
    # 896 = 2 x 448 samples, once read as two trials of 448, then refused whole; now trial
    # 0 is read as written and trial 1 is flagged.
    for kept in (4 * (675 + 221), 4 * 675 + 2):  # whole samples, and half of one
        path.write_text("".join(lines[: 1 + kept]))
        cut = read_trajectories(path)
        assert cut["cut_trial"] == 1 and cut["x"].shape == (1, 4, 675)
        np.testing.assert_array_equal(cut["x"][0], ok["x"][0])
        np.testing.assert_array_equal(cut["t"], ok["t"])
    # The package's own fit reads it too, saying what it left out.
    t = np.arange(675) * 0.03
    moving = np.broadcast_to(0.3 * np.sin(2 * t), (2, 1, 675))
    rec = tmp_path / "moving.csv"
    write_trajectories(rec, t, moving, moving, ["H0"])
    rec.write_text("".join(rec.read_text().splitlines(keepends=True)[: 1 + 675 + 221]))
    res = cli("signature", "fit", rec, "--out", tmp_path / "sig.npz")
    assert res.returncode == 0, res.stderr
    assert res.stderr.startswith("warning: ") and "trial 1 was cut short" in res.stderr
    assert "fitting the 1 complete trial(s)" in res.stderr
    path.write_text("".join(lines[: 1 + 4 * 300]))  # a single trial cut: nothing to tell
    assert read_trajectories(path)["x"].shape == (1, 4, 300)
    path.write_text("".join(lines[: 1 + 4 * 300 + 2]))  # a first trial cut mid-sample
    with pytest.raises(CyberplayerError, match="trial 0 has 1202 rows"):
        read_trajectories(path)
    row = lines[2].split(",")
    row[1] = "0.09"  # one agent's row at another time than the others' of that sample
    path.write_text(lines[0] + lines[1] + ",".join(row) + "".join(lines[3:9]))
    with pytest.raises(CyberplayerError, match="time base"):
        read_trajectories(path)


# ------------------------------------------------------------------ the server


@contextlib.contextmanager
def _server(config: LiveConfig, **guard: Any) -> Iterator[ServerThread]:
    app = create_app(config)
    if guard:
        app.state.guard = ConnectionGuard(**guard)
    with ServerThread(app) as srv:
        yield srv


@contextlib.contextmanager
def _log_records() -> Iterator[list[logging.LogRecord]]:
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = records.append  # type: ignore[method-assign]
    names = ("uvicorn.error", "asyncio", "cyberplayer.app.live")
    for n in names:
        logging.getLogger(n).addHandler(handler)
    try:
        yield records
    finally:
        for n in names:
            logging.getLogger(n).removeHandler(handler)


def _closed_after(sock: socket.socket, limit: float) -> float:
    """Seconds until the server closes ``sock`` (at most ``limit``)."""
    t0 = time.monotonic()
    sock.settimeout(limit)
    try:
        while sock.recv(1024):
            pass
    except (ConnectionResetError, TimeoutError):
        pass
    return time.monotonic() - t0


def _raw(srv: ServerThread, data: bytes = b"") -> socket.socket:
    s = socket.create_connection((srv.host, srv.port))
    if data:
        s.sendall(data)
    return s


async def _close_of(url: str, **kw: Any) -> tuple[int | None, str | None]:
    async with connect(url, **kw) as ws:
        with contextlib.suppress(ConnectionClosed):
            async with asyncio.timeout(5):
                async for _ in ws:
                    pass
        return ws.close_code, ws.close_reason


def test_idle_slow_and_surplus_connections_are_closed(policy_free_config: LiveConfig) -> None:
    with _server(policy_free_config, timeout_s=0.6, per_ip=4, total=50) as srv:
        room = srv.app.state.room
        idle = _raw(srv)
        assert 0.4 < _closed_after(idle, 5) < 3  # nothing sent: closed at the deadline
        slow = _raw(srv, b"GET / HTTP/1.1\r\nHo")  # headers that never end
        assert 0.4 < _closed_after(slow, 5) < 3
        held = [_raw(srv) for _ in range(4)]
        time.sleep(0.1)
        extra = _raw(srv)  # a fifth from the same address: the oldest is closed now
        assert _closed_after(held[0], 2) < 0.5
        url = f"ws://{srv.host}:{srv.port}/ws/{room.id}?seat=0&token={room.tokens[0]}"

        async def join_and_stay() -> str:
            async with connect(url) as ws:
                welcome = json.loads(await ws.recv())
                t_end = time.monotonic() + 1.2  # past the deadline: an authenticated seat stays
                while time.monotonic() < t_end:
                    await ws.recv()
                await ws.send(json.dumps({"x": 0.1}))
                assert json.loads(await ws.recv())["players"]
                return str(welcome["type"])

        assert asyncio.run(join_and_stay()) == "welcome"  # a new participant gets in
        for s in [idle, slow, extra, *held]:
            s.close()
        assert srv.app.state.guard.closed["per_ip"] >= 1


@pytest.fixture
def policy_free_config() -> LiveConfig:
    return LiveConfig(humans=2, cp=0, vt=1, duration_s=30.0, countdown_s=0.1, auto_start=False)


def test_bad_seats_numbers_and_origins_get_a_clean_answer(policy_free_config: LiveConfig) -> None:
    from dataclasses import replace

    config = replace(policy_free_config, allow_origins=("http://lab.example:8000",))
    with _log_records() as records, _server(config) as srv:
        room = srv.app.state.room
        base = f"ws://{srv.host}:{srv.port}/ws/{room.id}"
        tok = room.tokens[0]

        async def scenario() -> dict[str, Any]:
            out: dict[str, Any] = {}
            refusal = (1008, "unknown room or seat, or wrong token")
            out["seat_sup2"] = await _close_of(f"{base}?seat=%C2%B2&token={tok}")
            out["seat_long"] = await _close_of(f"{base}?seat={'1' * 5000}&token={tok}")
            out["origin"] = await _close_of(
                f"{base}?seat=0&token={tok}", origin="http://evil.example"
            )
            async with connect(
                f"{base}?seat=0&token={tok}", origin="http://lab.example:8000"
            ) as ws:
                assert json.loads(await ws.recv())["type"] == "welcome"
                await ws.send('{"x": 1' + "0" * 400 + "}")  # 407 bytes: an OverflowError
                await ws.send('{"x": NaN}')
                await ws.send('{"x": -1' + "0" * 900 + "}")
                await ws.send(json.dumps({"x": 0.25}))
                async with asyncio.timeout(5):
                    while True:  # the seat plays on: its dot takes the good message
                        m = json.loads(await ws.recv())
                        if m.get("players") and m["players"][0]["x"] == 0.25:
                            break
            out["refusal"] = refusal
            return out

        out = asyncio.run(scenario())
        stats = room.stats()
        rebound = _raw(
            srv,
            f"GET /play/{room.id} HTTP/1.1\r\nHost: evil.example:{srv.port}\r\n"
            "Connection: close\r\n\r\n".encode(),
        )
        out["host"] = b"".join(iter(lambda: rebound.recv(4096), b""))
        rebound.close()
    assert out["seat_sup2"] == out["seat_long"] == out["refusal"]
    assert out["origin"] == (1008, "origin not allowed")
    assert out["host"].startswith(b"HTTP/1.1 400") and out["host"].endswith(b"host not allowed")
    assert stats["input"]["0"]["malformed"] == 3
    assert not [r for r in records if r.exc_info], [r.getMessage() for r in records]


def test_experimenter_messages_are_rate_limited(policy_free_config: LiveConfig) -> None:
    with _server(policy_free_config) as srv:
        room = srv.app.state.room
        url = (
            f"ws://{srv.host}:{srv.port}/ws/{room.id}/experimenter?token={room.experimenter_token}"
        )

        async def replies(ws: Any, until: str) -> list[dict[str, Any]]:
            out: list[dict[str, Any]] = []
            with contextlib.suppress(ConnectionClosed):
                async with asyncio.timeout(5):
                    async for raw in ws:
                        m = json.loads(raw)
                        if m.get("type") in ("start", "error"):
                            out.append(m)
                            if m["type"] == until:
                                return out
            return out

        async def scenario() -> tuple[list[dict[str, Any]], list[dict[str, Any]], int | None]:
            async with connect(url) as ws:
                assert json.loads(await ws.recv())["type"] == "welcome"
                await ws.send('{"type": "start", "n": 1' + "0" * 400 + "}")  # parsed safely
                for _ in range(19):
                    await ws.send(json.dumps({"type": "start"}))
                first = await replies(ws, until="error")
                await asyncio.sleep(1.0)
                with contextlib.suppress(ConnectionClosed):
                    for _ in range(1000):
                        await ws.send(json.dumps({"type": "start"}))
                await replies(ws, until="close")
                return first, [], ws.close_code

        first, _, code = asyncio.run(scenario())
    starts = [m for m in first if m["type"] == "start"]
    assert len(starts) == 10 and sum(m["ok"] for m in starts) == 1  # 10 a second
    assert all("can start only after" in m["reason"] for m in starts if not m["ok"])
    assert first[-1]["type"] == "error" and "over 10 messages/s" in first[-1]["reason"]
    assert code == 1008  # 1,000 messages in well under a second: closed


# ------------------------------------------------------------------ full disk


async def _watch_recording_fail(srv: ServerThread) -> dict[str, Any]:
    room = srv.app.state.room
    url = f"ws://{srv.host}:{srv.port}/ws/{room.id}/experimenter?token={room.experimenter_token}"
    out: dict[str, Any] = {}
    async with connect(url) as ws:
        async with asyncio.timeout(20):
            while "end" not in out:
                m = json.loads(await ws.recv())
                if m.get("type") in ("error", "end"):
                    out[m["type"]] = m
                if m.get("type") == "welcome" and m["recording_error"]:  # it failed already
                    out["error"] = {"recording": False, "reason": m["recording_error"]}
            await ws.send(json.dumps({"type": "start"}))
            while "start" not in out:
                m = json.loads(await ws.recv())
                if m.get("type") == "start":
                    out["start"] = m
    return out


def _check_failed_recording(out: dict[str, Any], rec: Path, srv_config: LiveConfig) -> None:
    assert out["error"]["recording"] is False and "No space left" in out["error"]["reason"]
    notes = out["end"]["summary"]["notes"]
    assert any("recording stopped" in n for n in notes)
    assert out["start"]["ok"] is False and "recording stopped" in out["start"]["reason"]
    text = (rec / "trajectories.csv").read_text()
    assert text.endswith("\n")
    traj = read_trajectories(rec / "trajectories.csv")  # what was written stays readable
    players = srv_config.humans + srv_config.cp + srv_config.vt
    assert traj["x"].shape[:2] == (1, players) and 0 < traj["x"].shape[2] < n_steps(30.0)
    assert json.loads((rec / "meta.json").read_text())["config"]["vt"] == srv_config.vt


def test_a_full_disk_ends_the_trial_cleanly_simulated(tmp_path, monkeypatch) -> None:
    # ENOSPC simulated: os.write of the recorder writes part of its data, then fails.
    rec = tmp_path / "rec"
    calls = {"n": 0}
    real_write = os.write

    def write(fd: int, data: Any) -> int:
        calls["n"] += 1
        if calls["n"] == 6:
            return real_write(fd, bytes(data[: len(data) // 3]))  # a torn row
        if calls["n"] > 6:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(fd, data)

    monkeypatch.setattr(record_module.Recorder, "_write_some", staticmethod(write))
    config = LiveConfig(humans=0, cp=0, vt=2, duration_s=30.0, countdown_s=0.1, record=rec)
    with _log_records() as records, ServerThread(create_app(config)) as srv:
        out = asyncio.run(_watch_recording_fail(srv))
    _check_failed_recording(out, rec, config)
    assert json.loads((rec / "summary.json").read_text())["trials"][0]["notes"]
    assert not [r for r in records if r.exc_info]
    assert sum("recording stopped" in r.getMessage() for r in records) == 1


def test_a_full_disk_ends_the_trial_cleanly_on_a_small_tmpfs(tmp_path) -> None:
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if (
        os.geteuid() != 0
        or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True
        ).returncode
    ):
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        rec = mnt / "rec"
        config = LiveConfig(humans=0, cp=0, vt=6, duration_s=30.0, countdown_s=0.1, record=rec)
        app = create_app(config)  # meta.json written; now fill the disk but for ~6 KiB
        st = os.statvfs(mnt)
        (mnt / "filler").write_bytes(b"\0" * max(0, st.f_bavail * st.f_frsize - 6 * 1024))
        with ServerThread(app) as srv:
            out = asyncio.run(_watch_recording_fail(srv))
        _check_failed_recording(out, rec, config)
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


# ------------------------------------------------------------- serve refusals


def test_serve_refuses_huge_rooms_and_bad_origins_in_one_line(cli) -> None:
    for argv, words in (
        (["--humans", "100000"], "--humans must be at most 64"),
        (["--humans", "40", "--vt", "40"], "at most 64 players"),
        (["--duration", "1e7"], "GiB of memory"),
        (["--allow-origin", "ftp://lab"], "--allow-origin must look like"),
    ):
        res = cli("serve", "--port", "0", *argv)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert res.stderr.startswith("error: ") and words in res.stderr


def test_serve_refuses_a_model_with_a_negative_signature_lead(tmp_path, entry_point) -> None:
    import itertools

    from cyberplayer.learn.model_io import save_model
    from cyberplayer.policy import MLPPolicy

    rng = np.random.default_rng(1)
    sizes = [13, 16, 9]
    meta = {"signature_lead": -3, "config": {}}
    pol = MLPPolicy(
        [rng.normal(0, 0.3, (b, a)) for a, b in itertools.pairwise(sizes)],
        [np.zeros(b) for b in sizes[1:]],
        max_neighbours=3,
        signature_inputs=1,
        metadata=meta,
    )
    save_model(tmp_path / "model.pt", pol, meta)
    res = entry_point("serve", "--port", "0", "--model", tmp_path / "model.pt", timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "signature_lead" in res.stderr and "-3" in res.stderr
