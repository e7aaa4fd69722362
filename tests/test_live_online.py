"""Online studies: the ``[study]`` section, the lobby (a hand-driven clock), and a whole study
of synthetic participants over the server's real pages and WebSockets (127.0.0.1)."""

from __future__ import annotations

import asyncio
import csv
import io
import json
import re
import urllib.error
import urllib.request
import zipfile
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("websockets")

from cyberplayer.app.live.online import Lobby
from cyberplayer.app.live.protocol import load_protocol
from cyberplayer.app.live.server import ServerThread, create_app
from cyberplayer.app.live.study import study_rooms
from cyberplayer.core.constants import n_steps
from cyberplayer.core.errors import CyberplayerError

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "protocol_online.toml"

STUDY = """
name = "online"
seed = 3
countdown = 0.2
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
kind = "vt"
preset = 4
[[blocks]]
conditions = [{topology = "complete", duration = 1.0}, {topology = "ring", duration = 1.0}]
[study]
debrief = "It was about moving together."
[study.lobby]
timeout = 1.5
on_timeout = "stand_in"
[study.recruitment]
url_params = ["PROLIFIC_PID", "STUDY_ID"]
id_param = "PROLIFIC_PID"
[study.outcomes.completed]
code = "DONE42"
redirect = "https://example.org/complete?cc=DONE42"
[study.outcomes.declined]
code = "NOPE17"
redirect = "https://example.org/back?pid={PROLIFIC_PID}&s={STUDY_ID}"
redirect_after = 2.0
[[study.forms.post]]
name = "effort"
type = "likert"
prompt = "How hard did you try?"
points = 7
[[study.forms.post]]
name = "computer"
type = "choice"
prompt = "Was one of them a computer?"
options = ["yes", "no"]
[[study.forms.post]]
name = "notes"
type = "text"
prompt = "Anything else?"
required = false
"""


def _protocol(tmp_path: Path, text: str = STUDY) -> Any:
    (tmp_path / "p.toml").write_text(text)
    return load_protocol(tmp_path / "p.toml")


def test_the_example_online_study_reads() -> None:
    p = load_protocol(EXAMPLE)
    assert p.study is not None and p.humans == 4
    assert p.study.outcome("completed").code == "C7Q2XK"
    assert [q.type for q in p.study.post] == ["likert", "choice", "text"]
    assert p.study.outcome("dropped").message  # a default message where none is given


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (('type = "likert"', 'type = "slider"'), "type = 'slider': choose one of text, choice"),
        (("timeout = 1.5", "timeout = 1.5\ngroup_size = 3"), "group_size = 3 can never fill"),
        (("on_timeout", "min_group = 3\non_timeout"), "min_group = 3: must be 1..2"),
        (
            ("https://example.org/complete?cc=DONE42", "ftp://example.org/x"),
            "redirect = 'ftp://example.org/x': an http:// or https:// URL",
        ),
        (('id_param = "PROLIFIC_PID"', 'id_param = "PID"'), "id_param = 'PID' is not in"),
        (('options = ["yes", "no"]', 'options = ["yes"]'), "a choice needs two or more"),
        (("points = 7", "points = 12"), "points = 12: a Likert scale has 2..11"),
        (('name = "b"', 'name = "b"\nparticipants = ["X1"]'), "ids come from the study link"),
        (("timeout = 1.5", 'timeout = 1.5\nassignment = "GROUP"'), "assignment = 'GROUP'"),
        (("[study.lobby]", "colour = 1\n[study.lobby]"), "unknown key 'colour'"),
        (("pid={PROLIFIC_PID}", "pid={PID}"), "redirect: {PID} is not one of url_params"),
        (("redirect_after = 2.0", "redirect_after = -1"), "redirect_after = -1.0: must be >= 0"),
        (("[study.lobby]", 'on_withdraw = "erase"\n[study.lobby]'), "on_withdraw = 'erase'"),
    ],
)
def test_a_bad_study_section_is_refused_in_one_line(tmp_path, cli, change, words) -> None:
    assert change[0] in STUDY
    (tmp_path / "p.toml").write_text(STUDY.replace(*change, 1))
    res = cli("serve", "--port", "0", "--no-record", "--protocol", tmp_path / "p.toml")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith("error: ") and words in res.stderr, res.stderr


def test_a_seat_plan_without_people_can_never_fill_a_lobby(tmp_path: Path) -> None:
    text = STUDY.replace('kind = "human"', 'kind = "vt"\npreset = 5')
    with pytest.raises(CyberplayerError, match="no human seat: a lobby can never fill"):
        _protocol(tmp_path, text)


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def _lobby(tmp_path: Path, text: str = STUDY, record: bool = True) -> tuple[Lobby, Clock, Any]:
    proto = _protocol(tmp_path, text)
    rooms = study_rooms(proto, None)
    clock = Clock()
    folder = tmp_path / "rec" / "_study" if record else None
    assert proto.study is not None
    return Lobby(proto.study, rooms, folder=folder, clock=clock), clock, rooms


