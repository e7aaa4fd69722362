"""The property-based layer of the bad-input census, with many more cases than CI's slice.

Runs every property of ``tests/test_properties.py`` (simulate, validate, train, signature
fit, export, sweep: generated options, ``--config`` files, input contents and ``--out``
overlaps; the contract: exit 0 with complete output, or exit 2 with one ``error:`` line
and nothing written; inputs byte-identical) with ``--scale`` times CI's examples per
command, in this process, and prints per command the cases run, how many ran to the end
("ok") or were refused, and the first failing case of a property that failed::

    python benchmarks/property_census.py [--scale 20] [--only train]

The cases are derandomised: the same ``--scale`` generates the same cases every run.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scale", type=int, default=20, help="times CI's examples per command")
    ap.add_argument("--only", default="", metavar="TEXT", help="commands whose name holds TEXT")
    a = ap.parse_args()
    if a.scale < 1:
        ap.error("--scale must be at least 1")
    os.environ["CYBERPLAYER_PROPERTY_SCALE"] = str(a.scale)
    sys.path.insert(0, str(ROOT / "tests"))
    import test_properties as P

    failures: dict[str, str] = {}
    seconds: dict[str, float] = {}
    for command, prop in P.PROPERTIES.items():
        if a.only not in command:
            continue
        start = time.perf_counter()
        try:
            prop()
        except Exception as exc:  # Hypothesis re-raises the falsifying case's error
            failures[command] = " ".join(str(exc).split())[:300]
        seconds[command] = time.perf_counter() - start
    print("| command | cases | ok (exit 0) | refused (exit 2) | property | s |")
    print("| --- | --- | --- | --- | --- | --- |")
    for command, s in seconds.items():
        c = P.CASES[command]
        verdict = "FAILED" if command in failures else "held"
        n = c["ok"] + c["refused"]
        print(f"| {command} | {n} | {c['ok']} | {c['refused']} | {verdict} | {s:.0f} |")
    for command, why in failures.items():
        print(f"  {command}: {why}")
    total = sum(P.CASES[c]["ok"] + P.CASES[c]["refused"] for c in seconds)
    print(f"property_cases: {total}")
    print(f"property_failures: {len(failures)}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
