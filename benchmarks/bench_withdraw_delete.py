"""``on_withdraw = "delete"``: the time to blank one participant's samples in a room's
recording (:meth:`Recorder.redact`), which runs in the server's event loop between trials.

A room of 4 people, a CP and a VT (6 players) whose recording already holds ``trials``
trials of 45 s at the game's rate; one participant is deleted. The rewrite reads and writes
the whole session's CSV (and, with Parquet, converts it again), so it grows with the
recording: the figures say how long the room's loop (and every room of that process) is
held.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from cyberplayer.app.live.record import Recorder
from cyberplayer.core.constants import n_steps


def _recording(folder: Path, trials: int, fmt: str) -> Recorder:
    rng = np.random.default_rng(7)
    rec = Recorder(folder, fmt)
    names = ["H0", "H1", "H2", "H3", "CP", "VT"]
    people = ["Pa1", "Pb2", "Pc3", "Pd4", "", ""]
    ctl = ["human"] * 4 + ["cp", "vt"]
    for trial in range(trials):
        for k in range(n_steps(45.0)):
            x = rng.normal(size=6)
            rec.sample(
                trial,
                k,
                names,
                x,
                x,
                np.abs(x),
                controller=ctl,
                server_time=1e9 + k,
                client_time=np.full(6, 1e9),
                latency=np.full(6, 0.02),
                participant=people,
            )
        rec.sync()
    return rec


def run(quick: bool = False) -> dict[str, float]:
    out: dict[str, float] = {}
    for fmt in ("csv", "parquet"):
        for trials in (2,) if quick else (2, 10):
            with tempfile.TemporaryDirectory() as tmp:
                rec = _recording(Path(tmp) / "r", trials, fmt)
                size = rec.csv_path.stat().st_size
                t0 = time.perf_counter()
                blanked = rec.redact({"Pb2"})
                wall = time.perf_counter() - t0
                rec.close()
            out[f"redact_{fmt}_{trials}x45s_6players_ms"] = wall * 1e3
            out[f"redact_{fmt}_{trials}x45s_csv_mb"] = size / 1e6
            out[f"redact_{fmt}_{trials}x45s_rows_blanked"] = float(blanked)
    return out


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key}: {value:.6g}")
