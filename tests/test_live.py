"""The live server driven by real WebSocket clients (uvicorn in a thread, free ports)."""

from __future__ import annotations

import asyncio
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
websockets = pytest.importorskip("websockets")


from websockets.asyncio.client import connect  # noqa: E402
from websockets.exceptions import ConnectionClosed  # noqa: E402

import cyberplayer  # noqa: E402
from cyberplayer.app.live.game import LiveConfig, LiveGame, parse_position  # noqa: E402
from cyberplayer.app.live.server import ServerThread, create_app  # noqa: E402
from cyberplayer.core.constants import DT, n_steps  # noqa: E402
from cyberplayer.core.errors import CyberplayerError  # noqa: E402
from cyberplayer.io.files import read_trajectories  # noqa: E402
from cyberplayer.policy import MLPPolicy  # noqa: E402


@pytest.fixture(scope="module")
def policy() -> Any:
    path = cyberplayer.pretrained_policy_path()
    if path.is_file():
        return cyberplayer.load_policy(path)
    rng = np.random.default_rng(0)
    sizes = [12, 16, 9]
    return MLPPolicy(
        [rng.normal(0, 0.3, (b, a)) for a, b in itertools.pairwise(sizes)],
        [np.zeros(b) for b in sizes[1:]],
        max_neighbours=3,
    )


def ws_url(srv: ServerThread, seat: int | None, token: str | None, room: str | None = None) -> str:
    r = srv.app.state.room
    q = []
    if seat is not None:
        q.append(f"seat={seat}")
    if token is not None:
        q.append(f"token={token}")
    return f"ws://{srv.host}:{srv.port}/ws/{room or r.id}?{'&'.join(q)}"


def exp_url(srv: ServerThread, token: str) -> str:
    return f"ws://{srv.host}:{srv.port}/ws/{srv.app.state.room.id}/experimenter?token={token}"


async def refused(url: str) -> int | None:
    """Close code of a connection the server should refuse (bounded wait)."""
    async with connect(url) as ws:
        try:
            async with asyncio.timeout(5):
                async for _ in ws:
                    pass
        except ConnectionClosed:
            pass
        return ws.close_code


# ------------------------------------------------------------------ pure logic


def test_parse_position() -> None:
    assert parse_position({"x": 0.25}) == (0.25, False)
    assert parse_position({"x": -7}) == (-0.5, True)
    for bad in ({"x": "0.1"}, {"x": True}, {"x": None}, {"y": 0}, [0.1], 3, {"x": math.inf}):
        assert parse_position(bad) == (None, False)


def test_game_closed_loop_and_takeover(policy: Any) -> None:
    g = LiveGame(LiveConfig(humans=2, cp=1, vt=1, duration_s=3.0), policy)
    assert [s.kind for s in g.seats] == ["human", "human", "cp", "vt"]
    assert g.neighbours[0] == [1, 2, 3]  # complete graph
    g.set_connected(0, True)
    xs = []
    while not g.done:
        x0 = 0.2 * math.sin(2 * math.pi * 0.5 * g.k * DT)
        g.set_input(0, x0)
        g.step()
        xs.append(g.x.copy())
        assert g.x[0] == pytest.approx(x0)
    x = np.array(xs)
    assert g.k == n_steps(3.0) - 1
    assert np.all(np.abs(x) <= 0.5)
    # Seat 1 never connected: its stand-in VT moved it; the CP and VT moved too.
    assert g.controller(1) == "vt" and np.ptp(x[:, 1]) > 0
    assert np.ptp(x[:, 2]) > 0 and np.ptp(x[:, 3]) > 0


def test_config_errors(policy: Any) -> None:
    with pytest.raises(CyberplayerError):
        LiveConfig(humans=1, cp=0, vt=0).validate()
    with pytest.raises(CyberplayerError):
        LiveConfig(topology="custom").validate()
    with pytest.raises(CyberplayerError, match="neighbour slots"):
        LiveGame(LiveConfig(humans=5, cp=1, vt=0, topology="complete"), policy)


def test_serve_cli_bad_input(tmp_path: Path) -> None:
    import argparse

    from cyberplayer.app.live.cli import add_serve_parser, config_from_args

    parser = argparse.ArgumentParser()
    add_serve_parser(parser.add_subparsers(dest="command"), argparse.ArgumentParser)
    ok = parser.parse_args(["serve", "--humans", "2", "--duration", "5"])
    assert ok.func is not None and config_from_args(ok).humans == 2
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(SystemExit):  # a choice of the parser: one argparse line, exit 2
        parser.parse_args(["serve", "--topology", "nope"])
    for argv in (
        ["serve", "--humans", "1", "--cp", "0", "--vt", "0"],
        ["serve", "--record", str(tmp_path / "full")],
        ["serve", "--model", str(tmp_path / "missing.pt")],
        ["serve", "--host", "not a host"],
        ["serve", "--duration", "0"],
    ):
        with pytest.raises(CyberplayerError):
            config_from_args(parser.parse_args(argv))


