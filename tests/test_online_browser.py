"""End to end: an online study through its one study link, in headless Chromium.

Eight participants arrive at staggered times: three in real browser pages (one of them
declines the consent text), five synthetic participants over the same pages' HTTP API and
the real WebSocket (:func:`cyberplayer.app.live.synthetic.join_study`): eight Chromium
pages at once are too heavy for this 2-core machine. The lobby groups the seven who agree
into two rooms of four (the second with a stand-in VT after the lobby's timeout), each
plays a 2-trial protocol, answers the 3-question exit form and gets the completion code;
the experimenter logs in with the password and downloads the ZIP of the study.

Needs the ``playwright`` Python package and Debian's ``chromium`` (/usr/bin/chromium);
skipped otherwise.
"""

from __future__ import annotations

import asyncio
import csv
import io
import threading
import time
import zipfile
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [  # as tests/test_live_browser.py
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-renderer-backgrounding",
    "--disable-background-timer-throttling",
    "--disable-backgrounding-occluded-windows",
]
PASSWORD = "mirror-game-2026"

PROTOCOL = """
name = "online-browser"
seed = 5
countdown = 0.5
instructions = "Move your dot with the mouse."
consent = "I agree to take part."
[[rooms]]
name = "a"
[[rooms]]
name = "b"
[[seats]]
kind = "human"
[[seats]]
kind = "human"
[[seats]]
kind = "human"
[[seats]]
kind = "human"
[[seats]]
kind = "vt"
preset = 4
[[blocks]]
conditions = [{topology = "complete", duration = 2.0}, {topology = "ring", duration = 2.0}]
[study]
debrief = "One of the dots was a virtual trainer."
[study.lobby]
timeout = 8.0
on_timeout = "stand_in"
[study.recruitment]
url_params = ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]
id_param = "PROLIFIC_PID"
[study.outcomes.completed]
code = "C0MPL8"
redirect = "https://app.prolific.com/submissions/complete?cc=C0MPL8"
[study.outcomes.declined]
code = "DECL1N"
[[study.forms.post]]
name = "together"
type = "likert"
prompt = "How well did the group move together?"
points = 7
[[study.forms.post]]
name = "computer"
type = "choice"
prompt = "Was one of the dots a computer?"
options = ["yes", "no", "don't know"]
[[study.forms.post]]
name = "comments"
type = "text"
prompt = "Anything else?"
"""

BROWSER = {1: "decline", 2: "play", 6: "play"}  # the participants in real pages
ARRIVAL_S = 0.4  # participant k opens the study link at k x this


def _params(k: int) -> dict[str, str]:
    return {"PROLIFIC_PID": f"P{k}", "STUDY_ID": "S-online", "SESSION_ID": f"sess{k}"}


def _synthetic(url: str, out: dict[int, Any]) -> threading.Thread:
    from cyberplayer.app.live.synthetic import SyntheticParticipant, join_study
    from cyberplayer.game.presets import paper_vt

    answers = {"together": 6, "computer": "no", "comments": "synthetic"}

    async def one(k: int) -> None:
        await asyncio.sleep(k * ARRIVAL_S)
        spec = SyntheticParticipant(paper_vt(4), consent_s=0.3, seed=k)
        out[k] = await join_study(url, _params(k), spec, answers=answers, timeout_s=90)

    async def run() -> None:
        await asyncio.gather(*(one(k) for k in range(1, 9) if k not in BROWSER))

    thread = threading.Thread(target=asyncio.run, args=(run(),), daemon=True)
    thread.start()
    return thread


def _drive(page: Any, k: int, done: dict[int, str]) -> None:
    """One look at participant ``k``'s page: act on what it shows."""
    try:
        if "/play/" in page.url:
            box = page.locator("#track").bounding_box()
            if box:
                x = box["x"] + box["width"] * (0.5 + 0.3 * ((time.monotonic() * 0.7) % 1 - 0.5))
                page.mouse.move(x, box["y"] + box["height"] / 2)
            return
        stage = page.evaluate("window.__online && window.__online.stage")
    except Exception:  # navigating: look again next time
        return
    if stage == "consent":
        page.click("#decline" if BROWSER[k] == "decline" else "#agree")
    elif stage == "post":
        page.check('fieldset[data-question="together"] input[value="5"]')
        page.check('fieldset[data-question="computer"] input[value="yes"]')
        page.fill('fieldset[data-question="comments"] textarea', f"browser {k}")
        page.click("#submit")
        page.wait_for_function("window.__online.stage !== 'post'", timeout=10_000)
    elif stage == "done":
        code = page.locator("#code")  # no code: the page's message says which outcome
        done[k] = code.inner_text() if code.count() else page.locator("#message").inner_text()


