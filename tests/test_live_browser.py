"""End to end: two participant pages in headless Chromium play a short live game.

Needs the ``playwright`` Python package and Debian's ``chromium`` (/usr/bin/chromium);
skipped otherwise. The mid-game screenshot is kept (path printed, copied to
/tmp/live_screenshot.png).
"""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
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


VIEWPORTS = ({"width": 1280, "height": 720}, {"width": 844, "height": 390})  # desktop, phone


def _red_dot_box(png: Path) -> tuple[int, int]:
    """Width and height (pixels) of the own (red) dot in a screenshot of the track."""
    from PIL import Image

    a = np.asarray(Image.open(png).convert("RGB")).astype(int)
    red = (a[..., 0] > 190) & (a[..., 1] < 90) & (a[..., 2] < 90)
    ys, xs = np.nonzero(red)
    assert xs.size, "no red dot in the screenshot"
    return int(np.ptp(xs) + 1), int(np.ptp(ys) + 1)


def _play(pages, box, duration, shots) -> bool:
    """Seat 0 by the arrow keys, seat 1 by the mouse, until both pages show the end."""
    p0, p1 = pages
    deadline = time.monotonic() + 30
    key, shot_taken = None, False
    while time.monotonic() < deadline:
        state = p0.evaluate(
            "window.__mirror.last && [window.__mirror.last.phase, window.__mirror.last.t]"
        )
        if state and state[0] == "running":
            t = state[1]
            want = "ArrowRight" if math.sin(2 * math.pi * 0.6 * t) > 0 else "ArrowLeft"
            if want != key:
                if key:
                    p0.keyboard.up(key)
                p0.keyboard.down(want)
                key = want
            xm = box["x"] + box["width"] * (0.5 + 0.35 * math.sin(5 * t))
            p1.mouse.move(xm, box["y"] + box["height"] / 2)
            if t > duration / 2 and not shot_taken:
                for page, path in zip(pages, shots, strict=True):
                    page.locator("#track").screenshot(path=str(path))
                    path.with_suffix(".json").write_text(
                        json.dumps(
                            page.evaluate(
                                "[window.__mirror.css, window.__mirror.labelsDrawn,"
                                " window.__mirror.last.players]"
                            )
                        )
                    )
                shot_taken = True
        if all(p.evaluate("window.__mirror.ended !== null") for p in pages):
            break
        time.sleep(0.03)
    if key:
        p0.keyboard.up(key)
    return shot_taken


