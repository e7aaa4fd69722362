"""Experiment protocols: the file format, trial orders, and two rooms on one server run by
their experimenters over WebSockets (uvicorn in a thread, 127.0.0.1)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("websockets")

from websockets.asyncio.client import connect

from cyberplayer.app.live.protocol import load_protocol
from cyberplayer.app.live.server import ServerThread, create_app
from cyberplayer.app.live.study import study_rooms
from cyberplayer.core.constants import n_steps
from cyberplayer.io.files import read_table

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "protocol.toml"

SHORT = """
name = "short"
seed = 1
countdown = 0.1
instructions = "Move with the others."
consent = "I agree."
[[rooms]]
name = "a"
participants = ["PA"]
[[rooms]]
name = "b"
[[seats]]
kind = "human"
[[seats]]
kind = "vt"
preset = 4
[[seats]]
kind = "vt"
preset = 6
[[blocks]]
order = "counterbalanced"
conditions = [
    {topology = "complete", duration = 1.2},
    {topology = "ring", duration = 1.2, visibility = "none"},
]
"""


def test_the_example_protocol_and_its_orders(tmp_path: Path) -> None:
    p = load_protocol(EXAMPLE)
    assert [r for r, _ in p.rooms] == ["group-a", "group-b"] and (p.humans, p.cp) == (2, 1)
    a, b = p.plan(0), p.plan(1)
    assert [t.block for t in a] == ["practice"] + ["main"] * 4
    main = [t.condition for t in a[1:]]
    assert [t.condition for t in b[1:]] == main[1:] + main[:1]  # a Latin square's rows
    assert a[0].last_of_block and a[0].break_s == 20.0
    text = EXAMPLE.read_text().replace('order = "counterbalanced"', 'order = "random"')
    (tmp_path / "r.toml").write_text(text)
    r = load_protocol(tmp_path / "r.toml")
    assert [t.condition for t in r.plan(0)] == [t.condition for t in r.plan(0)]  # seeded
    assert sorted(map(repr, (t.condition for t in r.plan(1)[1:]))) == sorted(map(repr, main))


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (("seed = 1", "seed = 1\ncolour = 'red'"), "unknown key 'colour'"),
        (("seed = 1", "seed = 1\nseed = 2"), "protocol file"),  # not valid TOML
        (("seed = 1", "seed = 'one'"), "seed = 'one': expected a int"),
        (('kind = "human"', 'kind = "robot"'), "kind = 'robot': choose one of human, cp, vt"),
        (("preset = 4", 'model = "missing.pt"'), "unknown key 'model'"),
        (("duration = 1.2}", "duration = -1}"), "duration = -1.0: must be > 0"),
        (("preset = 6", 'signature = "none.npz"'), "signature file 'none.npz' not found"),
        (
            ('[[seats]]\nkind = "vt"\npreset = 6', '[[seats]]\nkind = "cp"\nmodel = "no.pt"'),
            "model file 'no.pt' not found",
        ),
        (('participants = ["PA"]', 'participants = ["P A"]'), "participant id"),
    ],
)
def test_a_bad_protocol_is_refused_in_one_line(tmp_path, cli, change, words) -> None:
    path = tmp_path / "p.toml"
    assert change[0] in SHORT
    path.write_text(SHORT.replace(change[0], change[1], 1))
    res = cli("serve", "--port", "0", "--no-record", "--protocol", path)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith("error: ") and words in res.stderr, res.stderr


async def _participant(url: str, out: dict[str, Any]) -> None:
    async with connect(url) as ws:
        out["welcome"] = json.loads(await ws.recv())
        await ws.send(json.dumps({"type": "consent"}))
        async with asyncio.timeout(40):
            async for raw in ws:
                m = json.loads(raw)
                if m.get("type") in ("end", "finished"):
                    out.setdefault(m["type"], []).append(m)
                    if m["type"] == "finished":
                        return
                elif m.get("phase") == "running":
                    out.setdefault("seen", {}).setdefault(m["trial"], set()).add(len(m["players"]))
                    await ws.send(json.dumps({"x": 0.2 * (m["t"] % 1.0) - 0.1}))


async def _experimenter(url: str, log: list[Any]) -> None:
    """Next (until all planned), repeat, abort the repeat, end; logs replies and states."""
    async with connect(url) as ws:
        log.append(json.loads(await ws.recv()))

        async def reply(kind: str) -> dict[str, Any]:
            await ws.send(json.dumps({"type": kind}))
            while True:
                m = json.loads(await ws.recv())
                if m.get("type") == kind:
                    log.append(m)
                    return m

        async def until(test: Any) -> dict[str, Any]:
            while True:
                m = json.loads(await ws.recv())
                if m.get("type") == "state" and test(m):
                    log.append(m)
                    return m

        async with asyncio.timeout(40):
            await until(lambda m: m["commands"]["next"])  # connected and agreed
            for _ in range(2):
                assert (await reply("next"))["ok"]
                running = await until(lambda m: m["phase"] == "running")
                assert not running["commands"]["next"] and running["commands"]["abort"]
                await until(lambda m: m["commands"]["next"] or m["commands"]["repeat"])
            log.append(await reply("next"))  # refused: every planned trial played
            assert (await reply("repeat"))["ok"]
            await until(lambda m: m["phase"] == "running" and m["t"] > 0.3)
            assert (await reply("abort"))["ok"]
            await until(lambda m: m["commands"]["end"] and m["protocol"]["current"] is None)
            assert (await reply("end"))["ok"]
            await until(lambda m: m["protocol"]["stage"] == "finished")


def test_two_rooms_run_their_protocols(tmp_path: Path) -> None:
    (tmp_path / "p.toml").write_text(SHORT)
    proto = load_protocol(tmp_path / "p.toml")
    rec = tmp_path / "rec"
    app = create_app(study_rooms(proto, rec))
    with ServerThread(app) as srv:
        rooms = app.state.rooms
        assert set(rooms) == {"a", "b"}
        people: dict[str, dict[str, Any]] = {"a": {}, "b": {}}
        logs: dict[str, list[Any]] = {"a": [], "b": []}

        def ws(url: str) -> str:
            return url.replace("http://", "ws://").replace("/play/", "/ws/")

        async def run() -> None:
            tasks = []
            for name, room in rooms.items():
                exp = f"ws://{srv.host}:{srv.port}/ws/{name}/experimenter?token="
                tasks.append(_experimenter(exp + room.experimenter_token, logs[name]))
                tasks.append(_participant(ws(room.join_urls()[0]), people[name]))
            await asyncio.gather(*tasks)

        asyncio.run(run())
        import urllib.request

        with urllib.request.urlopen(f"{srv.url}/api/study?token={app.state.study_token}") as r:
            overview = json.load(r)
    assert [r["protocol"]["stage"] for r in overview["rooms"]] == ["finished", "finished"]
    for name in ("a", "b"):
        p, log = people[name], logs[name]
        assert p["welcome"]["consent"] == "I agree." and "finished" in p
        assert len(p["end"]) == 3  # two planned trials and the aborted repeat
        refused = [m for m in log if m.get("type") == "next" and not m["ok"]]
        assert refused and "every planned trial" in refused[0]["reason"]
        table = read_table(rec / name / "trajectories.csv").to_pandas()
        assert sorted(set(table.trial)) == [0, 1, 2]
        assert (table.trial == 0).sum() == 3 * n_steps(1.2)
        summary = json.loads((rec / name / "summary.json").read_text())
        trials = summary["trials"]
        assert [t["protocol"]["aborted"] for t in trials] == [False, False, True]
        topologies = [t["protocol"]["topology"] for t in trials]
        assert topologies == (
            ["complete", "ring", "ring"] if name == "a" else ["ring", "complete", "complete"]
        )
        ring = topologies.index("ring")
        assert p["seen"][ring] == {1}  # visibility "none": only their own dot
        assert p["seen"][1 - ring] == {3}
        pid = summary["participants"][0]["participant"]
        assert pid == ("PA" if name == "a" else rooms[name].pids[0])
        # The recording names who played, the block and the condition: no join needed.
        assert set(table[table.agent == 0].participant) == {pid}
        assert table[table.agent > 0].participant.isna().all()  # the VTs' seats
        by_trial = table.groupby("trial")[["block", "condition"]].agg(set)
        block = trials[0]["protocol"]["block"]
        assert all(b == {block} for b in by_trial.block)
        want = [
            f"topology={t}"
            + (
                ";duration_s=1.2;visibility=none"
                if t == "ring"
                else ";duration_s=1.2;visibility=neighbours"
            )
            for t in topologies
        ]
        assert [next(iter(c)) for c in by_trial.condition] == want
        meta = json.loads((rec / name / "meta.json").read_text())
        assert meta["protocol"]["name"] == "short" and len(meta["plan"]) == 2
        assert any(e["event"] == "consent" for e in meta["connections"])


def test_a_restart_continues_the_protocol_in_new_files(tmp_path: Path) -> None:
    (tmp_path / "p.toml").write_text(SHORT)
    proto = load_protocol(tmp_path / "p.toml")
    rec = tmp_path / "rec"
    (rec / "a").mkdir(parents=True)
    (rec / "a" / "meta.json").write_text('{"command": "serve"}')
    done = {
        "trials": [
            {"protocol": {"position": 0, "aborted": False}},
            {"protocol": {"position": 1, "aborted": True}},
        ]
    }
    (rec / "a" / "summary.json").write_text(json.dumps(done))
    a, b = study_rooms(proto, rec)
    assert a.recorder is not None and a.recorder.session == 1 and b.recorder is not None
    assert (a.pos, a.resumed, b.pos, b.recorder.session) == (1, 1, 0, 0)
    assert json.loads((rec / "a" / "meta-1.json").read_text())["resumed_at"] == 1
    assert json.loads((rec / "a" / "summary.json").read_text()) == done  # untouched
    for room in (a, b):
        assert room.recorder is not None
        room.recorder.close()


def test_vt_seats_play_a_preset_or_a_recorded_signature(tmp_path: Path) -> None:
    import math as m

    from cyberplayer.app.live.game import LiveConfig, LiveGame

    rows = "".join(f"{k * 0.03:.2f},{0.3 * m.sin(0.6 * k * 0.03):.5f}\n" for k in range(3000))
    (tmp_path / "person.csv").write_text("t,x\n" + rows)
    text = SHORT.replace("preset = 6", 'signature = "person.csv"')
    (tmp_path / "p.toml").write_text(text)
    proto = load_protocol(tmp_path / "p.toml")
    assert proto.vt_seats == ("4", str(tmp_path / "person.csv"))
    game = LiveGame(LiveConfig(humans=1, cp=0, vt=2, duration_s=3.0, vt_seats=proto.vt_seats))
    assert [s.name for s in game.seats] == ["H0", "VT4", "VT-person"]
    xs = []
    while not game.done:
        game.step()
        xs.append(game.x[2])
    assert max(xs) - min(xs) > 0.01
