"""The acceptance runs of ``cyberplayer train --target`` (docs/lab/targets.md).

Runs, one at a time and resumable (a run whose folder holds ``verdict.json`` is skipped),
``cyberplayer train --target VTk --mode M --seed S --blocks 20 --out RUNS/...``:

1. closed loop, each paper VT in its paper group of four, training seed 0;
2. shadow mode, the same;
3. closed loop in groups of 7 (``all``) and 16 (``1*2,2*2,3*2,5*3,6*3,7*3`` and the
   target) for VT4 and two others;
4. a fresh training seed (1) per target, closed loop, then shadow.

(``--mode both`` writes the same two folders as the two one-mode runs; the runs are split
so that every closed-loop run comes first.) Then writes the table of every run done, with
its verdict, the CP - target difference and 90 % CI per metric, and the gate pass rate
beside the target's own law's::

    nice -n 5 python examples/target_acceptance.py --runs runs/targets --table table.md
    python examples/target_acceptance.py --runs runs/targets --table table.md --only-table
    nice -n 5 python examples/target_acceptance.py --calibrate-only VT4 shadow
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

BIG = {7: "all", 16: "1*2,2*2,3*2,5*3,6*3,7*3,{k}"}
LARGER_TARGETS = (4, 2, 6)
#: VT4 first (its hand-found constants are known), then VT6 (the issue's example).
ORDER = (4, 6, 1, 2, 3, 5, 7)
METRICS = ("phase_error", "rms", "time_lag", "max_xcov", "group_sync")


def plan() -> list[tuple[str, int, str, str | None, int]]:
    """(name, target, mode, group, seed) in the order they run."""
    runs: list[tuple[str, int, str, str | None, int]] = []
    for mode in ("closed_loop", "shadow"):
        runs += [(f"VT{k}-{mode}-s0", k, mode, None, 0) for k in ORDER]
        if mode == "closed_loop":
            for size, text in BIG.items():
                for k in LARGER_TARGETS:
                    group = text.format(k=k) if size == 16 else text
                    runs.append((f"VT{k}-n{size}-closed_loop-s0", k, mode, group, 0))
    for mode in ("closed_loop", "shadow"):
        runs += [(f"VT{k}-{mode}-s1", k, mode, None, 1) for k in ORDER]
    return runs


def run_one(
    runs: Path, name: str, k: int, mode: str, group: str | None, seed: int, workers: int = 2
) -> None:
    out = runs / name
    if (out / "verdict.json").is_file():
        return
    cmd = [sys.executable, "-m", "cyberplayer", "train", "--target", f"VT{k}", "--mode", mode]
    cmd += ["--seed", str(seed), "--blocks", "20", "--out", str(out), "--no-progress"]
    cmd += ["--workers", str(workers)]
    if group is not None:
        cmd += ["--group", group]
    if out.exists():
        cmd.append("--force")
    start = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    log = runs / f"{name}.log"
    log.write_text(" ".join(cmd) + "\n" + r.stdout + r.stderr + f"exit {r.returncode}\n")
    print(f"{name}: exit {r.returncode} in {wall:.0f} s", flush=True)


def table(runs: Path) -> str:
    head = "| run | target | group | mode | seed | chosen | verdict | gate (law) | "
    head += " | ".join(METRICS) + " | calibration / training / assessment s |"
    n = head.count("|") - 1
    lines = [head, "| " + " | ".join(["---"] * n) + " |"]
    for name, *_ in plan():
        v_path = runs / name / "verdict.json"
        log = runs / f"{name}.log"
        if not v_path.is_file():
            if log.is_file():
                last = log.read_text().strip().splitlines()[-2:]
                lines.append(f"| {name} | failed: {' '.join(last)[:120]} |" + " |" * (n - 2))
            continue
        v = json.loads(v_path.read_text())
        eq = v["equivalence"]
        cells = [
            f"{eq[m]['diff_sd']:+.2f} [{eq[m]['ci90_sd'][0]:+.2f}, {eq[m]['ci90_sd'][1]:+.2f}]"
            + ("" if eq[m]["equivalent"] else "*")
            for m in METRICS
        ]
        chosen = ", ".join(f"{a} {b:g}" for a, b in v["chosen"].items())
        t = v["times_s"]
        lines.append(
            f"| {name} | {v['target']} | {v['group']} | {v['mode']} | {v['seed']} | {chosen} | "
            f"{'equivalent' if v['equivalent'] else 'not equivalent'} "
            f"({v['largest_abs_bound_sd']:.2f}) | {v['gate_pass_fraction']:.0%} "
            f"({v['law_gate_pass_fraction']:.0%}) | "
            + " | ".join(cells)
            + f" | {t['calibration_s']:.0f} / {t['training_s']:.0f} / {t['assessment_s']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def calibrate_only(target: str, mode: str, seed: int) -> None:
    """The calibration of ``train --target`` alone (no training), each candidate a line."""
    from cyberplayer.learn.dqn import training_members
    from cyberplayer.pipelines.calibration import calibrate, proxy_evaluator
    from cyberplayer.pipelines.target import parse_target, target_config, target_members

    t = parse_target(target)
    members = target_members(t, None)
    base = target_config(mode, t, members)
    evaluate = proxy_evaluator(base, training_members(base), seed=seed, group=members)
    cal = calibrate(mode, evaluate, say=lambda line: print(line, flush=True))
    print(f"chosen {cal.best.constants} ({len(cal.candidates)} candidates)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path)
    ap.add_argument("--table", type=Path)
    ap.add_argument("--only-table", action="store_true")
    ap.add_argument(
        "--only",
        default="",
        help="run only the runs whose name contains this text (e.g. shadow-s0, -n16-)",
    )
    ap.add_argument("--workers", type=int, default=2, help="processes per run (default 2)")
    ap.add_argument(
        "--calibrate-only",
        nargs=2,
        metavar=("TARGET", "MODE"),
        help="only the calibration of one target and mode (training seed 0), no training",
    )
    args = ap.parse_args()
    if args.calibrate_only:
        calibrate_only(*args.calibrate_only, seed=0)
        return
    if args.runs is None or args.table is None:
        ap.error("--runs and --table are needed")
    args.runs.mkdir(parents=True, exist_ok=True)
    if not args.only_table:
        for item in plan():
            if args.only in item[0]:
                run_one(args.runs, *item, workers=args.workers)
            args.table.write_text(table(args.runs))
    args.table.write_text(table(args.runs))
    print(args.table.read_text())


if __name__ == "__main__":
    main()