def test_two_browsers_play_a_game(tmp_path: Path) -> None:
    """Blinded pages at 1280x720 and 844x390: round dots, no labels; timing recorded."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip("/usr/bin/chromium not installed")

    import cyberplayer
    from cyberplayer.app.live.game import LiveConfig
    from cyberplayer.app.live.server import ServerThread, create_app
    from cyberplayer.core.constants import n_steps
    from cyberplayer.io.files import read_table, read_trajectories

    if not cyberplayer.pretrained_policy_path().is_file():
        pytest.skip("pretrained CP not available")
    rec = tmp_path / "rec"
    duration = 4.0
    config = LiveConfig(
        humans=2,
        cp=1,
        vt=1,
        duration_s=duration,
        countdown_s=1.5,
        record=rec,
        participants=("alice", "bob"),
    )
    shots = [tmp_path / f"live_{v['width']}x{v['height']}.png" for v in VIEWPORTS]
    with ServerThread(create_app(config)) as srv, sync_api.sync_playwright() as pw:
        urls = srv.app.state.room.join_urls()
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            pages = []
            for seat, viewport in zip((0, 1), VIEWPORTS, strict=True):
                page = browser.new_context(viewport=viewport).new_page()
                page.goto(urls[seat])
                pages.append(page)
            box = pages[1].locator("#track").bounding_box()
            assert box is not None
            shot_taken = _play(pages, box, duration, shots)
            ends = [p.evaluate("window.__mirror.ended") for p in pages]
            summary_visible = pages[0].locator("#summary").is_visible()
            speed = pages[0].evaluate("[window.__mirror.keySpeed, window.__mirror.renderDelay]")
        finally:
            browser.close()
    assert shot_taken
    for shot, viewport in zip(shots, VIEWPORTS, strict=True):
        shutil.copy(shot, f"/tmp/{shot.name}")
        (css_w, css_h, bw, bh), labels, players = json.loads(shot.with_suffix(".json").read_text())
        assert css_w == pytest.approx(viewport["width"], abs=2)
        assert bw / bh == pytest.approx(css_w / css_h, rel=0.01)  # bitmap aspect = box aspect
        w, h = _red_dot_box(shot)
        assert abs(w - h) <= 2, f"own dot {w}x{h} px at {viewport}: not round"
        assert labels == 0  # blinded: no names drawn ...
        assert all(set(p) <= {"seat", "id", "x"} for p in players)  # ... nor sent
    print(f"\nscreenshots: {', '.join(f'/tmp/{s.name}' for s in shots)}")
    assert speed == [0.5, 0.05]
    assert all(e is not None for e in ends) and summary_visible
    assert [e["you"]["seat"] for e in ends] == [0, 1] and ends[0]["lines"] and ends[0]["plot"]
    traj = read_trajectories(rec / "trajectories.csv")
    assert traj["x"].shape == (1, 4, n_steps(duration))
    assert np.ptp(traj["x"][0, 0]) > 0.05, "seat 0's key presses are not in the recording"
    assert np.ptp(traj["x"][0, 1]) > 0.2, "seat 1's mouse motion is not in the recording"
    table = read_table(rec / "trajectories.csv").to_pandas()
    humans = table[table.agent < 2]
    assert set(humans.controller) == {"human"} and table.server_time.notna().all()
    timed = humans.latency_s.notna().mean()
    assert timed > 0.8, f"only {timed:.0%} of the human samples carry a latency"
    assert (humans.latency_s.dropna().between(-0.05, 0.5)).all()
    assert (
        humans.client_time.dropna() <= humans.server_time[humans.client_time.notna()] + 0.05
    ).all()
    summary = json.loads((rec / "summary.json").read_text())
    stats = summary["trials"][0]["input"]
    assert stats["0"]["messages"] > 10 and stats["1"]["messages"] > 10
    assert stats["0"]["disconnects"] == 0 and stats["1"]["disconnects"] == 0
    people = {p["participant"]: p for p in summary["participants"]}
    assert set(people) == {"alice", "bob"}
    for p in people.values():
        assert p["pongs"] >= 2 and p["latency"]["p99_ms"] is not None
        assert p["dropped_messages"] == 0


def test_the_experimenter_page_shows_a_full_disk(tmp_path: Path, monkeypatch) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip("/usr/bin/chromium not installed")
    import errno
    import os

    from cyberplayer.app.live.game import LiveConfig
    from cyberplayer.app.live.record import Recorder
    from cyberplayer.app.live.server import ServerThread, create_app

    calls = {"n": 0}

    def write(fd: int, data: object) -> int:  # ENOSPC from the fourth write on (simulated)
        calls["n"] += 1
        if calls["n"] >= 4:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return os.write(fd, data)  # type: ignore[arg-type]

    monkeypatch.setattr(Recorder, "_write_some", staticmethod(write))
    config = LiveConfig(
        humans=0, cp=0, vt=2, duration_s=30.0, countdown_s=0.5, record=tmp_path / "rec"
    )
    with ServerThread(create_app(config)) as srv, sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            page = browser.new_page()
            page.goto(srv.app.state.room.experimenter_url())
            alert = page.locator("#alert")
            alert.wait_for(state="visible", timeout=15_000)
            assert "recording stopped" in alert.inner_text()
            assert "No space left on device" in alert.inner_text()
        finally:
            browser.close()


PROTOCOL = """
name = "browser"
countdown = 0.5
consent = "I agree."
[[rooms]]
name = "a"
participants = ["A1", "A2"]
[[rooms]]
name = "b"
participants = ["B1", "B2"]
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
order = "counterbalanced"
conditions = [{topology = "complete", duration = 2.0}, {topology = "ring", duration = 2.0}]
"""


def test_four_pages_in_two_rooms_run_a_two_trial_protocol(tmp_path: Path) -> None:
    """Participants agree, experimenter pages click "next trial" (disabled while a trial
    runs); both rooms' recordings hold both trials with ids, timestamps and latencies."""
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip("/usr/bin/chromium not installed")
    import cyberplayer
    from cyberplayer.app.live.protocol import load_protocol
    from cyberplayer.app.live.server import ServerThread, create_app
    from cyberplayer.app.live.study import study_rooms
    from cyberplayer.io.files import read_table

    if not cyberplayer.pretrained_policy_path("closed_loop").is_file():
        pytest.skip("pretrained CP not available")
    (tmp_path / "p.toml").write_text(PROTOCOL)
    rec = tmp_path / "rec"
    app = create_app(study_rooms(load_protocol(tmp_path / "p.toml"), rec))
    with ServerThread(app), sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            ctx = browser.new_context(viewport={"width": 844, "height": 390})
            rooms = list(app.state.rooms.values())
            people = [ctx.new_page() for _ in range(4)]
            for page, (room, seat) in zip(
                people, [(r, s) for r in rooms for s in (0, 1)], strict=True
            ):
                page.goto(room.join_urls()[seat])
                page.locator("#agree").click()
            exps = [ctx.new_page() for _ in rooms]
            for page, room in zip(exps, rooms, strict=True):
                page.goto(room.experimenter_url())
            disabled_while_running = []
            for trial in range(2):
                for page in exps:
                    page.locator("#cmd-next:enabled").click(timeout=15_000)
                for page in exps:
                    page.wait_for_function(
                        "window.__experimenter.last && "
                        "window.__experimenter.last.phase === 'running'"
                    )
                    disabled_while_running.append(page.locator("#cmd-next").is_disabled())
                for page in people:
                    page.wait_for_function(
                        f"window.__mirror.ended && window.__mirror.ended.trial === {trial}"
                    )
            labels = [p.evaluate("window.__mirror.labelsDrawn") for p in people]
            protocol = [p.evaluate("window.__experimenter.protocol") for p in exps]
        finally:
            browser.close()
    assert all(disabled_while_running) and labels == [0, 0, 0, 0]
    assert [p["position"] for p in protocol] == [2, 2]
    for name, ids in (("a", ["A1", "A2"]), ("b", ["B1", "B2"])):
        table = read_table(rec / name / "trajectories.csv").to_pandas()
        assert sorted(set(table.trial)) == [0, 1] and table.server_time.notna().all()
        humans = table[table.agent < 2]
        assert humans.latency_s.notna().mean() > 0.5
        summary = json.loads((rec / name / "summary.json").read_text())
        assert [p["participant"] for p in summary["participants"]] == ids
        assert [t["participants"] for t in summary["trials"]] == [{"0": ids[0], "1": ids[1]}] * 2
        assert [t["protocol"]["topology"] for t in summary["trials"]] == (
            ["complete", "ring"] if name == "a" else ["ring", "complete"]
        )
