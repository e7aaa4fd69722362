"""What a signalled sweep leaves running: its driver's descendants, alive over time.

Starts ``cyberplayer sweep`` on a 2-cell spec (3-trial trainings, 1-block assessments) on
a private Ray with 2 workers, sends SIGNAL 3 s after the sweep folder appears (Ray is up),
and prints how many of the driver's descendants (recorded just before, with their start
times, so that a reused pid is not counted) are alive then and 2, 5, 10, 20, 40, 60 s
later (docs/lab/robustness.md)::

    python benchmarks/kill_sweep.py SIGTERM|SIGINT|SIGKILL

Linux only (``/proc``). Run from the repository with ``PYTHONPATH=src`` for this checkout.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "src"))

SPEC = """[grid]
seeds = [1, 2]
targets = ["builtin"]
[train]
preset = "closed_loop"
snapshot_every = 0
[train.set]
max_trials = 3
min_trials = 0
trial_s = 5
anticipation = "fixed"
[assess]
blocks = 1
trials = 2
duration = 10.0
"""


def _alive(procs: dict[int, str]) -> list[int]:
    from cyberplayer.core.reaper import _stat

    return [p for p, start in procs.items() if (st := _stat(p)) and st[2] == start and st[0] != "Z"]


def main() -> int:
    from cyberplayer.core.reaper import descendants

    if len(sys.argv) != 2 or not hasattr(signal, sys.argv[1]):
        print(__doc__)
        return 2
    sig = getattr(signal, sys.argv[1])
    with tempfile.TemporaryDirectory() as tmp:
        spec, out = Path(tmp, "s.toml"), Path(tmp, "out")
        spec.write_text(SPEC)
        argv = [sys.executable, "-m", "cyberplayer", "sweep", str(spec), "--out", str(out)]
        proc = subprocess.Popen(
            [*argv, "--workers", "2", "--no-progress"], stderr=subprocess.PIPE, text=True
        )
        start = time.monotonic()
        while not (out / "spec.toml").exists() and proc.poll() is None:
            time.sleep(0.1)
        print(f"Ray up after {time.monotonic() - start:.1f} s")
        time.sleep(3)
        tree = descendants(proc.pid)
        proc.send_signal(sig)
        sent = time.monotonic()
        _, err = proc.communicate(timeout=120)
        print(
            f"descendants: {len(tree)}; driver exit {proc.returncode} after "
            f"{time.monotonic() - sent:.1f} s; stderr: {err.strip().splitlines()[-1:]}"
        )
        for t in (0, 2, 5, 10, 20, 40, 60):
            while time.monotonic() - sent < t:
                time.sleep(0.2)
            alive = _alive(tree)
            print(f"t+{t} s: {len(alive)} alive")
            if not alive:
                break
    return 0


if __name__ == "__main__":
    sys.exit(main())
