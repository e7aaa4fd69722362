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
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-renderer-backgrounding", "--disable-background-timer-throttling",
    "--disable-backgrounding-occluded-windows",
]  # fmt: skip


def test_two_browsers_play_a_game(tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip("/usr/bin/chromium not installed")

    import cyberplayer
    from cyberplayer.constants import n_steps
    from cyberplayer.files import read_trajectories
    from cyberplayer.live.game import LiveConfig
    from cyberplayer.live.server import ServerThread, create_app

    if not cyberplayer.pretrained_policy_path().is_file():
        pytest.skip("pretrained CP not available")
    rec = tmp_path / "rec"
    duration = 4.0
    config = LiveConfig(humans=2, cp=1, vt=1, duration_s=duration, countdown_s=1.0, record=rec)
    shot = tmp_path / "live_screenshot.png"
    with ServerThread(create_app(config)) as srv, sync_api.sync_playwright() as pw:
        room = srv.app.state.room
        urls = room.join_urls()
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            pages = []
            for seat in (0, 1):
                ctx = browser.new_context(viewport={"width": 1000, "height": 600})
                page = ctx.new_page()
                page.goto(urls[seat])
                pages.append(page)
            p0, p1 = pages
            box = p1.locator("#track").bounding_box()
            assert box is not None
            deadline = time.monotonic() + 30
            shot_taken = False
            key = None
            while time.monotonic() < deadline:
                state = p0.evaluate("window.__mirror.last && [window.__mirror.last.phase,"
                                    " window.__mirror.last.t]")  # fmt: skip
                if state and state[0] == "running":
                    t = state[1]
                    # Seat 0 by the arrow keys, seat 1 by the mouse.
                    want = "ArrowRight" if math.sin(2 * math.pi * 0.6 * t) > 0 else "ArrowLeft"
                    if want != key:
                        if key:
                            p0.keyboard.up(key)
                        p0.keyboard.down(want)
                        key = want
                    xm = box["x"] + box["width"] * (0.5 + 0.35 * math.sin(5 * t))
                    p1.mouse.move(xm, box["y"] + box["height"] / 2)
                    if t > duration / 2 and not shot_taken:
                        p0.screenshot(path=str(shot))
                        shot_taken = True
                if all(p.evaluate("window.__mirror.ended !== null") for p in pages):
                    break
                time.sleep(0.03)
            if key:
                p0.keyboard.up(key)
            ends = [p.evaluate("window.__mirror.ended") for p in pages]
            summary_visible = p0.locator("#summary").is_visible()
        finally:
            browser.close()
    assert shot_taken and shot.stat().st_size > 1000
    shutil.copy(shot, "/tmp/live_screenshot.png")
    print(f"\nmid-game screenshot: {shot} (copied to /tmp/live_screenshot.png)")
    assert all(e is not None for e in ends) and summary_visible
    assert [e["you"]["seat"] for e in ends] == [0, 1]
    traj = read_trajectories(rec / "trajectories.csv")
    assert traj["x"].shape == (1, 4, n_steps(duration))
    assert np.ptp(traj["x"][0, 0]) > 0.05, "seat 0's key presses are not in the recording"
    assert np.ptp(traj["x"][0, 1]) > 0.2, "seat 1's mouse motion is not in the recording"
    stats = json.loads((rec / "summary.json").read_text())["trials"][0]["input"]
    assert stats["0"]["messages"] > 10 and stats["1"]["messages"] > 10
    assert stats["0"]["disconnects"] == 0 and stats["1"]["disconnects"] == 0


def test_the_experimenter_page_shows_a_full_disk(tmp_path: Path, monkeypatch) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip("/usr/bin/chromium not installed")
    import errno
    import os

    from cyberplayer.live.game import LiveConfig
    from cyberplayer.live.record import Recorder
    from cyberplayer.live.server import ServerThread, create_app

    calls = {"n": 0}

    def write(fd: int, data: object) -> int:  # ENOSPC from the fourth write on (simulated)
        calls["n"] += 1
        if calls["n"] >= 4:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return os.write(fd, data)  # type: ignore[arg-type]

    monkeypatch.setattr(Recorder, "_write_some", staticmethod(write))
    config = LiveConfig(humans=0, cp=0, vt=2, duration_s=30.0, countdown_s=0.5,
                        record=tmp_path / "rec")  # fmt: skip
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