def _arrive(lobby: Lobby, pid: str, **extra: str) -> Any:
    e = lobby.arrive({"PROLIFIC_PID": pid, "STUDY_ID": "S1", **extra})
    lobby.act(e, "consent", {})
    return e


def test_the_lobby_fills_rooms_by_arrival_and_seats_stand_ins_after_the_timeout(
    tmp_path: Path,
) -> None:
    lobby, clock, (a, b) = _lobby(tmp_path)
    with pytest.raises(CyberplayerError, match=r"missing the parameter\(s\) STUDY_ID"):
        lobby.arrive({"PROLIFIC_PID": "P1"})
    p1 = _arrive(lobby, "P1")
    assert lobby.arrive({"PROLIFIC_PID": "P1", "STUDY_ID": "S1"}) is p1  # the same person
    clock.t += 0.5
    p2 = _arrive(lobby, "P2")
    clock.t += 0.5
    p3 = _arrive(lobby, "P3")
    lobby.update()
    assert (p1.room, p1.seat, p2.room, p2.seat) == ("a", 0, "a", 1)
    assert p3.stage == "lobby" and b.online_free and not a.online_free
    assert a.participant == {0: "P1", 1: "P2"} and a.consented == {0, 1}
    assert lobby.view(p3, {})["waiting"] == 1
    clock.t += 1.4
    assert not lobby.update() and p3.stage == "lobby"  # 1.4 s < the 1.5 s timeout
    clock.t += 0.1
    lobby.update()
    assert (p3.room, p3.seat) == ("b", 0) and b.released == {1}  # a stand-in VT plays seat 1
    assert b._refusal("next") == "seat(s) [0] not connected"  # waits for P3 only
    head, rows = lobby.participant_rows()
    table = dict(zip(head, zip(*rows, strict=True), strict=True))
    assert table["lobby_wait_s"] == ("0.500", "0.000", "1.500")
    assert table["param_STUDY_ID"] == ("S1", "S1", "S1")
    p4 = _arrive(lobby, "P4")  # no room is left: after the timeout, sent away
    clock.t += 2.0
    lobby.update()
    assert p4.outcome == "timed_out" and lobby.view(p4, {})["message"].startswith("Sorry")
    written = (tmp_path / "rec" / "_study" / "participants.csv").read_text()
    assert written.splitlines()[-1].startswith("P4,timed_out,done,,,")
    book = json.loads((tmp_path / "rec" / "_study" / "columns.json").read_text())["files"]
    assert all(c["definition"] for f in book.values() for c in f), book


def test_leave_on_timeout_and_grouping_by_a_url_parameter(tmp_path: Path) -> None:
    text = STUDY.replace('on_timeout = "stand_in"', 'on_timeout = "leave"\nassignment = "STUDY_ID"')
    lobby, clock, (_, b) = _lobby(tmp_path, text, record=False)
    x1 = _arrive(lobby, "X1")
    y1 = lobby.arrive({"PROLIFIC_PID": "Y1", "STUDY_ID": "other"})
    lobby.act(y1, "consent", {})
    x2 = _arrive(lobby, "X2")
    lobby.update()
    assert (x1.room, x2.room) == ("a", "a") and y1.stage == "lobby"  # not grouped with X
    clock.t += 1.5
    lobby.update()
    assert y1.outcome == "timed_out" and b.online_free


def test_answers_are_checked_and_recorded_and_withdrawal_frees_the_seat(tmp_path: Path) -> None:
    lobby, _, (a, _) = _lobby(tmp_path)
    p1, p2 = _arrive(lobby, "P1"), _arrive(lobby, "P2")
    lobby.update()
    with pytest.raises(CyberplayerError, match="does not apply now"):
        lobby.act(p1, "post", {"answers": {}})
    lobby.act(p2, "withdraw", {})  # mid-game: a stand-in VT takes the seat
    assert p2.outcome == "withdrew" and a.released == {1}
    assert lobby.view(p2, {})["code"] == ""  # the protocol gives no code for it
    a.stage = "finished"
    lobby.update()
    assert p1.stage == "post"
    for bad, words in [
        ({"effort": 8, "computer": "yes"}, "effort: a whole number 1..7"),
        ({"effort": 3, "computer": "maybe"}, "computer: choose one of yes, no"),
        ({"computer": "yes"}, "effort: an answer is needed"),
    ]:
        with pytest.raises(CyberplayerError, match=words):
            lobby.act(p1, "post", {"answers": bad})
    assert p1.answers == []  # nothing half-recorded
    lobby.act(p1, "post", {"answers": {"effort": 6, "computer": "no"}})
    view = lobby.view(p1, {})
    assert (view["outcome"], view["code"]) == ("completed", "DONE42")
    assert view["redirect"].startswith("https://") and view["debrief"]
    rows = list(csv.reader(io.StringIO((tmp_path / "rec/_study/forms.csv").read_text())))
    assert rows[0] == ["participant", "form", "question", "type", "answer", "answered_unix"]
    assert [r[:5] for r in rows[1:]] == [
        ["P1", "post", "effort", "likert", "6"],
        ["P1", "post", "computer", "choice", "no"],
        ["P1", "post", "notes", "text", ""],
    ]


