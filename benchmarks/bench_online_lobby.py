"""An online study end to end: `cyberplayer serve --protocol` with a `[study]` section, eight
synthetic participants through the one study link, two rooms of four people + a CP.

The server is the real command in a subprocess (recording on); the participants run in
this process (:func:`cyberplayer.app.live.synthetic.join_study`: the study's pages over
HTTP, the seat over its WebSocket at 60 Hz, hidden VT4s). They arrive 0.5 s apart;
participant 1 declines; the first four who agree fill room ``a``; the other three wait the
lobby's 5 s timeout and play room ``b`` with a stand-in VT in the empty seat. Two trials of
``duration`` s each on a ring (the shipped CP has three neighbour slots), then the
3-question exit form.

Reported: per room the tick interval p50/p99 and the CP decision p99 (the server's own
statistics), the lobby waits, the outcomes, and from the ZIP download the samples of every
seat (a lost sample would show as a short trial) and the forms' rows.

    .venv/bin/python benchmarks/bench_online_lobby.py                # 2 x 20 s trials
    .venv/bin/python benchmarks/run.py bench_online_lobby --quick    # 2 x 5 s
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
import zipfile
from pathlib import Path
from typing import Any

ARRIVALS = 8
HUMANS = 4

PROTOCOL = """
name = "bench-online"
seed = 21
countdown = 1.0
consent = "I agree."
[[rooms]]
name = "a"
[[rooms]]
name = "b"
{seats}
[[seats]]
kind = "cp"
model = "closed_loop"
[[blocks]]
conditions = [
    {{topology = "ring", duration = {d}}},
    {{topology = "ring", duration = {d}, visibility = "all"}},
]
[study]
[study.lobby]
timeout = 5.0
on_timeout = "stand_in"
[study.recruitment]
url_params = ["PROLIFIC_PID", "STUDY_ID"]
id_param = "PROLIFIC_PID"
[study.outcomes.completed]
code = "BENCH1"
[[study.forms.post]]
name = "together"
type = "likert"
prompt = "How well did you move together?"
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


def _start(tmp: Path, duration: float) -> tuple[subprocess.Popen[str], list[str]]:
    import cyberplayer

    seats = '[[seats]]\nkind = "human"\n' * HUMANS
    (tmp / "p.toml").write_text(PROTOCOL.format(seats=seats, d=duration))
    src = str(Path(cyberplayer.__file__).resolve().parents[1])
    cmd = [sys.executable, "-m", "cyberplayer", "serve", "--port", "0"]
    cmd += ["--protocol", "p.toml", "--record", "rec"]
    proc = subprocess.Popen(
        cmd,
        cwd=tmp,
        env={**os.environ, "PYTHONPATH": src},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: list[str] = []
    assert proc.stdout is not None
    while not lines or not lines[-1].startswith("press Ctrl-C"):
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"serve did not start: {proc.stderr.read() if proc.stderr else ''}")
        lines.append(line.strip())
    return proc, lines


def _get(url: str) -> bytes:
    for _ in range(100):  # a guard: serve listens before it prints its links
        try:
            with urllib.request.urlopen(url, timeout=30) as r:
                data: bytes = r.read()
                return data
        except urllib.error.URLError as exc:
            if not isinstance(exc.reason, ConnectionRefusedError):
                raise
            time.sleep(0.1)
    raise RuntimeError(f"no answer from {url}")


async def _participants(base: str) -> list[Any]:
    from cyberplayer.app.live.synthetic import SyntheticParticipant, join_study
    from cyberplayer.game.presets import paper_vt

    answers = {"together": 4, "computer": "yes", "notes": ""}

    async def one(k: int) -> Any:
        await asyncio.sleep(0.5 * (k - 1))
        spec = SyntheticParticipant(paper_vt(4), consent_s=0.5, seed=100 + k)
        params = {"PROLIFIC_PID": f"B{k}", "STUDY_ID": "bench"}
        return await join_study(base, params, spec, answers=answers, decline=k == 1)

    return await asyncio.gather(*(one(k) for k in range(1, ARRIVALS + 1)))


def run(quick: bool = False, duration: float | None = None) -> dict[str, float]:
    """The figures above; trials of ``duration`` s (default 20, 5 in quick mode)."""
    import numpy as np
    import pandas as pd

    from cyberplayer.core.constants import n_steps

    duration = duration if duration is not None else (5.0 if quick else 20.0)
    res: dict[str, float] = {"online_trial_s": duration}
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        proc, lines = _start(tmp, duration)
        try:
            link = next(x for x in lines if x.startswith("STUDY LINK")).split(": ", 1)[1]
            base = link.split("/join")[0]
            token = next(x for x in lines if x.startswith("study overview")).split("token=")[1]
            exp = {
                x.split("/experimenter/")[1].split("?")[0]: x.split("token=")[1]
                for x in lines
                if x.startswith("experimenter:")
            }
            _get(f"{base}/")
            t0 = time.monotonic()
            logs = asyncio.run(_participants(base))
            res["online_study_wall_s"] = time.monotonic() - t0
            for room, tok in exp.items():
                st = json.loads(_get(f"{base}/api/{room}/stats?token={tok}"))
                res[f"online_{room}_tick_p50_ms"] = st["tick_p50_ms"]
                res[f"online_{room}_tick_p99_ms"] = st["tick_p99_ms"]
                res[f"online_{room}_cp_decision_p99_ms"] = st["cp_decision_p99_ms"]
            data = _get(f"{base}/download.zip?token={token}")
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
    outcomes = [log.final.get("outcome") for log in logs]
    res["online_completed"] = float(outcomes.count("completed"))
    res["online_declined"] = float(outcomes.count("declined"))
    z = zipfile.ZipFile(io.BytesIO(data))
    people = list(csv.DictReader(io.StringIO(z.read("_study/participants.csv").decode())))
    waits = [float(p["lobby_wait_s"]) for p in people if p["lobby_wait_s"]]
    res["online_lobby_wait_mean_s"] = float(np.mean(waits))
    res["online_lobby_wait_max_s"] = float(np.max(waits))
    res["online_form_rows"] = float(len(z.read("_study/forms.csv").decode().splitlines()) - 1)
    lost = 0
    for room in exp:
        table = pd.read_csv(io.BytesIO(z.read(f"{room}/trajectories.csv")))
        counts = table.groupby(["trial", "agent"]).size()
        lost += int((n_steps(duration) - counts).clip(lower=0).sum())
    res["online_samples_lost"] = float(lost)
    res["online_zip_kib"] = len(data) / 1024
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="trial length, s (default 20)")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    for key, value in run(quick=a.quick, duration=a.duration).items():
        print(f"{key}: {value:.6g}")