# ---------------------------------------------------------------- the server


async def _play_game(srv: ServerThread, rec: Path) -> dict[str, Any]:
    room = srv.app.state.room
    tok = room.tokens
    out: dict[str, Any] = {"ticks0": [], "controllers1": set(), "ends": {}}

    # Refused connections: close code 1008, the room is not affected.
    out["refused"] = [
        await refused(ws_url(srv, 0, "wrong")),
        await refused(ws_url(srv, 0, None)),
        await refused(ws_url(srv, 2, tok[0])),  # a CP seat
        await refused(ws_url(srv, 9, tok[0])),
        await refused(ws_url(srv, 0, tok[0], room="nope")),
        await refused(ws_url(srv, 1, tok[0])),  # another seat's token
        await refused(exp_url(srv, "wrong")),
    ]

    async def human0() -> None:
        async with connect(ws_url(srv, 0, tok[0])) as ws:
            welcome = json.loads(await ws.recv())
            assert welcome["type"] == "welcome" and welcome["seat"] == 0
            await ws.send("not json")
            await ws.send(json.dumps({"x": "left"}))
            await ws.send(json.dumps({"x": 5.0}))  # clipped to 0.5
            async with asyncio.timeout(30):
                while True:
                    m = json.loads(await ws.recv())
                    if m.get("type") == "end":
                        out["ends"][0] = m["summary"]
                        return
                    out["ticks0"].append(m)
                    if m["phase"] == "running":
                        await ws.send(json.dumps({"x": 0.3 * math.sin(2 * math.pi * 0.7 * m["t"])}))

    async def human1() -> None:
        async with connect(ws_url(srv, 1, tok[1])) as ws:
            async with asyncio.timeout(30):
                while True:
                    m = json.loads(await ws.recv())
                    if m.get("phase") == "running" and m["t"] > 0.8:
                        break
                    if m.get("phase") == "running":
                        await ws.send(json.dumps({"x": -0.2}))
                # An oversized message: this client is dropped (1009), the game goes on.
                await ws.send(json.dumps({"x": 0.1, "pad": "a" * 2000}))
                with pytest.raises(ConnectionClosed):
                    while True:
                        await ws.recv()
                out["oversized_close"] = ws.close_code
        await asyncio.sleep(0.6)  # a VT plays seat 1 meanwhile
        out["rows_mid_game"] = (rec / "trajectories.csv").read_text().count("\n")
        async with connect(ws_url(srv, 1, tok[1])) as ws:  # reconnect with the same token
            async with asyncio.timeout(30):
                while True:
                    m = json.loads(await ws.recv())
                    if m.get("type") == "end":
                        out["ends"][1] = m["summary"]
                        return
                    if m.get("phase") == "running":
                        await ws.send(json.dumps({"x": 0.25 * math.cos(4 * m["t"])}))

    async def experimenter() -> None:
        async with connect(exp_url(srv, room.experimenter_token)) as ws:
            async with asyncio.timeout(30):
                while True:
                    m = json.loads(await ws.recv())
                    if m.get("type") == "state" and m["phase"] == "running":
                        out["controllers1"].add(m["players"][1]["controller"])
                    if m.get("type") == "end":
                        out["exp_summary"] = m["summary"]
                        return

    await asyncio.gather(human0(), human1(), experimenter())
    return out


