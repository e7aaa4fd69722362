"""A live room's tick, pinned: the same positions, frames and recording as before its cost
was cut (session 18), and the parts of the cheaper tick against the plain computations.

The expected hashes were computed from the code before the change (commit b4eecc8) by
:func:`play_room` itself (on an AMD EPYC with AVX2, where ``benchmarks/golden.py --check
benchmarks/golden-avx2.json`` gives 11 of 11 identical); they are
of the recording's text (``%.7g``) and of the frames (positions rounded to 5 decimals), as
the golden check's live hash is, so they do not depend on the last bit of a float.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import cyberplayer
from cyberplayer.app.live.game import LiveConfig
from cyberplayer.app.live.record import Recorder
from cyberplayer.app.live.room import PING, SEND_QUEUE, Client, Room
from cyberplayer.core.constants import DT, X_MAX, X_MIN
from cyberplayer.game import engine
from cyberplayer.game.hkb import rk4_step
from cyberplayer.game.optimal_control import VTParams, optimal_control_step
from cyberplayer.game.presets import paper_vt
from cyberplayer.io.files import csv_rows

#: SHA-256 of :func:`play_room`'s recording (clock columns dropped; the same with and
#: without labels) and of its frames, blinded and with labels, from the code before
#: session 18's change.
RECORDING = "61730d6f557ffce6c066e47c17fdb4c5e7aed0d1aa8f1cef4bd08d9b9fc49a89"
FRAMES = {
    False: "2533313efca697166d481c08e2845edd0d9a4cce817999f87f4cf3f217a50a53",
    True: "36b0bf7cbd8e3ceb89d6d36f0b91fe86065c94444afaa1193af37f1f6ca051ea",
}


class Frames(Client):
    """A client that keeps every frame pushed to it (no socket)."""

    def __init__(self, stats: Any, clock: Any) -> None:
        super().__init__(None, stats, clock)  # type: ignore[arg-type]
        self.frames: list[str] = []

    def push(self, text: str | None) -> None:
        if text is not None and text != PING:
            self.frames.append(text)


def play_room(tmp: Path, labels: bool) -> tuple[str, str]:
    """4 people (seat 1 away from tick 40 to 70) + the shipped CP + VT5 on a ring, a 3 s
    trial of 130 ticks; returns the recording without its clock columns and the frames
    with the server's time stamp masked."""
    policy = cyberplayer.load_policy(cyberplayer.pretrained_policy_path("closed_loop"))

    async def main() -> list[Frames]:
        config = LiveConfig(
            humans=4,
            cp=1,
            vt=1,
            topology="ring",
            duration_s=3.0,
            countdown_s=0.0,
            seed=5,
            record=tmp / "r",
            room="r",
            auto_start=False,
            participants=("A", "B", "C", "D"),
            labels=labels,
        )
        room = Room(config, policy)
        g = room.game
        room.aliases = [101 + i for i in range(g.n)]
        clients = {s: Frames(g.stats[s], room.server_now) for s in g.humans}
        for s, c in clients.items():
            room.attach(s, c)
        assert room.request_start() is None
        loop = asyncio.get_running_loop()
        for k in range(130):
            if k == 40:
                room.detach(1, clients[1])
            if k == 70:
                room.attach(1, clients[1])
            for s in g.humans:
                g.set_input(s, 0.3 * math.sin(0.05 * k + s) + (0.4 if k == 90 and s == 2 else 0))
            room.tick(loop.time())
        if room._summary_task is not None:
            await room._summary_task
        assert room.recorder is not None
        room.recorder.close()
        return list(clients.values())

    clients = asyncio.run(main())
    lines = (tmp / "r" / "trajectories.csv").read_text().splitlines()
    head = lines[0].split(",")
    drop = {head.index(c) for c in ("server_time", "client_time", "latency_s")}
    rec = "".join(
        ",".join(c for i, c in enumerate(line.split(",")) if i not in drop) + "\n" for line in lines
    )
    frames = "".join(
        re.sub(r'"ts": [0-9.]+', '"ts": X', f) + "\n"
        for c in clients
        for f in c.frames
        if json.loads(f).get("type") is None
    )
    return rec, frames


@pytest.mark.parametrize("labels", [False, True], ids=["blinded", "labels"])
def test_a_room_plays_records_and_sends_what_it_did_before(tmp_path: Path, labels: bool) -> None:
    rec, frames = play_room(tmp_path, labels)
    assert rec.count("\n") == 1 + 6 * 105  # the header, 6 players x the trial's samples
    assert frames.count("\n") == 4 * 130 - 30  # seat 1 away for 30 ticks
    assert hashlib.sha256(rec.encode()).hexdigest() == RECORDING
    assert hashlib.sha256(frames.encode()).hexdigest() == FRAMES[labels]