def _get(url: str, headers: dict[str, str] | None = None) -> tuple[int, bytes, Any]:
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.read(), r.headers
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read(), exc.headers


def test_a_whole_online_study_with_synthetic_participants(tmp_path: Path) -> None:
    """Four arrivals: one declines, two fill room a, one waits and plays room b with a
    stand-in; the experimenter logs in and downloads every table as a ZIP."""
    from cyberplayer.app.live.synthetic import SyntheticParticipant, join_study
    from cyberplayer.game.presets import paper_vt

    proto = _protocol(tmp_path)
    rec = tmp_path / "rec"
    app = create_app(study_rooms(proto, rec), password="correct horse")
    answers = {"effort": 5, "computer": "yes", "notes": "fun, thanks"}
    with ServerThread(app) as srv:
        status, body, _ = _get(f"{srv.url}/join?PROLIFIC_PID=P9")
        assert status == 400 and b"missing the parameter(s) STUDY_ID" in body

        async def person(k: int, delay: float, decline: bool = False) -> Any:
            await asyncio.sleep(delay)
            spec = SyntheticParticipant(paper_vt(4), consent_s=0.1, seed=k)
            params = {"PROLIFIC_PID": f"P{k}", "STUDY_ID": "S1"}
            return await join_study(
                srv.url, params, spec, answers=answers, decline=decline, timeout_s=60
            )

        async def run() -> list[Any]:
            return await asyncio.gather(
                person(1, 0.0, decline=True), person(2, 0.2), person(3, 0.4), person(4, 0.6)
            )

        logs = asyncio.run(run())
        status, _, _ = _get(f"{srv.url}/download.zip")
        assert status == 403
        req = urllib.request.Request(
            f"{srv.url}/api/login", data=json.dumps({"password": "wrong"}).encode()
        )
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(req, timeout=30)
        req = urllib.request.Request(
            f"{srv.url}/api/login", data=json.dumps({"password": "correct horse"}).encode()
        )
        with urllib.request.urlopen(req, timeout=30) as r:
            cookie = r.headers["set-cookie"]
        assert "HttpOnly" in cookie and "SameSite=strict" in cookie
        session = {"Cookie": cookie.split(";")[0]}
        status, board, _ = _get(f"{srv.url}/api/dashboard", session)
        status_zip, data, headers = _get(f"{srv.url}/download.zip", session)
    assert status == 200 and json.loads(board)["outcomes"]["completed"] == 3
    finals = [log.final for log in logs]
    assert [(f["outcome"], f["code"]) for f in finals] == [
        ("declined", "NOPE17"),
        ("completed", "DONE42"),
        ("completed", "DONE42"),
        ("completed", "DONE42"),
    ]
    assert logs[0].stages == ["consent", "done"]
    assert finals[0]["redirect"] == "https://example.org/back?pid=P1&s=S1"
    assert finals[0]["redirect_after_s"] == 2.0 and finals[1]["redirect_after_s"] is None
    assert logs[3].stages == ["consent", "lobby", "playing", "post", "done"]
    assert status_zip == 200 and headers["content-type"] == "application/zip"
    z = zipfile.ZipFile(io.BytesIO(data))
    names = set(z.namelist())
    assert {"_study/participants.csv", "_study/forms.csv", "_study/columns.json"} <= names
    assert {"a/trajectories.csv", "b/trajectories.csv", "a/columns.json"} <= names
    people = list(csv.DictReader(io.StringIO(z.read("_study/participants.csv").decode())))
    assert {p["participant"]: (p["outcome"], p["room"], p["seat"]) for p in people} == {
        "P1": ("declined", "", ""),
        "P2": ("completed", "a", "0"),
        "P3": ("completed", "a", "1"),
        "P4": ("completed", "b", "0"),
    }
    forms = list(csv.DictReader(io.StringIO(z.read("_study/forms.csv").decode())))
    assert len(forms) == 9 and {f["participant"] for f in forms} == {"P2", "P3", "P4"}
    assert {f["answer"] for f in forms if f["question"] == "notes"} == {"fun, thanks"}
    import pandas as pd

    for room, pids in (("a", {0: "P2", 1: "P3"}), ("b", {0: "P4"})):
        table = pd.read_csv(io.BytesIO(z.read(f"{room}/trajectories.csv")))
        assert sorted(set(table.trial)) == [0, 1]
        assert (table.trial == 0).sum() == 3 * n_steps(1.0)
        for seat, pid in pids.items():
            assert set(table[table.agent == seat].participant) == {pid}
    b = pd.read_csv(io.BytesIO(z.read("b/trajectories.csv")))
    assert set(b[b.agent == 1].controller) == {"vt"}  # the stand-in, flagged as today
    assert (b[b.agent == 0].controller == "human").mean() > 0.9