def test_game_over_websockets(tmp_path: Path, policy: Any, codebook: Any) -> None:
    rec = tmp_path / "rec"
    config = LiveConfig(
        humans=2,
        cp=1,
        vt=1,
        topology="complete",
        duration_s=3.0,
        countdown_s=0.3,
        record=rec,
        seed=1,
        labels=True,
    )
    with ServerThread(create_app(config, policy=policy)) as srv:
        out = asyncio.run(_play_game(srv, rec))
        stats = srv.app.state.room.stats()
    assert out["refused"] == [1008] * 7
    assert out["oversized_close"] == 1009
    assert out["controllers1"] == {"human", "vt"}  # taken over, then back to the person
    assert out["rows_mid_game"] > 1  # flushed while the game ran
    assert codebook(rec)["trajectories.csv"][-7:] == [  # columns.json: the live columns too
        "controller",
        "server_time",
        "client_time",
        "latency_s",
        "participant",
        "block",
        "condition",
    ]

    # Every tick: t, players = own seat and its neighbours (complete graph: all four).
    running = [m for m in out["ticks0"] if m["phase"] == "running"]
    assert len(running) >= 0.8 * n_steps(3.0)
    assert {p["seat"] for p in running[-1]["players"]} == {0, 1, 2, 3}
    assert {p["kind"] for p in running[-1]["players"]} == {"human", "cp", "vt"}
    # With labels, participants see the names the experimenter sees.
    assert {p["name"] for p in running[-1]["players"]} == {"H0", "H1", "CP0", "VT5"}
    assert all(-0.5 <= p["x"] <= 0.5 for m in running for p in m["players"])

    # End messages with the player's own figures.
    for seat in (0, 1):
        s = out["ends"][seat]
        assert s["you"]["seat"] == seat and math.isfinite(s["you"]["rms"])
    assert len(out["exp_summary"]["players"]) == 4

    # The recording: simulate's format, every sample of every player.
    traj = read_trajectories(rec / "trajectories.csv")
    assert traj["names"] == ["H0", "H1", "CP0", "VT5"]
    assert traj["x"].shape == (1, 4, n_steps(3.0))
    x0 = traj["x"][0, 0]
    assert np.ptp(x0) > 0.3  # human 0's sinusoid
    assert np.ptp(traj["x"][0, 1]) > 0.1 and np.ptp(traj["x"][0, 2]) > 0
    assert np.isfinite(traj["sigma_v"][0, 3]).all()  # the VT's signature
    meta = json.loads((rec / "meta.json").read_text())
    assert meta["config"]["n_samples"] == n_steps(3.0)
    summary = json.loads((rec / "summary.json").read_text())
    trial = summary["trials"][0]
    assert {"group_synchronization", "players"} <= trial.keys()
    for p in trial["players"]:
        assert {"rms", "lag_s", "K"} <= p.keys()
    inp = trial["input"]["0"]
    assert inp["malformed"] == 2 and inp["clipped"] == 1
    assert trial["input"]["1"]["oversized"] == 1 and trial["input"]["1"]["connects"] == 2
    assert stats["ticks"] > n_steps(3.0)


async def _flood(srv: ServerThread) -> dict[str, Any]:
    room = srv.app.state.room
    out: dict[str, Any] = {"ticks1": 0}

    async def flooder() -> None:
        async with connect(ws_url(srv, 0, room.tokens[0])) as ws:
            async with asyncio.timeout(30):
                while json.loads(await ws.recv()).get("phase") != "running":
                    pass
                try:
                    for i in range(3000):
                        await ws.send(json.dumps({"x": 0.4 * math.sin(i / 20)}))
                    async for _ in ws:
                        pass
                except ConnectionClosed:
                    pass
                out["flood_close"] = ws.close_code

    async def calm() -> None:
        async with connect(ws_url(srv, 1, room.tokens[1])) as ws:
            async with asyncio.timeout(30):
                while True:
                    m = json.loads(await ws.recv())
                    if m.get("type") == "end":
                        return
                    if m.get("phase") == "running":
                        out["ticks1"] += 1
                        await ws.send(json.dumps({"x": 0.2 * math.sin(3 * m["t"])}))

    await asyncio.gather(flooder(), calm())
    return out


def test_flood_is_throttled(tmp_path: Path, policy: Any) -> None:
    rec = tmp_path / "rec"
    config = LiveConfig(
        humans=2, cp=0, vt=1, topology="complete", duration_s=3.0, countdown_s=0.2, record=rec
    )
    with ServerThread(create_app(config, policy=policy)) as srv:
        out = asyncio.run(_flood(srv))
        stats = srv.app.state.room.stats()
    assert out["flood_close"] == 1008
    assert stats["input"]["0"]["throttled"] > 0
    assert out["ticks1"] >= 0.8 * n_steps(3.0)  # the other client was not affected
    traj = read_trajectories(rec / "trajectories.csv")
    assert traj["x"].shape == (1, 3, n_steps(3.0))
    assert np.ptp(traj["x"][0, 1]) > 0.2


async def _two_trials(srv: ServerThread) -> list[int]:
    room = srv.app.state.room
    async with connect(exp_url(srv, room.experimenter_token)) as ws:
        ends: list[int] = []
        await ws.send(json.dumps({"type": "start"}))
        async with asyncio.timeout(30):
            while len(ends) < 2:
                m = json.loads(await ws.recv())
                if m.get("type") == "end":
                    ends.append(m["summary"]["trial"])
                    if len(ends) == 1:
                        await ws.send(json.dumps({"type": "start"}))
        return ends