def test_the_step_is_the_solver_and_rk4_of_its_rows_bit_for_bit() -> None:
    # A group of 6: seats 0, 1 people (seat 1 away: its stand-in VT plays it), 2-3 CPs,
    # 4-5 VTs; two groups at once with their own graphs. engine.step against the solver
    # and the RK4 step called on the rows alone.
    rng = np.random.default_rng(3)
    B, n = 2, 6
    params = VTParams.stack([paper_vt(k).params for k in (4, 4, 4, 4, 5, 7)])
    x = rng.uniform(-0.4, 0.4, (B, n))
    v = rng.uniform(-1, 1, (B, n))
    graph = rng.random((B, n, n)) < 0.6
    graph |= graph.transpose(0, 2, 1)
    graph[:, np.arange(n), np.arange(n)] = False
    graph[:, 0, 1:] = graph[:, 1:, 0] = True  # connected
    W = graph / graph.sum(axis=2, keepdims=True)
    sig = rng.uniform(-0.5, 0.5, (B, n))
    vt = np.array([False, True, False, False, True, True])
    cp = np.array([2, 3])
    u = rng.uniform(-3, 3, (B, 2))
    got = engine.step(x, v, W, sig, params, vt=vt, cp=cp, cp_accel=u, on_failure="hold")
    np.testing.assert_allclose(got.mean_x, np.einsum("bij,bj->bi", W, x), rtol=0, atol=1e-15)
    np.testing.assert_allclose(got.mean_v, np.einsum("bij,bj->bi", W, v), rtol=0, atol=1e-15)
    rows = np.flatnonzero(vt)
    xv, vv = optimal_control_step(
        x[:, rows],
        v[:, rows],
        got.mean_x[:, rows] + DT * got.mean_v[:, rows],
        got.mean_v[:, rows],
        sig[:, rows],
        params.take(rows),
    )
    want_x, want_v = x.copy(), v.copy()
    want_x[:, rows], want_v[:, rows] = np.clip(xv, X_MIN, X_MAX), vv
    p = params.take(cp)
    cx, cv = rk4_step(
        x[:, cp], v[:, cp], u, omega=p.omega, alpha=p.alpha, beta=p.beta, gamma=p.gamma
    )
    want_x[:, cp], want_v[:, cp] = np.clip(cx, X_MIN, X_MAX), cv
    assert np.array_equal(got.x, want_x) and np.array_equal(got.v, want_v)
    assert not got.failed.any()
    # The parameter rows are computed once per object and rows.
    assert params.kernel_rows(rows, (B, n)) is params.kernel_rows(rows.copy(), (B, n))


def test_a_client_drops_its_oldest_frames_and_sends_the_rest_in_order() -> None:
    async def main() -> tuple[list[str | None], int]:
        sent: list[str | None] = []

        class Socket:
            async def send_text(self, text: str) -> None:
                sent.append(text)

        client = Client(Socket())  # type: ignore[arg-type]
        for k in range(SEND_QUEUE + 3):  # 3 too many before the sender runs
            client.push(f"f{k}")
        task = asyncio.create_task(client.sender())
        await asyncio.sleep(0)
        client.push("late")  # wakes the waiting sender
        client.push(None)
        await asyncio.wait_for(task, 5)
        return sent, client.dropped_frames

    sent, dropped = asyncio.run(main())
    assert dropped == 3
    assert sent == [f"f{k}" for k in range(3, SEND_QUEUE + 3)] + ["late"]


def test_the_recording_quotes_text_cells_as_the_csv_writer_does(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "r")
    rec.sample(
        2,
        7,
        ["a,b", 'say "hi"'],
        np.array([0.125, -1e-9]),
        np.array([math.nan, 2.0]),
        np.array([math.nan, 0.5]),
        controller=["human", "vt"],
        server_time=1000.5,
        client_time=np.array([999.25, math.nan]),
        latency=np.array([0.004, math.nan]),
        participant=["P,1", ""],
        block="main",
        condition="topology=ring;duration=1",
    )
    rec.close()
    text = (tmp_path / "r" / "trajectories.csv").read_text()
    assert text.splitlines()[1:] == [
        '2,0.21,0,"a,b",0.125,,,human,1000.5000,999.2500,0.004,"P,1",main,topology=ring;duration=1',
        '2,0.21,1,"say ""hi""",-1e-09,2,0.5,vt,1000.5000,,,,main,topology=ring;duration=1',
    ]
    first = "2 0.21 0 a,b 0.125 - - human 1000.5000 999.2500 0.004 P,1 main".split()
    second = ["2", "0.21", "1", 'say "hi"', *"-1e-09 2 0.5 vt 1000.5000 - - - main".split()]
    cells = [[("" if c == "-" else c) for c in row] for row in (first, second)]
    assert (
        text.splitlines()[1:]
        == csv_rows([[*row, "topology=ring;duration=1"] for row in cells]).splitlines()
    )
