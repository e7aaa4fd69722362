"""How fast the command line answers: ``cyberplayer --help``, ``cyberplayer train --help``
and ``cyberplayer --version``, each the median wall time of fresh processes (10; 3 with
``--quick``), run interleaved with ``python -c pass`` (the interpreter's own start, the
baseline measured in the same run) so that a slower stretch of the machine hits all alike.
``cli_*_s`` is the median in seconds (the target: at most 0.5 s), ``cli_*_over_python``
its ratio to the baseline's median.

    .venv/bin/python benchmarks/run.py bench_cli_startup
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

#: name -> the command's arguments.
CASES: dict[str, list[str]] = {
    "help": ["--help"],
    "train_help": ["train", "--help"],
    "version": ["--version"],
}


def _command() -> list[str]:
    """The ``cyberplayer`` script beside this interpreter (what a user runs), else the
    module."""
    script = Path(sys.executable).parent / "cyberplayer"
    return [str(script)] if script.exists() else [sys.executable, "-m", "cyberplayer.app.main"]


def _seconds(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def run(quick: bool = False) -> dict[str, float]:
    reps = 3 if quick else 10
    command = _command()
    runs: dict[str, list[str]] = {"python": [sys.executable, "-c", "pass"]}
    runs.update({name: command + args for name, args in CASES.items()})
    for argv in runs.values():  # warm-up: the files in the page cache
        _seconds(argv)
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(reps):
        for name, argv in runs.items():
            times[name].append(_seconds(argv))
    median = {name: statistics.median(t) for name, t in times.items()}
    out = {"cli_python_pass_s": median["python"]}
    for name in CASES:
        out[f"cli_{name}_s"] = median[name]
        out[f"cli_{name}_over_python"] = median[name] / median["python"]
    return out
