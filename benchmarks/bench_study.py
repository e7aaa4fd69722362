"""A study of the issue's shape, piloted and analysed: ``pilot`` then ``study analyse``.

``--rooms`` rooms (default 4) of 2 synthetic participants + the shipped closed-loop CP + VT5,
so 8 participants; a protocol of 2 solo trials (visibility none) and 6 group trials
(complete graph) of ``--duration`` s (default 60). The participants' hidden VTs are drawn
from ``--seed`` over the paper's ranges (omega 0.4-1, theta_p 0.7-0.85, theta_s 0.1-0.2,
theta_v VT4's 0.05). Prints ``name: value`` lines: the wall time of the pilot (real time)
and of the analysis, and the analysis's time per stage (``study.json``'s ``timing``).

    .venv/bin/python benchmarks/bench_study.py --out /tmp/study-bench        # ~9 min + analysis
    .venv/bin/python benchmarks/bench_study.py --out /tmp/sb --duration 8 --set fit.replays=4
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def protocol(rooms: int, duration: float) -> str:
    room_lines = "".join(
        f'[[rooms]]\nname = "r{r}"\nparticipants = ["P{2 * r + 1:02d}", "P{2 * r + 2:02d}"]\n'
        for r in range(rooms)
    )
    solo = ", ".join([f'{{topology = "complete", duration = {duration}, visibility = "none"}}'] * 2)
    group = ", ".join([f'{{topology = "complete", duration = {duration}}}'] * 6)
    return (
        'name = "bench-study"\nseed = 11\ncountdown = 0.5\nconsent = "I agree."\n'
        + room_lines
        + '[[seats]]\nkind = "human"\n[[seats]]\nkind = "human"\n'
        + '[[seats]]\nkind = "cp"\nmodel = "closed_loop"\n[[seats]]\nkind = "vt"\npreset = 5\n'
        + f'[[blocks]]\nname = "solo"\norder = "fixed"\nbreak = 0.5\nconditions = [{solo}]\n'
        + f'[[blocks]]\nname = "group"\norder = "fixed"\nconditions = [{group}]\n'
    )


def hidden(n: int, seed: int) -> list[str]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        omega, theta_p, theta_s = (
            rng.uniform(0.4, 1.0),
            rng.uniform(0.7, 0.85),
            rng.uniform(0.1, 0.2),
        )
        out.append(f"VT4:omega={omega:.4f}:theta_p={theta_p:.4f}:theta_s={theta_s:.4f}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="a new folder for everything")
    ap.add_argument("--rooms", type=int, default=4)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], help="passed to study analyse")
    ap.add_argument("--workers", type=int, default=1, help="passed to study analyse")
    args = ap.parse_args()
    args.out.mkdir(parents=True)
    (args.out / "protocol.toml").write_text(protocol(args.rooms, args.duration))
    specs = hidden(2 * args.rooms, args.seed)
    cmd = [sys.executable, "-m", "cyberplayer"]
    t0 = time.perf_counter()
    pilot = ["pilot", args.out / "protocol.toml", "--participants", ",".join(specs)]
    subprocess.run([*cmd, *pilot, "--out", args.out / "rec", "--seed", str(args.seed)], check=True)
    t1 = time.perf_counter()
    sets = [x for s in args.set for x in ("--set", s)]
    analyse = ["study", "analyse", args.out / "rec", "--out", args.out / "analysis", *sets]
    analyse += ["--workers", str(args.workers)]
    subprocess.run([*cmd, *analyse, "--no-progress"], check=True)
    t2 = time.perf_counter()
    study = json.loads((args.out / "analysis" / "study.json").read_text())
    print(f"study_pilot_wall_s: {t1 - t0:.1f}")
    print(f"study_analyse_wall_s: {t2 - t1:.1f}")
    for stage, seconds in study["timing"].items():
        if isinstance(seconds, dict):
            for who, s in seconds.items():
                print(f"study_analyse_{stage}_{who}_s: {s:.1f}")
        else:
            print(f"study_analyse_{stage}_s: {seconds:.1f}")


if __name__ == "__main__":
    main()
