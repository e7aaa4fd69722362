"""The live server's bad inputs and exits: a frame that is not UTF-8, a participant who
reconnects thousands of times, Ctrl-C pressed twice (``cyberplayer serve`` as a real
subprocess)."""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("websockets")

from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from cyberplayer.app.live.game import LiveConfig
from cyberplayer.app.live.room import EVENTS_FIRST, EVENTS_LAST, Room
from cyberplayer.app.live.server import ServerThread, create_app


def _config(record: Path | None = None) -> LiveConfig:
    return LiveConfig(humans=1, cp=0, vt=1, topology="complete", record=record, seed=1)


async def _send_invalid_utf8(url: str) -> int | None:
    async with connect(url) as ws:
        await ws.recv()  # the welcome
        await ws.send(b"\xff\xfe{", text=True)  # a text frame whose bytes are not UTF-8
        try:
            async with asyncio.timeout(5):
                async for _ in ws:
                    pass
        except ConnectionClosed:
            pass
        return ws.close_code


def test_a_frame_that_is_not_utf8_is_closed_with_1007_and_one_log_line(capfd) -> None:
    with ServerThread(create_app(_config())) as srv:
        room = srv.app.state.room
        seat = room.game.humans[0]
        url = f"ws://{srv.host}:{srv.port}/ws/{room.id}?seat={seat}&token={room.tokens[seat]}"
        code = asyncio.run(_send_invalid_utf8(url))
        time.sleep(0.2)
    assert code == 1007
    err = capfd.readouterr().err
    assert "Traceback" not in err, err
    utf8 = [line for line in err.splitlines() if "UTF-8" in line]
    assert len(utf8) == 1 and "closed the WebSocket of 127.0.0.1:" in utf8[0], err
    assert utf8[0].endswith("(1007): a text message that is not UTF-8"), err


def test_reconnects_do_not_grow_meta_json_without_bound(tmp_path) -> None:
    room = Room(_config(tmp_path / "rec"))
    seat = room.game.humans[0]
    sizes = {}
    for n in range(1, 1501):  # 1,500 reconnects: 3,000 connection events
        client = object()  # the room keeps the client as it is, compares it by identity
        room.attach(seat, client)  # type: ignore[arg-type]
        room.detach(seat, client)  # type: ignore[arg-type]
        if n in (250, 1500):
            assert room.recorder is not None
            room.recorder.write_meta(room.meta())
            sizes[n] = (tmp_path / "rec" / "meta.json").stat().st_size
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    events = meta["connections"]
    assert len(events) == EVENTS_FIRST + EVENTS_LAST
    assert meta["connections_omitted"] == 3000 - EVENTS_FIRST - EVENTS_LAST
    assert [e["event"] for e in events[:2]] == ["connect", "disconnect"]  # the first kept
    times = [e["server_time"] for e in events]
    assert times == sorted(times)
    # counted, every one (the seat's input statistics)
    assert meta["input"][str(seat)]["connects"] == 1500
    # from 250 to 1,500 reconnects the file grows by the digits of the counts and of the
    # kept events' times alone (unbounded, 1,250 reconnects would add about 700 KB)
    assert sizes[1500] - sizes[250] < 1_000, sizes
    assert sizes[1500] < 100_000


def test_serve_stopped_by_ctrl_c_twice_prints_one_line(tmp_path) -> None:
    rec = tmp_path / "rec"
    argv = ["serve", "--port", "0", "--humans", "1", "--cp", "0", "--vt", "1"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "cyberplayer", *argv, "--record", str(rec)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if "Ctrl-C" in line:
                break
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        time.sleep(0.02)  # while the server stops: uvicorn's "force quit"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert err.splitlines() == ["interrupted"], err
    meta = json.loads((rec / "meta.json").read_text())  # the room was stopped: complete
    assert meta["command"] == "serve"