def _self_signed(tmp_path: Path) -> tuple[Path, Path]:
    import shutil
    import subprocess

    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed")
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    args = ["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=x"]
    subprocess.run(
        ["openssl", *args, "-keyout", str(key), "-out", str(cert)],
        check=True,
        capture_output=True,
    )
    return cert, key


def test_serve_speaks_https_with_a_certificate_and_the_password_logs_in(tmp_path: Path) -> None:
    import signal
    import ssl
    import subprocess
    import sys

    cert, key = _self_signed(tmp_path)
    (tmp_path / "p.toml").write_text(STUDY)
    (tmp_path / "pw.txt").write_text("a long passphrase\n")
    cmd = [sys.executable, "-m", "cyberplayer", "serve", "--port", "0", "--no-record"]
    cmd += ["--protocol", "p.toml", "--password-file", "pw.txt"]
    cmd += ["--tls-cert", str(cert), "--tls-key", str(key)]
    import os

    import cyberplayer

    src = str(Path(cyberplayer.__file__).resolve().parents[1])  # this checkout's package
    env = {**os.environ, "PYTHONPATH": src}
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        lines: list[str] = []
        assert proc.stdout is not None
        while not lines or not lines[-1].startswith("press Ctrl-C"):
            line = proc.stdout.readline()
            assert line, proc.stderr.read() if proc.stderr else ""
            lines.append(line.strip())
        link = next(x for x in lines if x.startswith("STUDY LINK")).split(": ", 1)[1]
        assert link.startswith("https://127.0.0.1:")
        assert link.endswith("/join?PROLIFIC_PID={PROLIFIC_PID}&STUDY_ID={STUDY_ID}")
        base = link.split("/join")[0]
        context = ssl.create_default_context(cafile=str(cert))
        context.check_hostname = False  # the certificate names 127.0.0.1 as its CN only
        url = f"{base}/join?PROLIFIC_PID=P1&STUDY_ID=S1"
        # No retry: serve listens before it prints the links (a link opened at once waits).
        with urllib.request.urlopen(url, context=context, timeout=30) as r:
            assert "/p/" in r.geturl() and b"window.__online" in r.read()
        req = urllib.request.Request(
            f"{base}/api/login", data=json.dumps({"password": "a long passphrase"}).encode()
        )
        with urllib.request.urlopen(req, context=context, timeout=30) as r:
            assert "Secure" in r.headers["set-cookie"]
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        finally:
            proc.kill()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--tls-cert", "cert.pem"], "--tls-cert and --tls-key go together"),
        (["--tls-cert", "p.toml", "--tls-key", "p.toml"], "cannot load the certificate"),
        (["--tls-cert", "none.pem", "--tls-key", "p.toml"], "'none.pem': file not found"),
        (["--password-file", "short.txt"], "must have 8 or more characters"),
        (["--password-file", "none.txt"], "cannot read it"),
    ],
)
def test_serve_refuses_bad_tls_and_password_files_in_one_line(
    tmp_path, cli, monkeypatch, args, words
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.toml").write_text(STUDY)
    (tmp_path / "short.txt").write_text("abc\n")
    res = cli("serve", "--port", "0", "--no-record", "--protocol", "p.toml", *args)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert words in res.stderr, res.stderr


def test_a_password_needs_an_online_study(tmp_path, cli) -> None:
    (tmp_path / "pw.txt").write_text("a long passphrase\n")
    res = cli("serve", "--port", "0", "--no-record", "--password-file", tmp_path / "pw.txt")
    assert res.returncode == 2 and "needs --protocol with a [study] section" in res.stderr


def test_a_withdrawal_and_a_dropout_hand_their_seats_to_stand_ins(tmp_path: Path) -> None:
    """Room a: P2 withdraws 1 s into the game; room b: P4 closes the page 1 s in and never
    comes back (dropped after 0.5 s). Both rooms play on to the end with a stand-in."""
    import pandas as pd

    from cyberplayer.app.live.synthetic import SyntheticParticipant, join_study
    from cyberplayer.game.presets import paper_vt

    text = STUDY.replace("timeout = 1.5", "timeout = 1.5\ndrop_after = 0.5")
    text = text.replace("duration = 1.0}", "duration = 3.0}")
    proto = _protocol(tmp_path, text)
    rec = tmp_path / "rec"
    app = create_app(study_rooms(proto, rec))
    answers = {"effort": 2, "computer": "no"}
    with ServerThread(app) as srv:

        async def person(k: int, **how: float) -> Any:
            await asyncio.sleep(0.2 * k)
            spec = SyntheticParticipant(paper_vt(4), consent_s=0.1, seed=k)
            params = {"PROLIFIC_PID": f"P{k}", "STUDY_ID": "S1"}
            return await join_study(srv.url, params, spec, answers=answers, timeout_s=60, **how)

        async def run() -> list[Any]:
            return await asyncio.gather(
                person(1), person(2, withdraw_after_s=1.0), person(3), person(4, leave_after_s=1.0)
            )

        logs = asyncio.run(run())
    assert [log.final["outcome"] for log in logs] == [
        "completed",
        "withdrew",
        "completed",
        "dropped",
    ]
    assert logs[1].stages == ["consent", "playing", "done"]  # P1 was waiting: no lobby
    assert logs[1].final["debrief"] and logs[3].final["message"].startswith("Your connection")
    people = pd.read_csv(rec / "_study" / "participants.csv").set_index("participant")
    assert list(people.outcome) == ["completed", "withdrew", "completed", "dropped"]
    assert list(people.room) == ["a", "a", "b", "b"]
    for room, gone in (("a", "P2"), ("b", "P4")):
        table = pd.read_csv(rec / room / "trajectories.csv")
        assert sorted(set(table.trial)) == [0, 1]  # the room played its whole protocol
        seat = table[table.participant == gone]
        first, second = seat[seat.trial == 0], seat[seat.trial == 1]
        assert first.controller.iloc[0] == "human" and first.controller.iloc[-1] == "vt"
        assert set(second.controller) == {"vt"}  # a stand-in for the rest, flagged
        meta = json.loads((rec / room / "meta.json").read_text())
        assert any(
            e["event"] == "released" and e["participant"] == gone for e in meta["connections"]
        )


def test_a_closed_lobby_page_is_not_seated_and_a_restart_keeps_earlier_files(
    tmp_path: Path,
) -> None:
    lobby, clock, (a, _) = _lobby(tmp_path)
    p1 = _arrive(lobby, "P1")
    clock.t += 15.5  # P1's page stopped asking (the tab was closed)
    p2 = _arrive(lobby, "P2")
    lobby.update()
    assert p1.outcome == "dropped" and p2.stage == "lobby" and a.online_free
    folder = tmp_path / "rec" / "_study"
    before = (folder / "participants.csv").read_bytes()
    proto = load_protocol(tmp_path / "p.toml")
    assert proto.study is not None
    again = Lobby(proto.study, study_rooms(proto, None), folder=folder, clock=clock)
    assert again.session == 1
    with pytest.raises(CyberplayerError, match="already taken part"):
        again.arrive({"PROLIFIC_PID": "P2", "STUDY_ID": "S1"})
    _arrive(again, "P3")
    assert (folder / "participants.csv").read_bytes() == before  # never overwritten
    assert (folder / "participants-1.csv").read_text().splitlines()[1].startswith("P3,")
    assert json.loads((folder / "meta-1.json").read_text())["session"] == 1


def _post(url: str, data: bytes) -> tuple[int, Any]:
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_bad_requests_get_one_clear_answer_and_change_nothing(tmp_path: Path) -> None:
    app = create_app(study_rooms(_protocol(tmp_path), None))
    with ServerThread(app) as srv:
        status, body, _ = _get(f"{srv.url}/join?PROLIFIC_PID=P%201&STUDY_ID=S1")
        assert status == 400 and b"PROLIFIC_PID is not a valid participant id" in body
        status, body, _ = _get(f"{srv.url}/p/no-such-token")
        assert status == 404 and b"Unknown link" in body
        status, body, _ = _get(f"{srv.url}/join?PROLIFIC_PID=P1&STUDY_ID=S1")
        assert status == 200 and b"window.__online" in body  # redirected to their page
        token = next(iter(app.state.lobby.entrants))
        api = f"{srv.url}/api/p/{token}"
        for data, words in [
            (b"not json", "expected a JSON object"),
            (b"[" * 5000 + b"]" * 5000, "expected a JSON object"),  # nested too deeply
            (b'"text"', "expected a JSON object"),
            (b" " * (70 * 1024), "request too large"),
        ]:
            assert _post(f"{api}/consent", data) == (400, {"error": words})
        assert _post(f"{api}/post", b"{}")[1]["error"].startswith("'post' does not apply now")
        assert _post(f"{api}/fly", b"{}")[0] == 400
        assert _post(f"{srv.url}/api/p/nobody/consent", b"{}") == (
            404,
            {"error": "unknown participant"},
        )
        assert app.state.lobby.entrants[token].stage == "consent"  # nothing changed
        assert _get(f"{srv.url}/api/dashboard")[0] == 403
        assert _get(f"{srv.url}/api/dashboard?token=wrong")[0] == 403
        status, board, _ = _get(f"{srv.url}/api/dashboard?token={app.state.study_token}")
        assert status == 200 and json.loads(board)["participants"][0]["participant"] == "P1"
        status, body, _ = _get(f"{srv.url}/download.zip?token={app.state.study_token}")
        assert status == 404 and b"not recording" in body
        assert _post(f"{srv.url}/api/login", b'{"password": "x"}') == (
            403,
            {"error": "no password was set (use the token link)"},
        )


def test_rooms_for_gives_each_value_of_a_url_parameter_its_own_rooms(tmp_path: Path) -> None:
    text = STUDY.replace(
        'on_timeout = "stand_in"',
        'on_timeout = "leave"\nassignment = "STUDY_ID"\nrooms_for = {B = ["b"]}',
    )
    lobby, _, (a, b) = _lobby(tmp_path, text, record=False)
    b1, b2 = (lobby.arrive({"PROLIFIC_PID": p, "STUDY_ID": "B"}) for p in ("B1", "B2"))
    for e in (b1, b2):
        lobby.act(e, "consent", {})
    assert (b1.room, b2.room) == ("b", "b") and a.online_free and not b.online_free
    c1, c2 = (lobby.arrive({"PROLIFIC_PID": p, "STUDY_ID": "C"}) for p in ("C1", "C2"))
    for e in (c1, c2):
        lobby.act(e, "consent", {})
    assert (c1.room, c2.room) == ("a", "a")  # a value not named: the rooms not given
    for bad, words in [
        ('{B = ["z"]}', "no room named 'z'"),
        ('{B = ["b"], C = ["b"]}', "room 'b' is given to both 'B' and 'C'"),
        ("{B = []}", "rooms_for.B: a list of room names"),
    ]:
        with pytest.raises(CyberplayerError, match=re.escape(words)):
            _protocol(tmp_path, text.replace('{B = ["b"]}', bad))
    with pytest.raises(CyberplayerError, match="rooms_for needs assignment"):
        _protocol(tmp_path, text.replace('assignment = "STUDY_ID"\n', ""))


def test_a_pilot_runs_an_online_study_through_its_link(tmp_path: Path) -> None:
    import pandas as pd

    from cyberplayer.app.live.pilot import parse_participants, pilot, synthetic_answers

    proto = _protocol(tmp_path)
    assert synthetic_answers(proto.study) == {
        "effort": 4,
        "computer": "yes",
        "notes": "synthetic participant",
    }
    run = pilot(tmp_path / "p.toml", parse_participants("VT4"), tmp_path / "out", consent_s=0.1)
    assert run.complete
    assert [(s["room"], s["seat"], s["outcome"]) for s in run.seats] == [
        ("a", 0, "completed"),
        ("a", 1, "completed"),
        ("b", 0, "completed"),
        ("b", 1, "completed"),
    ]
    meta = json.loads((tmp_path / "out" / "pilot.json").read_text())
    assert [p["outcome"] for p in meta["participants"]] == ["completed"] * 4
    people = pd.read_csv(tmp_path / "out" / "_study" / "participants.csv")
    assert list(people.participant) == [s["participant"] for s in run.seats]
    assert len(pd.read_csv(tmp_path / "out" / "_study" / "forms.csv")) == 4 * 3


def test_a_room_everyone_left_ends_its_protocol(tmp_path: Path) -> None:
    lobby, _, (a, _) = _lobby(tmp_path, record=False)
    p1, p2 = _arrive(lobby, "P1"), _arrive(lobby, "P2")
    lobby.update()
    lobby.act(p1, "withdraw", {})
    assert a._refusal("next") == "seat(s) [1] not connected" and a.stage != "finished"
    lobby.act(p2, "withdraw", {})

    async def one_tick() -> None:
        a.tick(asyncio.get_running_loop().time())

    asyncio.run(one_tick())
    assert a.stage == "finished" and a.played == []  # no trial played by stand-ins alone


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_redact_blanks_one_participant_and_keeps_every_other_row_byte_for_byte(
    tmp_path: Path, fmt: str
) -> None:
    """A recording of two people and a VT, two trials; ``Gone7`` is deleted after the first:
    their rows keep trial, t, agent, name (the file reads, their seat NaN), every other line
    is the same bytes, and the recording goes on appending after the rewrite."""
    import numpy as np

    from cyberplayer.app.live.record import Recorder
    from cyberplayer.io.files import read_trajectories

    rec = Recorder(tmp_path / "r", fmt)
    names = ["H0", "H1", "VT4"]
    ones = np.ones(3)

    def trial(k: int, people: list[str]) -> None:
        for s in range(5):
            x = np.array([0.1 * s, -0.2 * s, 0.3]) + k
            rec.sample(
                k,
                s,
                names,
                x,
                ones,
                ones,
                controller=["human", "human", "vt"],
                server_time=1000.0 + s,
                client_time=np.array([1.0, 2.0, np.nan]),
                latency=np.array([0.01, 0.02, np.nan]),
                participant=people,
            )
        rec.sync()

    trial(0, ["Keep3", "Gone7", ""])
    before = rec.csv_path.read_bytes().splitlines(keepends=True)
    assert rec.redact({"Gone7"}) == 5
    after = rec.csv_path.read_bytes().splitlines(keepends=True)
    assert len(after) == len(before) == 1 + 3 * 5
    kept = [line for line in before if b"Gone7" not in line]
    assert [line for line in after if b",deleted," not in line] == kept
    assert after[2] == b"0,0.00,1,H1,,,,deleted,1000.0000,,,,,\n"
    trial(1, ["Keep3", "", ""])  # the seat's stand-in from now on: no id
    rec.close()
    path = tmp_path / "r" / f"trajectories.{fmt}"
    assert b"Gone7" not in path.read_bytes()
    data = read_trajectories(path)
    assert data["x"].shape == (2, 3, 5) and data["names"] == names
    assert np.isnan(data["x"][0, 1]).all() and np.isfinite(data["x"][1, 1]).all()
    np.testing.assert_allclose(data["x"][0, 0], 0.1 * np.arange(5))
    assert rec.redact({"Keep3"}) == 0  # closed: nothing rewritten


DELETE = STUDY.replace("[study]\n", '[study]\non_withdraw = "delete"\n').replace(
    "[[study.forms.post]]",
    '[[study.forms.pre]]\nname = "handle"\ntype = "text"\nprompt = "A nickname?"\n'
    "[[study.forms.post]]",
    1,
)


def test_a_withdrawal_with_on_withdraw_delete_leaves_nothing_of_theirs(tmp_path: Path) -> None:
    """Room a: Gone7 withdraws after its first trial (2 x 1 s trials); afterwards no file of
    the study folder nor of the ZIP holds their id, their answers or their samples; the
    others' samples and answers are all there and every table reads."""
    import numpy as np
    import pandas as pd

    from cyberplayer.app.live.synthetic import SyntheticParticipant, join_study
    from cyberplayer.game.presets import paper_vt
    from cyberplayer.io.files import read_trajectories

    proto = _protocol(tmp_path, DELETE)
    assert proto.study.on_withdraw == "delete"
    rec = tmp_path / "rec"
    app = create_app(study_rooms(proto, rec), password="correct horse")
    pids = ["Keep1", "Gone7", "Keep3", "Keep4"]
    with ServerThread(app) as srv:

        async def person(k: int, **how: float) -> Any:
            await asyncio.sleep(0.2 * k)
            spec = SyntheticParticipant(paper_vt(4), consent_s=0.1, seed=k)
            params = {"PROLIFIC_PID": pids[k], "STUDY_ID": "S1"}
            answers = {"handle": f"nick-{pids[k]}", "effort": 2, "computer": "no"}
            return await join_study(srv.url, params, spec, answers=answers, timeout_s=60, **how)

        async def run() -> list[Any]:
            return await asyncio.gather(
                person(0), person(1, withdraw_after_s=1.8), person(2), person(3)
            )

        logs = asyncio.run(run())
        req = urllib.request.Request(
            f"{srv.url}/api/login", data=json.dumps({"password": "correct horse"}).encode()
        )
        with urllib.request.urlopen(req, timeout=30) as r:
            session = {"Cookie": r.headers["set-cookie"].split(";")[0]}
        status, data, _ = _get(f"{srv.url}/download.zip", session)
        status_b, board, _ = _get(f"{srv.url}/api/dashboard", session)
    assert status == 200 and status_b == 200 and b"Gone7" not in board
    outcomes = ["completed", "withdrew", "completed", "completed"]
    assert [log.final["outcome"] for log in logs] == outcomes
    z = zipfile.ZipFile(io.BytesIO(data))
    files = [p for p in rec.rglob("*") if p.is_file()]
    assert {p.relative_to(rec).as_posix() for p in files} == set(z.namelist())
    for blob in [p.read_bytes() for p in files] + [z.read(n) for n in z.namelist()]:
        assert b"Gone7" not in blob and b"nick-Gone7" not in blob
    people = pd.read_csv(rec / "_study" / "participants.csv", keep_default_na=False)
    assert list(people.participant) == ["Keep1", "", "Keep3", "Keep4"]
    gone = people.iloc[1]
    assert (gone.outcome, gone.stage, gone.room, gone.arrived_unix) == (
        "withdrew",
        "deleted",
        "",
        "",
    )
    forms = pd.read_csv(rec / "_study" / "forms.csv")
    assert sorted(set(forms.participant)) == ["Keep1", "Keep3", "Keep4"] and len(forms) == 12
    table = pd.read_csv(rec / "a" / "trajectories.csv", keep_default_na=False)
    assert sorted(set(table.trial)) == [0, 1]
    seat1 = table[table.agent == 1]
    first = seat1[seat1.trial == 0]
    assert set(first.controller) == {"deleted"} and set(first.x) == {""}
    assert set(first.participant) == {""} and len(first) == n_steps(1.0)
    later = seat1[seat1.trial == 1]  # withdrew ~0.4 s into it: deleted; the stand-in after
    assert set(later.participant) == {""} and set(later.controller) <= {"deleted", "vt"}
    keep = table[table.agent == 0]
    assert set(keep.participant) == {"Keep1"} and len(keep) == 2 * n_steps(1.0)
    assert (keep.controller == "human").mean() > 0.9
    data_a = read_trajectories(rec / "a" / "trajectories.csv")
    assert np.isnan(data_a["x"][0, 1]).all() and np.isfinite(data_a["x"][:, 0]).all()
    summary = json.loads((rec / "a" / "summary.json").read_text())
    players = [p for t in summary["trials"] for p in t["players"] if p["seat"] == 1]
    assert len(players) == 2 and players[0] == {
        "seat": 1,
        "name": players[0]["name"],
        "kind": "human",
        "participant": "",
        "deleted": True,
    }
    b = pd.read_csv(rec / "b" / "trajectories.csv")
    assert set(b[b.agent == 0].participant) == {"Keep3"}
    assert set(b[b.agent == 1].participant) == {"Keep4"}


def test_a_withdrawal_at_the_exit_form_deletes_at_once_and_another_id_stays(
    tmp_path: Path,
) -> None:
    """No trial under way (the room finished, Gone7 is at the exit form, their pre-form
    answer recorded): the deletion is done at once; Keep1's id and answers stay."""
    proto = _protocol(tmp_path, DELETE)
    rec = tmp_path / "rec"
    rooms = study_rooms(proto, rec)
    assert proto.study is not None
    lobby = Lobby(proto.study, rooms, folder=rec / "_study", clock=Clock())
    keep, gone = _arrive(lobby, "Keep1"), _arrive(lobby, "Gone7")
    for e in (keep, gone):
        lobby.act(e, "pre", {"answers": {"handle": f"nick-{e.pid}"}})
    lobby.update()
    assert (keep.room, keep.seat, gone.room, gone.seat) == ("a", 0, "a", 1)
    rooms[0].stage = "finished"
    lobby.update()
    assert gone.stage == "post"
    lobby.act(gone, "withdraw", {})
    blobs = [p.read_bytes() for p in rec.rglob("*") if p.is_file()]
    assert not any(b"Gone7" in b for b in blobs)
    assert sum(b"Keep1" in b for b in blobs) == 3  # participants, forms, room a's meta
    meta = json.loads((rec / "a" / "meta.json").read_text())
    assert meta["participants"] == {"0": "Keep1", "1": ""}
    people = list(csv.reader(io.StringIO((rec / "_study" / "participants.csv").read_text())))
    assert people[2][:3] == ["", "withdrew", "deleted"] and set(people[2][3:]) == {""}
    forms = list(csv.reader(io.StringIO((rec / "_study" / "forms.csv").read_text())))
    assert [r[:5] for r in forms[1:]] == [["Keep1", "pre", "handle", "text", "nick-Keep1"]]
    assert lobby.view(gone, {})["outcome"] == "withdrew"  # their own page: still theirs
    with pytest.raises(CyberplayerError, match="does not apply now"):
        lobby.act(gone, "withdraw", {})