def test_experimenter_starts_trials(tmp_path: Path, policy: Any) -> None:
    rec = tmp_path / "rec"
    config = LiveConfig(
        humans=1, cp=1, vt=1, duration_s=1.5, countdown_s=0.1, record=rec, auto_start=False
    )
    with ServerThread(create_app(config, policy=policy)) as srv:
        assert asyncio.run(_two_trials(srv)) == [0, 1]
    traj = read_trajectories(rec / "trajectories.csv")
    assert traj["x"].shape == (2, 3, n_steps(1.5))
    assert len(json.loads((rec / "summary.json").read_text())["trials"]) == 2


def test_signature_driven_cp_gets_its_own_signature_input() -> None:
    # A policy with one signature input: the live game appends the CP's own draw of its
    # target's signature (seen `signature_lead` samples ahead) to the 4N observation.
    rng = np.random.default_rng(1)
    sizes = [13, 16, 9]
    pol = MLPPolicy(
        [rng.normal(0, 0.3, (b, a)) for a, b in itertools.pairwise(sizes)],
        [np.zeros(b) for b in sizes[1:]],
        max_neighbours=3,
        signature_inputs=1,
        metadata={"signature_lead": 2, "config": {}},
    )
    g = LiveGame(LiveConfig(humans=1, cp=1, vt=1, duration_s=6.0), pol)
    assert g.cp_sigma is not None and g.cp_sigma.shape == (1, n_steps(6.0))
    # A velocity signal of VT4's signature model (built-in: sd about 0.4 units/s).
    assert 0.1 < g.cp_sigma.std() < 1.0
    cp = next(i for i, s in enumerate(g.seats) if s.kind == "cp")
    xs = []
    while not g.done:
        g.step()  # a 4N observation would be refused by this 13-input policy
        xs.append(g.x[cp])
    assert np.ptp(xs) > 0.01 and np.isfinite(xs).all()


def test_a_cp_trained_on_a_person_plays_with_that_persons_signature_after_a_move(
    tmp_path, person_signature
):
    import hashlib
    import shutil

    from cyberplayer.game.signature import load as load_signature
    from cyberplayer.learn.model_io import save_model, trained_target_signature

    first = tmp_path / "first"
    first.mkdir()
    sig_path = person_signature(first / "person.npz")
    rng = np.random.default_rng(1)
    sizes = [13, 16, 9]
    sha = hashlib.sha256(sig_path.read_bytes()).hexdigest()
    meta = {
        "signature_lead": 1,
        "config": {"target_signature": str(sig_path)},
        "target_signature_sha256": sha,
    }
    pol = MLPPolicy(
        [rng.normal(0, 0.3, (b, a)) for a, b in itertools.pairwise(sizes)],
        [np.zeros(b) for b in sizes[1:]],
        max_neighbours=3,
        signature_inputs=1,
        metadata=meta,
    )
    # The emulate layout, moved elsewhere: DIR/signature.npz beside DIR/model.pt.
    moved = tmp_path / "moved"
    moved.mkdir()
    save_model(moved / "model.pt", pol, meta)
    shutil.copyfile(sig_path, moved / "signature.npz")
    shutil.rmtree(first)
    found = trained_target_signature(meta, moved / "model.pt")
    want = load_signature(moved / "signature.npz")
    np.testing.assert_array_equal(
        found.generate(6.0, np.random.default_rng(3))[1],
        want.generate(6.0, np.random.default_rng(3))[1],
    )
    loaded = cyberplayer.load_policy(moved / "model.pt")
    assert loaded.metadata["target_signature_sha256"] == sha
    assert trained_target_signature(loaded.metadata, moved / "model.pt") is not None
    g = LiveGame(LiveConfig(humans=1, cp=1, vt=1, duration_s=6.0, model=moved / "model.pt"), loaded)
    assert g.cp_sigma is not None and g.cp_sigma.shape == (1, n_steps(6.0))
    # Another file of that name (other content) is not taken for it.
    person_signature(tmp_path / "other.npz")
    shutil.copyfile(tmp_path / "other.npz", moved / "signature.npz")
    with pytest.raises(CyberplayerError, match="not there any more"):
        trained_target_signature(meta, moved / "model.pt")
    # A CP of the built-in target needs no file.
    assert trained_target_signature({"config": {}}, moved / "model.pt") is None


def test_serve_uses_the_closed_loop_cp_by_default() -> None:
    from cyberplayer.app.live.server import load_policy_for

    p = load_policy_for(LiveConfig())
    assert p is not None and p.metadata["config"]["mode"] == "closed_loop"
