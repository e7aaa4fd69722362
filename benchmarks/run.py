"""Run every benchmark and print ``name: value`` lines (``make bench``).

Speed figures are ratios against a baseline measured in the same run, so they do not
depend on how fast the machine is. ``--quick`` runs small versions (for a smoke check).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

BENCHMARKS = [
    "bench_cli_startup",
    "bench_trainer",
    "bench_simulate",
    "bench_population",
    "bench_data",
    "bench_dqn",
    "bench_fast_random",
    "bench_sb3_vec",
    "bench_export",
    "bench_anticipation",
    "bench_validate",
    "bench_assess",
    "bench_sweep",
    "bench_signature_fit",
    "bench_live",
    "bench_live_attack",
    "bench_live_rooms",
    "bench_online_lobby",
    "bench_online",
    "bench_room_ticks",
    "bench_withdraw_delete",
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="small sizes, for a smoke check")
    ap.add_argument("only", nargs="*", help="benchmark modules to run (default: all)")
    args = ap.parse_args()
    for name in args.only or BENCHMARKS:
        mod = importlib.import_module(f"benchmarks.{name}")
        for key, value in mod.run(quick=args.quick).items():
            print(
                f"{key}: {value:.6g}" if isinstance(value, float) else f"{key}: {value}", flush=True
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