def test_an_online_study_in_browsers(tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip("/usr/bin/chromium not installed")
    import pandas as pd

    from cyberplayer.app.live.protocol import load_protocol
    from cyberplayer.app.live.server import ServerThread, create_app
    from cyberplayer.app.live.study import study_rooms
    from cyberplayer.core.constants import n_steps

    (tmp_path / "p.toml").write_text(PROTOCOL)
    rec = tmp_path / "rec"
    app = create_app(study_rooms(load_protocol(tmp_path / "p.toml"), rec), password=PASSWORD)
    synthetic: dict[int, Any] = {}
    done: dict[int, str] = {}
    zip_path = tmp_path / "study.zip"
    with ServerThread(app) as srv, sync_api.sync_playwright() as pw:
        from urllib.parse import urlencode

        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            t0 = time.monotonic()
            thread = _synthetic(srv.url, synthetic)
            pages: dict[int, Any] = {}
            deadline = t0 + 120
            while time.monotonic() < deadline:
                for k in BROWSER:
                    if k not in pages and time.monotonic() - t0 >= k * ARRIVAL_S:
                        pages[k] = browser.new_context().new_page()
                        pages[k].goto(f"{srv.url}/join?{urlencode(_params(k))}")
                for k, page in pages.items():
                    if k not in done:
                        _drive(page, k, done)
                if len(done) == len(BROWSER) and not thread.is_alive():
                    break
                time.sleep(0.1)
            thread.join(timeout=1)
            declined = pages[1].locator("#message").inner_text()
            exp = browser.new_context().new_page()
            exp.goto(f"{srv.url}/dashboard")
            exp.locator("#login").wait_for(state="visible", timeout=10_000)
            exp.fill("#password", "not the password")
            exp.click("#login-button")
            exp.wait_for_function(
                "document.getElementById('login-error').textContent !== ''", timeout=10_000
            )
            exp.fill("#password", PASSWORD)
            exp.click("#login-button")
            exp.locator("#board").wait_for(state="visible", timeout=10_000)
            board = exp.evaluate("window.__dashboard")
            with exp.expect_download(timeout=30_000) as dl:
                exp.click("#download")
            dl.value.save_as(zip_path)
        finally:
            browser.close()
    assert done == {1: "DECL1N", 2: "C0MPL8", 6: "C0MPL8"}, done
    assert "declined" in declined
    assert sorted(synthetic) == [3, 4, 5, 7, 8]
    assert all(log.final["code"] == "C0MPL8" for log in synthetic.values())
    assert board["outcomes"]["completed"] == 7 and board["outcomes"]["declined"] == 1
    z = zipfile.ZipFile(zip_path)
    people = list(csv.DictReader(io.StringIO(z.read("_study/participants.csv").decode())))
    by = {p["participant"]: p for p in people}
    assert sorted(by) == [f"P{k}" for k in range(1, 9)]
    assert by["P1"]["outcome"] == "declined" and by["P1"]["room"] == ""
    assert all(by[f"P{k}"]["outcome"] == "completed" for k in range(2, 9))
    assert all(by[f"P{k}"]["param_SESSION_ID"] == f"sess{k}" for k in range(1, 9))
    rooms = {r: sorted(p for p in by if by[p]["room"] == r) for r in ("a", "b")}
    assert [len(rooms["a"]), len(rooms["b"])] == [4, 3], rooms
    forms = list(csv.DictReader(io.StringIO(z.read("_study/forms.csv").decode())))
    assert len(forms) == 7 * 3
    answers = {(f["participant"], f["question"]): f["answer"] for f in forms}
    assert answers[("P2", "together")] == "5" and answers[("P6", "comments")] == "browser 6"
    assert answers[("P3", "computer")] == "no"
    for room, pids in rooms.items():
        table = pd.read_csv(io.BytesIO(z.read(f"{room}/trajectories.csv")))
        assert sorted(set(table.trial)) == [0, 1]
        assert (table.trial == 0).sum() == 5 * n_steps(2.0)
        humans = table[table.agent < 4]
        assert set(humans.participant.dropna()) == set(pids)
        if room == "b":  # the seat nobody came for: a stand-in VT throughout, flagged
            stand_in = humans[humans.participant.isna()]
            assert set(stand_in.controller) == {"vt"} and len(stand_in) == 2 * n_steps(2.0)
        people_rows = humans[humans.participant.notna()]
        assert (people_rows.controller == "human").mean() > 0.9
    assert "_study/columns.json" in z.namelist() and "a/columns.json" in z.namelist()
